"""Reference methods (methods.md §2)."""

from __future__ import annotations

import numpy as np

from lscbench.methods.base import CausalMethod, Decision, Mission, SlotState
from lscbench.methods.registry import register
from lscbench.model.scenario import Scenario
from lscbench.model.signal import scale_to_power


@register
class RandomMethod(CausalMethod):
    """i.i.d. complex-normal W scaled to P_max, and uniform headings under the straight-flight rule."""

    name = "random"
    family = "reference"

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator) -> "RandomPolicy":
        return RandomPolicy(scenario, rng)


class RandomPolicy:
    def __init__(self, scenario: Scenario, rng: np.random.Generator) -> None:
        self.scenario = scenario
        self.rng = rng

    def decide(self, state: SlotState) -> Decision:
        s = self.scenario
        shape = (s.n_antennas, s.n_uavs + s.n_antennas)
        A = self.rng.standard_normal(shape) + 1j * self.rng.standard_normal(shape)
        headings = self.rng.uniform(-np.pi, np.pi, s.n_uavs)
        return Decision(scale_to_power(A, s.p_max_w), headings)
