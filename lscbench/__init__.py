"""lscbench: deep reinforcement learning against model-based optimisation for ISAC in the low-altitude economy.

``lscbench.run(...)`` scores methods on identical seeded episodes and returns ``lscbench.Results``
(``lscbench.harness.api``; imported on first use, since it loads the methods and the statistics).
"""

import gymnasium as _gym

from lscbench.episodes import Episodes, make_episodes
from lscbench.model.channel import channel_vector
from lscbench.model.scenario import ConfigError, Scenario
from lscbench.model.signal import sensing_snr, sinr, sum_rate

__all__ = [
    "ConfigError",
    "Episodes",
    "Results",
    "Scenario",
    "channel_vector",
    "make_episodes",
    "run",
    "sensing_snr",
    "sinr",
    "sum_rate",
]

_API = ("run", "Results")


def __getattr__(name: str):
    if name in _API:
        from lscbench.harness import api

        return getattr(api, name)
    raise AttributeError(f"module 'lscbench' has no attribute {name!r}")


if "lscbench/LSC-v0" not in _gym.registry:
    _gym.register(id="lscbench/LSC-v0", entry_point="lscbench.env:LSCEnv")
