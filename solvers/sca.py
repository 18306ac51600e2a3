"""Per-slot SDR/SCA beamforming (methods.md §3), in CVXPY, solved by Clarabel.

For one slot it maximises R(t) + λ·SNR(t)/Γ_min subject to ‖W‖_F² ≤ P_max, and optionally SNR(t) ≥ Γ_t.
The SDR works with covariances R_1 … R_M ⪰ 0 (one per UAV) and R_s ⪰ 0 (sensing). Each SCA iteration linearises
the concave interference terms log(1 + I_m(R)) at the current point and solves one convex conic problem; the
surrogate is a lower bound that is tight at that point, so the true objective cannot decrease.

Scaling: covariances are normalised by P_max (tr ΣR ≤ 1) and channel matrices by the noise power, so every
quantity the solver sees is O(1). The problem is compiled once per (N, M) and re-solved through parameters
(DPP). Complex parameters break DPP, and CVXPY's own complex handling left Clarabel short of full accuracy, so
the problem is posed over the reals: a Hermitian A maps to Ã = [[Re A, −Im A], [Im A, Re A]], and
Re tr(A R) = ½ tr(Ã Z) with Z a real 2N×2N PSD variable. Every function of Z is invariant under Z → J Z Jᵀ
(J = [[0, −I], [I, 0]]), so averaging Z with J Z Jᵀ, which is what reading R = X + jY off Z does, loses nothing.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np

from lscbench.model.scenario import Scenario
from lscbench.model.signal import max_sensing_snr, sensing_snr, sum_rate
from solvers.beams import beam_covariances, matched_sensing_beam, recover_beams, rzf_beams
from solvers.hermitian import complex_form, psd_part, real_form

LN2 = np.log(2.0)
OK_STATUSES = ("optimal", "optimal_inaccurate")


@dataclass
class SCAResult:
    """The outcome of one slot. W (N, M+N) complex is always a valid beamformer (‖W‖_F² ≤ P_max)."""

    W: np.ndarray
    rate: float
    """Sum-rate of W in bps/Hz, computed by lscbench.model.signal."""
    snr: float
    """Sensing SNR of W, linear."""
    objective: float
    """R + λ·SNR/Γ_min of W."""
    sdr_objective: float
    """The same objective evaluated on the SDR covariances."""
    iterations: int
    status: str
    """``optimal``, ``optimal_inaccurate``, ``infeasible`` (the SNR target is out of reach) or a solver failure."""
    trace: list[float] = field(default_factory=list)
    """The true objective of every SCA iterate, in order."""
    cvxpy_s: float = 0.0
    """Seconds spent in CVXPY (parameter mapping, problem data, unpacking)."""
    solver_s: float = 0.0
    """Seconds spent inside Clarabel."""
    wall_s: float = 0.0
    recovery_min_eig: float = 0.0
    """Smallest eigenvalue of ΣR_k + R_s − Σ w_m w_m^H relative to its trace; ≥ 0 up to solver tolerance."""
    covariances: np.ndarray | None = None
    """Normalised covariances (M+1, N, N), R_s last (None when no feasible point was found)."""


class _CompiledSCA:
    """One SCA iteration's conic problem for a fixed (N, M), with parameters for everything slot-specific."""

    def __init__(self, n: int, m: int) -> None:
        mat = lambda: cp.Parameter((2 * n, 2 * n))  # noqa: E731
        self.Z = [cp.Variable((2 * n, 2 * n), PSD=True) for _ in range(m + 1)]  # R_1 … R_M, R_s
        self.A = [mat() for _ in range(m)]  # P σ⁻² conj(h_m) h_m^T
        self.B = [mat() for _ in range(m)]  # β_m times the same: the linearised interference
        self.C = mat()  # λ/Γ_min times the normalised sensing matrix
        self.S = mat()  # the normalised sensing matrix, for the optional SNR target
        self.target = cp.Parameter(nonneg=True)
        total = sum(self.Z)

        def tr(P, X):
            return 0.5 * cp.sum(cp.multiply(P, X))

        objective = tr(self.C, total)
        for k in range(m):
            objective += cp.log(1 + tr(self.A[k], total)) / LN2 - tr(self.B[k], total - self.Z[k])
        constraints = [0.5 * cp.trace(total) <= 1, tr(self.S, total) >= self.target]
        self.problem = cp.Problem(cp.Maximize(objective), constraints)
        if not self.problem.is_dcp(dpp=True):
            raise AssertionError("the SCA problem must be DPP")

    def covariances(self) -> np.ndarray:
        """The current solution as normalised Hermitian covariances (M+1, N, N)."""
        return complex_form(np.array([Z.value for Z in self.Z]))


_COMPILED: dict[tuple[int, int], _CompiledSCA] = {}


def compiled_problem(n: int, m: int) -> _CompiledSCA:
    """The cached problem of shape (N, M)."""
    if (n, m) not in _COMPILED:
        _COMPILED[(n, m)] = _CompiledSCA(n, m)
    return _COMPILED[(n, m)]


@dataclass(frozen=True)
class SlotData:
    """Normalised slot data: A (M, N, N) = P σ_m⁻² conj(h_m) h_m^T, and S (N, N) with SNR = Re tr(S ΣR)."""

    A: np.ndarray
    S: np.ndarray

    @classmethod
    def from_channels(cls, Hc: np.ndarray, hs: np.ndarray, scenario: Scenario) -> SlotData:
        s = scenario
        h = Hc.T  # (M, N)
        A = (s.p_max_w / s.noise_uav_w) * np.conj(h)[:, :, None] * h[:, None, :]
        scale = s.sensing_gain_lin * s.p_max_w * np.sum(np.abs(hs) ** 2) / s.noise_gbs_w
        return cls(A, scale * np.outer(np.conj(hs), hs))

    def terms(self, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """For normalised covariances R (M+1, N, N): signal tr(A_m R_m), total tr(A_m ΣR) (each (M,)), SNR."""
        m = self.A.shape[0]
        total = np.sum(R, axis=0)
        signal = np.real(np.einsum("kij,kji->k", self.A, R[:m]))
        received = np.real(np.einsum("kij,ji->k", self.A, total))
        return signal, received, float(np.real(np.trace(self.S @ total)))

    def objective(self, R: np.ndarray, weight: float) -> float:
        """Σ_m log2(1 + SINR_m) + weight·SNR for normalised covariances."""
        signal, received, snr = self.terms(R)
        interference = received - signal
        return float(np.sum(np.log2(1 + received) - np.log2(1 + interference)) + weight * snr)


def initial_covariances(Hc: np.ndarray, scenario: Scenario) -> np.ndarray:
    """A start for SCA: rank-one covariances of RZF beams with all power on communication, R_s = 0."""
    s = scenario
    Wc = rzf_beams(Hc, s.noise_uav_w, s.p_max_w) / np.sqrt(s.p_max_w)
    R = np.zeros((s.n_uavs + 1, s.n_antennas, s.n_antennas), dtype=complex)
    R[: s.n_uavs] = np.einsum("im,jm->mij", Wc, np.conj(Wc))
    return R


def solve_slot(
    Hc: np.ndarray,
    hs: np.ndarray,
    scenario: Scenario,
    lam: float = 0.0,
    snr_target: float | None = None,
    max_iter: int = 30,
    tol: float = 1e-4,
    start: np.ndarray | None = None,
) -> SCAResult:
    """SCA beamforming for one slot.

    Hc: complex (N, M); hs: complex (N,); lam: λ ≥ 0; snr_target: Γ_t (linear) or None; start: beams W
    (N, M+N) in watts to start from (the fast engine's point, for the polish), else RZF covariances. SCA stops when
    the relative gain falls below ``tol`` or after ``max_iter`` iterations. Never raises on solver failure: the
    status says what happened (CVXPY's "inaccurate" warnings become ``optimal_inaccurate``).
    """
    tic = time.perf_counter()
    s = scenario
    n, m = s.n_antennas, s.n_uavs
    data = SlotData.from_channels(Hc, hs, s)
    weight = lam / s.snr_min_lin
    compiled = compiled_problem(n, m)
    R = initial_covariances(Hc, s) if start is None else beam_covariances(start, m) / s.p_max_w
    start_feasible = snr_target is None or data.terms(R)[2] >= snr_target
    best, best_value = R, data.objective(R, weight) if start_feasible else -np.inf
    trace: list[float] = []
    status, cvxpy_s, solver_s, iterations = "optimal", 0.0, 0.0, 0

    if snr_target is not None and snr_target > max_sensing_snr(hs, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin):
        status = "infeasible"
    else:
        compiled.C.value = real_form(weight * data.S)
        compiled.S.value = real_form(data.S)
        compiled.target.value = 0.0 if snr_target is None else float(snr_target)
        for k in range(m):
            compiled.A[k].value = real_form(data.A[k])
        previous = best_value
        for iterations in range(1, max_iter + 1):
            signal, received, _ = data.terms(R)
            beta = 1.0 / ((1.0 + received - signal) * LN2)
            for k in range(m):
                compiled.B[k].value = real_form(beta[k] * data.A[k])
            t0 = time.perf_counter()
            try:
                # A fresh Clarabel each time: updating the cached solver's data in place failed on slots that
                # a fresh solver solves, after slots of a very different scale (e.g. the paper preset).
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)  # the status says "optimal_inaccurate"
                    compiled.problem.solve(solver=cp.CLARABEL, warm_start=False)
                solver_status = compiled.problem.status
            except cp.error.SolverError as exc:
                solver_status = f"solver_error: {exc}".splitlines()[0]
            elapsed = time.perf_counter() - t0
            stats = compiled.problem.solver_stats
            inner = stats.solve_time if stats is not None and stats.solve_time is not None else 0.0
            solver_s += inner
            cvxpy_s += elapsed - inner
            if solver_status not in OK_STATUSES:
                status = solver_status
                break
            status = solver_status
            R = psd_part(compiled.covariances())
            value = data.objective(R, weight)
            trace.append(value)
            if value >= best_value:
                best, best_value = R, value
            if np.isfinite(previous) and value - previous <= tol * max(abs(previous), 1e-12):
                break
            previous = value

    if np.isfinite(best_value):
        W, min_eig = recover_beams(best, Hc, s.p_max_w)
        sdr_objective = data.objective(best, weight)
        covariances = best
    else:
        # No feasible covariance was found: put all power on the target, the closest one can come.
        W = np.concatenate([np.zeros((n, m), dtype=complex), matched_sensing_beam(hs, s.p_max_w)], axis=1)
        min_eig, sdr_objective, covariances = 0.0, float("nan"), None
    rate = float(sum_rate(Hc, W, s.noise_uav_w))
    snr = float(sensing_snr(hs, W, s.noise_gbs_w, s.sensing_gain_lin))
    return SCAResult(
        W=W, rate=rate, snr=snr, objective=rate + weight * snr, sdr_objective=sdr_objective,
        iterations=iterations, status=status, trace=trace, cvxpy_s=cvxpy_s, solver_s=solver_s,
        wall_s=time.perf_counter() - tic, recovery_min_eig=min_eig, covariances=covariances,
    )


@dataclass
class PolishedBeams:
    """Beams after the polish: W (T, N, M+N) watts; per slot the SDR/SCA status and whether its beam was kept."""

    W: np.ndarray
    status: list[str]
    polished: np.ndarray
    """(T,) bool: the SDR/SCA beam replaced the engine's."""


def polish(Hc: np.ndarray, hs: np.ndarray, W: np.ndarray, scenario: Scenario, max_iter: int = 5) -> PolishedBeams:
    """Polish the engine's beams W (T, N, M+N) of T slots (Hc (T, N, M), hs (T, N)) by SDR/SCA started from them
    (methods.md §3): maximise R(t) subject to SNR(t) ≥ the engine's SNR(t) in that slot.

    So neither a slot's rate nor its SNR can fall, whatever the sensing requirement and λ were: a polished beam
    is kept only when both hold exactly (the solver's tolerance can leave the SNR a hair below the target), else
    the engine's beam stays. The start is feasible, so SCA stops after one iteration when it gains nothing.
    """
    s = scenario
    rate = sum_rate(Hc, W, s.noise_uav_w)
    snr = sensing_snr(hs, W, s.noise_gbs_w, s.sensing_gain_lin)
    out, statuses, polished = W.copy(), [], np.zeros(len(W), dtype=bool)
    for t in range(len(W)):
        result = solve_slot(Hc[t], hs[t], s, lam=0.0, snr_target=snr[t], start=W[t], max_iter=max_iter)
        statuses.append(result.status)
        if result.status in OK_STATUSES and result.rate >= rate[t] and result.snr >= snr[t]:
            out[t], polished[t] = result.W, True
    return PolishedBeams(out, statuses, polished)
