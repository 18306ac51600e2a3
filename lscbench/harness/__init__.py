"""The harness layer (docs/harness.md): scoring methods on seeded eval episodes, executing units of work, result
files, statistics, and the Python API under the commands (``api.run``, exported as ``lscbench.run``). It knows
methods only through the registry."""
