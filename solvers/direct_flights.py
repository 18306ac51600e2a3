"""Direct flights (methods.md §2): the causal references' trajectory, from the UAVs' starts and ends alone.

Each UAV flies straight to its destination (system-model §3) unless that breaks D_min against another UAV. Then
all UAVs fly the collision-free paths of least total squared deviation from their straight flights,

    minimise Σ_t Σ_m ‖u_m(t) − s_m(t)‖²   over u_m(1 … T−1), with u_m(0) = u^I and u_m(T) = u^F fixed,
    subject to ‖u_m(t+1) − u_m(t)‖² ≤ v²  and  ‖u_m(t) − u_i(t)‖² ≥ D_min²  for every pair m < i,

where s_m(t) is UAV m's straight flight. The speed constraint is the oracle's relaxation of constant speed
(methods.md §3). The target's path is not known before slot 0, so only UAV–UAV separation is planned; the
harness counts target violations like any other.

The NLP is built once per scenario with SX symbols and solved by IPOPT from the straight flights. Where IPOPT
stops at a point that the harness's own checks reject, it is restarted from the straight flights bent sideways
by bumps of growing size, in directions from a fixed generator, so that the flights stay a function of the
mission alone.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from lscbench.model.constraints import speed_met, uav_pair_violations
from lscbench.model.mobility import straight_flight_path
from lscbench.model.scenario import Scenario
from solvers.trajectory import MARGIN, speed_constraints

RESTARTS = 6
"""Restarts from bent straight flights after a first solve that the checks reject."""
BEND_SEED = 0
"""Seed of the fixed generator of the restarts' bend directions."""


@dataclass(frozen=True)
class DirectFlights:
    """positions u(0 … T) (T+1, M, 2) m; ``found``: whether they keep D_min between every pair of UAVs (False:
    no collision-free path was found, and these are the checked candidate with the fewest UAV–UAV violations);
    ``deviation_m``: the root-mean-square distance from the straight flights over slots and UAVs, m."""

    positions: np.ndarray
    found: bool
    deviation_m: float


def uav_violations(positions: np.ndarray, scenario: Scenario) -> int:
    """UAV–UAV pairs closer than D_min, summed over t = 0 … T: positions (T+1, M, 2) → int."""
    return int(np.sum(uav_pair_violations(positions, scenario.d_min)))


class DirectFlightNLP:
    """The compiled least-deviation NLP of one scenario."""

    def __init__(self, scenario: Scenario) -> None:
        s = scenario
        self.scenario = s
        T, M = s.n_slots, s.n_uavs
        x = ca.SX.sym("u", (T - 1) * M * 2)
        straight = ca.SX.sym("s", (T + 1) * M * 2)

        def pos(t, m):
            i = (t * M + m) * 2
            if t in (0, T):  # the fixed ends are those of the straight flights
                return straight[i], straight[i + 1]
            j = ((t - 1) * M + m) * 2
            return x[j], x[j + 1]

        objective = 0
        for t in range(1, T):
            for m in range(M):
                (ux, uy), i = pos(t, m), (t * M + m) * 2
                objective += (ux - straight[i]) ** 2 + (uy - straight[i + 1]) ** 2
        dmin2 = (s.d_min * (1 + MARGIN)) ** 2
        g = speed_constraints(pos, s)
        for t in range(1, T):
            for m in range(M):
                xm, ym = pos(t, m)
                for i in range(m + 1, M):
                    xi, yi = pos(t, i)
                    g.append(dmin2 - (xm - xi) ** 2 - (ym - yi) ** 2)
        nlp = {"x": x, "p": straight, "f": objective, "g": ca.vertcat(*g)}
        options = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": 500,
                   "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-9}
        self.solver = ca.nlpsol("direct_flights", "ipopt", nlp, options)

    def solve(self, straight: np.ndarray, start: np.ndarray) -> np.ndarray:
        """IPOPT's positions u(0 … T) (T+1, M, 2) m from ``start`` (T+1, M, 2), for straight flights ``straight``."""
        s = self.scenario
        out = self.solver(x0=start[1:-1].ravel(), p=straight.ravel(), lbg=-np.inf, ubg=0.0)
        positions = straight.copy()
        positions[1:-1] = np.asarray(out["x"]).reshape(s.n_slots - 1, s.n_uavs, 2)
        return positions


@functools.cache  # a Scenario is a frozen dataclass: equal scenarios share one compiled NLP
def direct_flight_nlp(scenario: Scenario) -> DirectFlightNLP:
    """The NLP of ``scenario``, built once per scenario."""
    return DirectFlightNLP(scenario)


def direct_flights(uav_start: np.ndarray, uav_end: np.ndarray, scenario: Scenario) -> DirectFlights:
    """The direct flights of one mission: uav_start, uav_end (M, 2) m → ``DirectFlights``.

    Straight flights that keep D_min are returned as they are, bit for bit.
    """
    s = scenario
    straight = straight_flight_path(np.asarray(uav_start, float), np.asarray(uav_end, float), s.n_slots, s.uav_speed)
    best = (uav_violations(straight, s), straight)
    if best[0] == 0:
        return DirectFlights(straight, True, 0.0)
    nlp = direct_flight_nlp(s)
    bend = np.sin(np.pi * np.arange(s.n_slots + 1) / s.n_slots)[:, None, None]
    rng = np.random.default_rng(BEND_SEED)
    start = straight
    for attempt in range(RESTARTS + 1):
        positions = nlp.solve(straight, start)
        if np.all(np.isfinite(positions)) and speed_met(positions, s.uav_speed):
            violations = uav_violations(positions, s)
            if violations < best[0]:
                best = (violations, positions)
            if violations == 0:
                break
        angle = rng.uniform(0, 2 * np.pi, s.n_uavs)
        offset = (attempt + 1) * s.d_min * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
        start = straight + bend * offset
    violations, positions = best
    deviation = float(np.sqrt(np.mean(np.sum((positions - straight) ** 2, axis=-1))))
    return DirectFlights(positions, violations == 0, deviation)


def direct_flight_paths(uav_start: np.ndarray, uav_end: np.ndarray, scenario: Scenario
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Direct flights of E missions: uav_start, uav_end (E, M, 2) m → positions (E, T+1, M, 2) m and whether each
    was found collision-free, bool (E,)."""
    flights = [direct_flights(a, b, scenario) for a, b in zip(uav_start, uav_end)]
    return np.stack([f.positions for f in flights]), np.array([f.found for f in flights])
