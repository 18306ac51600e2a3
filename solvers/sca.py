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
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np

from lscbench.scenario import Scenario
from lscbench.signal import max_sensing_snr, sensing_snr, sum_rate
from solvers.beams import matched_sensing_beam, rzf_beams
from solvers.hermitian import complex_form, psd_part, real_form

LN2 = np.log(2.0)
OK_STATUSES = ("optimal", "optimal_inaccurate")


@dataclass
class SCAResult:
    """The outcome of one slot. W (N, M+N) complex is always a valid beamformer (‖W‖_F² ≤ P_max)."""

    W: np.ndarray
    rate: float
    """Sum-rate of W in bps/Hz, computed by lscbench.signal."""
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


def recover_beams(R: np.ndarray, Hc: np.ndarray, p_max: float) -> tuple[np.ndarray, float]:
    """Rank-one recovery (Liu et al. / Hua et al.): w_m = R_m h_m* / √(h_m^T R_m h_m*) and
    W_s W_s^H = ΣR_k + R_s − Σ w_m w_m^H, which keeps every SINR and the SNR.

    R: normalised PSD covariances (M+1, N, N). Returns W (N, M+N) in watts and the relative smallest eigenvalue
    of the residual before clipping.
    """
    m = Hc.shape[1]
    R = p_max * R
    total = np.sum(R, axis=0)
    Wc = np.zeros((Hc.shape[0], m), dtype=complex)
    for k in range(m):
        v = R[k] @ np.conj(Hc[:, k])
        gain = np.real(Hc[:, k] @ v)
        if gain > 1e-300:
            Wc[:, k] = v / np.sqrt(gain)
    residual = total - Wc @ np.conj(Wc.T)
    residual = 0.5 * (residual + np.conj(residual.T))
    eigval, eigvec = np.linalg.eigh(residual)
    min_eig = float(eigval[0] / max(np.real(np.trace(total)), 1e-300))
    Ws = eigvec * np.sqrt(np.clip(eigval, 0.0, None))
    W = np.concatenate([Wc, Ws], axis=1)
    power = np.sum(np.abs(W) ** 2)
    if power > p_max:  # solver tolerance can overshoot the trace bound by ~1e-9
        W *= np.sqrt(p_max / power)
    return W, min_eig


def solve_slot(
    Hc: np.ndarray,
    hs: np.ndarray,
    scenario: Scenario,
    lam: float = 0.0,
    snr_target: float | None = None,
    max_iter: int = 30,
    tol: float = 1e-4,
) -> SCAResult:
    """SCA beamforming for one slot.

    Hc: complex (N, M); hs: complex (N,); lam: λ ≥ 0; snr_target: Γ_t (linear) or None. SCA starts from RZF
    covariances and stops when the relative gain falls below ``tol`` or after ``max_iter`` iterations. Never
    raises on solver failure: the status says what happened.
    """
    tic = time.perf_counter()
    s = scenario
    n, m = s.n_antennas, s.n_uavs
    data = SlotData.from_channels(Hc, hs, s)
    weight = lam / s.snr_min_lin
    compiled = compiled_problem(n, m)
    R = initial_covariances(Hc, s)
    best, best_value = R, data.objective(R, weight) if snr_target is None else -np.inf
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
class EpisodeBeams:
    """Per-slot SCA over one episode at one λ: W (T, N, M+N), per-slot rate (T,) and SNR (T,), the results."""

    lam: float
    W: np.ndarray
    rate: np.ndarray
    snr: np.ndarray
    results: list[SCAResult]

    @property
    def avg_snr(self) -> float:
        return float(np.mean(self.snr))


def beamform_episode(
    Hc: np.ndarray, hs: np.ndarray, scenario: Scenario, lam: float, snr_target: float | None = None
) -> EpisodeBeams:
    """Per-slot SCA for channels Hc (T, N, M) and hs (T, N) at one λ.

    Every slot starts from its RZF point: warm starts from another λ's solution stop SCA early near that
    solution, which made the average SNR depend on the order of evaluation rather than on λ alone.
    """
    results = [solve_slot(Hc[t], hs[t], scenario, lam=lam, snr_target=snr_target) for t in range(len(Hc))]
    return _episode_beams(lam, results)


def _episode_beams(lam: float, results: list[SCAResult]) -> EpisodeBeams:
    return EpisodeBeams(
        lam=lam,
        W=np.array([r.W for r in results]),
        rate=np.array([r.rate for r in results]),
        snr=np.array([r.snr for r in results]),
        results=results,
    )


@dataclass
class LambdaFit:
    """The episode-exact λ of the average sensing requirement, and how it was reached."""

    beams: EpisodeBeams
    regime: str
    """``free`` (λ = 0 meets it), ``binding`` (searched), ``infeasible`` (no beam meets it) or ``unreached``."""
    evaluations: int


def least_slack_lambda(
    Hc: np.ndarray,
    hs: np.ndarray,
    scenario: Scenario,
    rel_slack: float = 0.01,
    bracket_ratio: float = 1.25,
    max_evaluations: int = 12,
    lam_cap: float = 1e6,
    start: float | None = None,
    factor: float = 4.0,
) -> LambdaFit:
    """Find the λ ≥ 0 at which the episode's average SNR meets Γ_min with the least slack.

    λ is the multiplier of the average constraint, so the smallest λ that meets it gives the most rate.
    Without ``start`` the search tries λ = 0 (the requirement may be free), then brackets upwards by factors
    of ``factor`` from 1; with ``start`` (a neighbouring problem's λ) it brackets from there, up or down. It then
    bisects the bracket geometrically until an evaluation lands in [Γ_min, (1+rel_slack) Γ_min] or the bracket
    is within ``bracket_ratio``. The average SNR jumps where a slot's SCA solution switches (a UAV's beam
    turns on or off), so λ alone cannot always hit the band; the bracket's two solutions are then blended
    (``mix_covariances``). If even all power on the target cannot reach Γ_min on average, the requirement is
    infeasible and λ = 0. Hc: (T, N, M), hs: (T, N).
    """
    s = scenario
    goal = s.snr_min_lin
    evaluations = 0

    def evaluate(lam: float) -> EpisodeBeams:
        nonlocal evaluations
        evaluations += 1
        return beamform_episode(Hc, hs, s, lam)

    def in_band(beams: EpisodeBeams) -> bool:
        return goal <= beams.avg_snr <= goal * (1 + rel_slack)

    if np.mean(max_sensing_snr(hs, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin)) < goal:
        return LambdaFit(evaluate(0.0), "infeasible", evaluations)

    below = above = None
    trial = evaluate(0.0 if start is None else start)
    lam = 1.0 if start is None else start
    while above is None or below is None:
        if trial.avg_snr >= goal:
            above = trial
            if trial.lam == 0.0:
                return LambdaFit(trial, "free", evaluations)
            if below is not None or in_band(trial):
                break
            lam = trial.lam / factor if trial.lam / factor > 1e-3 * (start or 1.0) else 0.0
        else:
            below = trial
            if above is not None:
                break
            lam = trial.lam * factor if trial.lam > 0 else lam
            if lam > lam_cap:
                return LambdaFit(trial, "unreached", evaluations)
        trial = evaluate(lam)
    while not in_band(above) and above.lam > bracket_ratio * below.lam and evaluations < max_evaluations:
        trial = evaluate(float(np.sqrt(below.lam * above.lam)) if below.lam > 0 else above.lam / factor)
        if trial.avg_snr >= goal:
            above = trial
        else:
            below = trial
    if in_band(above):
        return LambdaFit(above, "binding", evaluations)
    # Aim inside the band so that the blend's rounding cannot fall short of Γ_min.
    blend = mix_covariances(below, above, Hc, hs, s, goal * (1 + 0.25 * rel_slack))
    return LambdaFit(blend, "binding", evaluations)


def mix_covariances(
    below: EpisodeBeams, above: EpisodeBeams, Hc: np.ndarray, hs: np.ndarray, scenario: Scenario, goal: float
) -> EpisodeBeams:
    """Blend the two bracket solutions' covariances, (1−θ) R_below + θ R_above in every slot, with the θ ∈ [0, 1]
    at which the average SNR, linear in the covariances, equals ``goal``; then recover beams. The blend is
    feasible because the SDR's feasible set is convex. It keeps λ of ``above``."""
    s = scenario
    theta = float(np.clip((goal - below.avg_snr) / (above.avg_snr - below.avg_snr), 0.0, 1.0))
    results = []
    for t, (lo, hi) in enumerate(zip(below.results, above.results)):
        R = (1.0 - theta) * lo.covariances + theta * hi.covariances
        W, min_eig = recover_beams(R, Hc[t], s.p_max_w)
        rate = float(sum_rate(Hc[t], W, s.noise_uav_w))
        snr = float(sensing_snr(hs[t], W, s.noise_gbs_w, s.sensing_gain_lin))
        weight = above.lam / s.snr_min_lin
        results.append(
            SCAResult(
                W=W, rate=rate, snr=snr, objective=rate + weight * snr,
                sdr_objective=SlotData.from_channels(Hc[t], hs[t], s).objective(R, weight),
                iterations=lo.iterations + hi.iterations, status=hi.status,
                cvxpy_s=lo.cvxpy_s + hi.cvxpy_s, solver_s=lo.solver_s + hi.solver_s,
                wall_s=lo.wall_s + hi.wall_s, recovery_min_eig=min_eig, covariances=R,
            )
        )
    return _episode_beams(above.lam, results)
