"""Trajectory optimisation for given beamformers and a known target path (methods.md §3), in CasADi + IPOPT.

Decision variables: the UAV positions u_m(1 … T−1); u_m(0) = u^I and u_m(T) = u^F are fixed.
Objective: Σ_{t=0}^{T−1} R(t), with W(t) fixed. Constraints: ‖u_m(t+1) − u_m(t)‖² ≤ v² (a relaxation of constant
speed), and squared-distance collision constraints ≥ D_min² against the other UAVs and against q(t).

The NLP is built once per (scenario, T, N, M) with SX symbols (so IPOPT gets exact, expanded derivatives) and
re-solved with the beamformers, the target path and the end points as parameters.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from lscbench.model.channel import path_gain
from lscbench.model.constraints import collision_violations, speed_met
from lscbench.model.scenario import Scenario

# IPOPT meets constraints to its tolerance; tightening them by this much keeps the harness's checks exact.
MARGIN = 1e-7


@dataclass
class TrajectoryResult:
    """positions u(0 … T) (T+1, M, 2) m; objective Σ_t R(t) in bps/Hz; IPOPT's status and wall time."""

    positions: np.ndarray
    objective: float
    status: str
    success: bool
    wall_s: float


def symbolic_sum_rate(u, W_re, W_im, scenario: Scenario):
    """Σ_m log2(1 + SINR_m) for one slot as a CasADi expression.

    u: list of M (x, y) pairs of SX; W_re, W_im: numeric-shaped SX matrices (N, M+N) of W/σ_m.
    The same physics as lscbench.model.channel and lscbench.model.signal, written with real arithmetic for CasADi.
    """
    s = scenario
    n = W_re.shape[0]
    antenna = ca.DM(np.arange(n))
    bx, by = s.gbs_xy
    rate = 0
    for m, (x, y) in enumerate(u):
        d2 = (x - bx) ** 2 + (y - by) ** 2 + s.uav_altitude**2
        d = ca.sqrt(d2)
        theta = 2 * np.pi * s.antenna_spacing * s.uav_altitude / d
        cos, sin = ca.cos(theta * antenna), ca.sin(theta * antenna)  # (N, 1): the steering vector
        re = ca.mtimes(cos.T, W_re) - ca.mtimes(sin.T, W_im)  # (1, K): h_m^T w_k / amplitude
        im = ca.mtimes(cos.T, W_im) + ca.mtimes(sin.T, W_re)
        gains = path_gain(d, s) * (re**2 + im**2)
        received = ca.sum2(gains)
        rate += (ca.log(1 + received) - ca.log(1 + received - gains[m])) / np.log(2)
    return rate


def speed_constraints(pos, scenario: Scenario) -> list:
    """The rows g ≤ 0 of ‖u_m(t+1) − u_m(t)‖² ≤ (v (1 − MARGIN))² for every slot t and UAV m, slot by slot, as
    CasADi expressions; pos(t, m) gives u_m(t) as an (x, y) pair."""
    speed2 = (scenario.uav_speed * (1 - MARGIN)) ** 2
    rows = []
    for t in range(scenario.n_slots):
        for m in range(scenario.n_uavs):
            (x0, y0), (x1, y1) = pos(t, m), pos(t + 1, m)
            rows.append((x1 - x0) ** 2 + (y1 - y0) ** 2 - speed2)
    return rows


class TrajectoryNLP:
    """The compiled NLP for one scenario."""

    def __init__(self, scenario: Scenario) -> None:
        s = scenario
        self.scenario = s
        T, M, N = s.n_slots, s.n_uavs, s.n_antennas
        K = M + N
        x = ca.SX.sym("u", (T - 1) * M * 2)
        W_re = ca.SX.sym("W_re", T * N * K)
        W_im = ca.SX.sym("W_im", T * N * K)
        target = ca.SX.sym("q", (T + 1) * 3)
        start = ca.SX.sym("start", M * 2)
        end = ca.SX.sym("end", M * 2)

        def pos(t, m):
            if t == 0:
                return start[2 * m], start[2 * m + 1]
            if t == T:
                return end[2 * m], end[2 * m + 1]
            i = ((t - 1) * M + m) * 2
            return x[i], x[i + 1]

        objective = 0
        for t in range(T):
            block = slice(t * N * K, (t + 1) * N * K)
            Wr = ca.reshape(W_re[block], K, N).T  # row-major (N, K) data
            Wi = ca.reshape(W_im[block], K, N).T
            objective += symbolic_sum_rate([pos(t, m) for m in range(M)], Wr, Wi, s)

        dmin2 = (s.d_min * (1 + MARGIN)) ** 2
        g = speed_constraints(pos, s)
        for t in range(1, T):
            qx, qy, qz = target[3 * t], target[3 * t + 1], target[3 * t + 2]
            for m in range(M):
                xm, ym = pos(t, m)
                for i in range(m + 1, M):
                    xi, yi = pos(t, i)
                    g.append(dmin2 - (xm - xi) ** 2 - (ym - yi) ** 2)
                g.append(dmin2 - (xm - qx) ** 2 - (ym - qy) ** 2 - (s.uav_altitude - qz) ** 2)
        self.n_constraints = len(g)
        nlp = {"x": x, "p": ca.vertcat(W_re, W_im, target, start, end), "f": -objective, "g": ca.vertcat(*g)}
        options = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": 1000,
            "ipopt.tol": 1e-8,
            "ipopt.constr_viol_tol": 1e-9,
        }
        self.solver = ca.nlpsol("trajectory", "ipopt", nlp, options)

    def solve(self, W: np.ndarray, target: np.ndarray, positions0: np.ndarray) -> TrajectoryResult:
        """Optimise positions for beamformers W (T, N, M+N) and target path (T+1, 3), starting from positions0
        (T+1, M, 2), whose first and last rows are the fixed end points.

        From a start that collides, IPOPT often runs out of iterations; a first solve with W = 0 (no objective,
        constraints only) then moves the start to a feasible point.
        """
        tic = time.perf_counter()
        s = self.scenario
        start = positions0
        collisions = collision_violations(positions0[1:-1], s.uav_altitude, target[1:-1], s.d_min)
        if np.any(collisions) or not speed_met(positions0, s.uav_speed):
            start, _, _ = self._run(np.zeros_like(W), target, positions0)
        positions, objective, stats = self._run(W, target, start)
        return TrajectoryResult(
            positions=positions,
            objective=objective,
            status=str(stats.get("return_status", "unknown")),
            success=bool(stats.get("success", False)),
            wall_s=time.perf_counter() - tic,
        )

    def collision_free_starts(self, target: np.ndarray, positions0: np.ndarray, rng: np.random.Generator,
                              tries: int = 8) -> list[np.ndarray]:
        """Collision-free trajectories near positions0 (T+1, M, 2), for a start where positions0 collides.

        Each try displaces every UAV's path by a bump sin(π t/T)·o_m, with o_m a random offset of growing
        length (D_min, 2 D_min, …), which breaks the symmetry of paths that meet head-on, and solves the NLP with
        W = 0 (constraints only) from there. Returns the first trajectory that passes the harness's checks, in a
        list that is empty when no try found one.
        """
        s = self.scenario
        bump = np.sin(np.pi * np.arange(s.n_slots + 1) / s.n_slots)[:, None, None]
        W0 = np.zeros((s.n_slots, s.n_antennas, s.n_uavs + s.n_antennas), dtype=complex)
        for k in range(tries):
            angle = rng.uniform(0, 2 * np.pi, s.n_uavs)
            offset = (k + 1) * s.d_min * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
            start = positions0 + bump * offset
            positions, _, _ = self._run(W0, target, start)
            free = not np.any(collision_violations(positions, s.uav_altitude, target, s.d_min))
            if free and np.all(np.isfinite(positions)) and speed_met(positions, s.uav_speed):
                return [positions]
        return []

    def _run(self, W: np.ndarray, target: np.ndarray, positions0: np.ndarray) -> tuple[np.ndarray, float, dict]:
        s = self.scenario
        Wn = W / np.sqrt(s.noise_uav_w)
        params = np.concatenate(
            [Wn.real.ravel(), Wn.imag.ravel(), target.ravel(), positions0[0].ravel(), positions0[-1].ravel()]
        )
        out = self.solver(x0=positions0[1:-1].ravel(), p=params, lbg=-np.inf, ubg=0.0)
        positions = positions0.copy()
        positions[1:-1] = np.asarray(out["x"]).reshape(s.n_slots - 1, s.n_uavs, 2)
        return positions, -float(out["f"]), self.solver.stats()


_COMPILED: dict[str, TrajectoryNLP] = {}


def trajectory_nlp(scenario: Scenario) -> TrajectoryNLP:
    """The cached NLP of ``scenario`` (built once per scenario, hence once per shape)."""
    key = scenario.content_hash()
    if key not in _COMPILED:
        _COMPILED[key] = TrajectoryNLP(scenario)
    return _COMPILED[key]
