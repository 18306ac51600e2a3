"""The harness layer (harness.md): scoring methods on seeded eval episodes, executing units of work, result files
and statistics. It knows methods only through the registry."""
