"""The per-slot DPC sum-capacity bound (methods.md §2).

For UAV channels H_c and power P_max, the sum capacity of the MISO broadcast channel (dirty-paper coding, no
sensing requirement) equals, by MAC–BC duality, the sum capacity of the dual uplink under a sum-power constraint:

    C = max_{p ≥ 0, Σ p_m ≤ P_max} log2 det(I + σ⁻² Σ_m p_m conj(h_m) h_m^T),

a concave maximisation. It bounds the sum-rate of every beamformer for that slot. Solved in CVXPY by Clarabel,
compiled once per (N, M); the complex determinant is half the log-det of its real representation.
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np

from lscbench.model.channel import uav_channels
from lscbench.model.scenario import Scenario
from solvers.hermitian import real_form

LN2 = np.log(2.0)


class _CompiledDPC:
    def __init__(self, n: int, m: int) -> None:
        self.p = cp.Variable(m, nonneg=True)  # uplink powers as shares of P_max
        self.G = [cp.Parameter((2 * n, 2 * n)) for _ in range(m)]
        gram = np.eye(2 * n) + sum(self.p[k] * self.G[k] for k in range(m))
        self.problem = cp.Problem(cp.Maximize(0.5 * cp.log_det(gram) / LN2), [cp.sum(self.p) <= 1])
        if not self.problem.is_dcp(dpp=True):
            raise AssertionError("the DPC problem must be DPP")


_COMPILED: dict[tuple[int, int], _CompiledDPC] = {}


def dpc_sum_capacity(Hc: np.ndarray, scenario: Scenario) -> float:
    """Sum capacity in bps/Hz of one slot: Hc complex (N, M). NaN if the solver fails."""
    n, m = Hc.shape
    if (n, m) not in _COMPILED:
        _COMPILED[(n, m)] = _CompiledDPC(n, m)
    compiled = _COMPILED[(n, m)]
    scale = scenario.p_max_w / scenario.noise_uav_w
    for k in range(m):
        h = Hc[:, k]
        compiled.G[k].value = real_form(scale * np.outer(np.conj(h), h))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "inaccurate" is in the status, accepted below
            compiled.problem.solve(solver=cp.CLARABEL, warm_start=False)  # see solvers.sca: no in-place updates
    except cp.error.SolverError:
        return float("nan")
    if compiled.problem.status not in ("optimal", "optimal_inaccurate"):
        return float("nan")
    return float(compiled.problem.value)


def dpc_bound(positions: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Per-slot bound along a trajectory: UAV positions u(0 … T−1) (T, M, 2) m → (T,) bps/Hz."""
    Hc = uav_channels(positions, scenario)
    return np.array([dpc_sum_capacity(Hc[t], scenario) for t in range(len(Hc))])
