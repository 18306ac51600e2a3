"""lscbench: deep reinforcement learning against model-based optimisation for ISAC in the low-altitude economy."""

import gymnasium as _gym

from lscbench.episodes import Episodes, make_episodes
from lscbench.model.channel import channel_vector
from lscbench.model.scenario import ConfigError, Scenario
from lscbench.model.signal import sensing_snr, sinr, sum_rate

__all__ = [
    "ConfigError",
    "Episodes",
    "Scenario",
    "channel_vector",
    "make_episodes",
    "sensing_snr",
    "sinr",
    "sum_rate",
]

if "lscbench/LSC-v0" not in _gym.registry:
    _gym.register(id="lscbench/LSC-v0", entry_point="lscbench.env:LSCEnv")
