"""``gbs-orbit``: an example of a method that lives in its own package and reaches lscbench by an entry point.

A causal heuristic. Each UAV heads for its own point on a circle around the base station, the UAVs spread evenly
over it, while the straight-flight rule leaves it free (near the base station its channel is strongest); the
harness flies it home when the rule takes over. Beams are matched filters: each UAV's column is conj(h_m)/‖h_m‖
and the sensing column conj(h_s)/‖h_s‖, with a fixed share of the power on sensing.
"""

from __future__ import annotations

import numpy as np

from lscbench import Scenario
from lscbench.methods import CausalMethod, Decision, Mission, SlotState

SENSING_SHARE = 0.5
"""Share of P_max on the sensing beam."""
ORBIT_RADIUS_M = 40.0
"""Radius of the circle around the base station on which the UAVs aim, metres."""


class GBSOrbit(CausalMethod):
    """UAVs head for their own points on a circle around the base station; matched-filter beams."""

    name = "gbs-orbit"
    family = "example plug-in"

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator) -> OrbitPolicy:
        return OrbitPolicy(scenario)


class OrbitPolicy:
    """One episode's decisions: no state is kept between slots."""

    def __init__(self, scenario: Scenario) -> None:
        s = self.scenario = scenario
        angles = 2 * np.pi * np.arange(s.n_uavs) / s.n_uavs
        self.aims = np.asarray(s.gbs_xy) + ORBIT_RADIUS_M * np.stack([np.cos(angles), np.sin(angles)], axis=-1)

    def decide(self, state: SlotState) -> Decision:
        s = self.scenario
        offset = self.aims - state.positions  # (M, 2) m
        headings = np.arctan2(offset[:, 1], offset[:, 0])
        comm = np.conj(state.Hc) / np.linalg.norm(state.Hc, axis=0)  # (N, M), unit columns
        sensing = np.zeros((s.n_antennas, s.n_antennas), dtype=complex)
        sensing[:, 0] = np.conj(state.hs) / np.linalg.norm(state.hs)
        W = np.concatenate([comm * np.sqrt((1 - SENSING_SHARE) * s.p_max_w / s.n_uavs),
                            sensing * np.sqrt(SENSING_SHARE * s.p_max_w)], axis=1)
        return Decision(W, headings)
