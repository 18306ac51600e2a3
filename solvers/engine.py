"""The fast per-slot beamforming engine (methods.md §3): the problem of solvers.sca, for a whole batch of slots.

For every slot b it maximises R(W) + λ_b·SNR(W)/Γ_min subject to ‖W‖_F² ≤ P_max, and optionally SNR(W) ≥ Γ_b.

Algorithm: WMMSE (Shi et al., 2011) with the sensing term minorised. With the MMSE receivers u_m and weights
ω_m = 1 + SINR_m of the current point, the sum-rate has the WMMSE lower bound, quadratic in W and tight at the
current point; the sensing energy Σ_k |ĥ^T w_k|² is convex, so its linearisation at the current point is a lower
bound too (a minorise–maximise step). The surrogate's maximiser under the power budget is
w_k = (A + μI)⁻¹ b_k, with μ ≥ 0 found by Newton's method on the secular equation 1/‖W(μ)‖ = 1/√P (Moré and
Sorensen, 1983), so every iteration costs one N×N eigendecomposition per slot. The true objective never decreases.
Full power is always optimal (scaling W up raises every SINR and the SNR), so each iterate is scaled to the budget.
Every slot runs from several starts (RZF with three sensing shares, MRT, fixed random combinations of the
channel directions, and RZF on each subset of at most two UAVs) and keeps the best; SQUAREM extrapolation cuts the
iterations about tenfold. The subset starts are there because the rate-optimal beams often serve one or two UAVs
alone, and an iteration never revives a beam that is zero (its MMSE receiver and weight vanish with it) nor easily
switches off one that is not, so which UAVs are served is chosen by the starts. All starts run a few cycles, and
only the best few per slot go on to convergence. A per-slot SNR
target Γ_b is kept inside every step: the linearised sensing energy, a lower bound of the energy, must reach the
target, with the two multipliers (power and floor) found per step by a safeguarded Newton search on the power's
alone (the floor's is then in closed form), warm-started from the previous step's, so every iterate is feasible
and the objective still never decreases. Those runs start from the starts above and from the unconstrained answers at extra weights on the
SNR, each moved onto the target by shifting just enough power to the matched sensing beam.

One sensing column suffices: for fixed communication beams the objective is convex in the sensing covariance,
so its maximum over {R_s ⪰ 0, tr R_s ≤ p} is at an extreme point, which has rank one. A second sensing column
holds the matched beam of the target repair. The returned W (B, N, M+N) pads the sensing block with zeros.

Units inside: beams are normalised to ‖V‖_F = 1 (W = √P_max V) and channels to unit noise, a_m = √(P_max/σ²) h_m.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from lscbench.model.scenario import Scenario
from lscbench.model.signal import max_sensing_snr, sensing_snr, sum_rate
from solvers.beams import rzf_beams

LN2 = np.log(2.0)
# RZF starts with these shares of the budget on the sensing beam; the engine keeps the best start per slot.
RZF_SENSING_SHARES = (0.02, 0.3, 0.9)
MRT_SENSING_SHARE = 0.1
RANDOM_STARTS = 2
# RZF starts that serve only a subset of at most this many UAVs, with this share of the budget on the sensing beam.
SUBSET_MAX_SIZE = 2
SUBSET_SENSING_SHARE = 0.3
# Every start runs SCREEN_CYCLES SQUAREM cycles; the SCREEN_KEEP best of each slot then run to convergence. Chosen
# against `bench engine`'s gradient check on its two 60-slot samples drawn from seeds 0, 1 and 2 (1440 problems
# over its four λ): the check beat the engine by more than 0.1 % on 0 of them (on 57 before the subset starts and the
# screening; 3 cycles kept 3 lost 4, 4 cycles lost 3), in 0.78 of the time. On seed 3, held out, it lost 1 of 480
# (at 0.969; the old engine lost that slot and 2 more).
SCREEN_CYCLES = 5
SCREEN_KEEP = 2
# Extra weights on the sensing energy (bits per unit energy) whose solutions start the search for an SNR target.
PENALTY_PATH = (3.0, 30.0)
# Each step of the iteration under an SNR target searches a multiplier, so it stops sooner: on the certification
# sample these limits cost nothing measurable against 100 cycles at 1e-10, and save a third of the time.
FLOORED_MAX_CYCLES = 40
FLOORED_TOL = 1e-8


@dataclass
class EngineResult:
    """The engine's answer for B slots. W (B, N, M+N) complex, in watts, always with ‖W‖_F² ≤ P_max."""

    W: np.ndarray
    rate: np.ndarray
    """(B,) sum-rate in bps/Hz."""
    snr: np.ndarray
    """(B,) sensing SNR, linear."""
    objective: np.ndarray
    """(B,) R + λ·SNR/Γ_min of W."""
    status: np.ndarray
    """(B,) ``optimal`` (converged), ``max_iter`` (not converged), ``infeasible`` (the SNR target exceeds what
    any W reaches; W is then the matched sensing beam, the closest one can come) or ``invalid_input``
    (non-finite channels or λ < 0; W = 0 and NaN values)."""
    iterations: int
    """WMMSE steps of the longest-running start."""


@dataclass(frozen=True)
class _Slots:
    """Normalised slot data: a (B, M, N) rows a_m^T; e (B, N) the unit matched beam conj(h_s)/‖h_s‖, so that
    the sensing energy of a column v is |e^H v|²; snr_max (B,) the largest SNR any W reaches; goal (B,) an
    optional floor on the sensing energy."""

    a: np.ndarray
    e: np.ndarray
    snr_max: np.ndarray
    goal: np.ndarray | None = None
    """(B,) a floor on the sensing energy (the SNR target over snr_max), or None."""


def _normalise(Hc: np.ndarray, hs: np.ndarray, scenario: Scenario) -> _Slots:
    s = scenario
    a = np.sqrt(s.p_max_w / s.noise_uav_w) * np.swapaxes(Hc, -1, -2)
    norm = np.linalg.norm(hs, axis=-1, keepdims=True)
    e = np.conj(hs) / np.where(norm > 0, norm, 1.0)
    return _Slots(a, e, max_sensing_snr(hs, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin))


def _sensing_energy(slots: _Slots, V: np.ndarray) -> np.ndarray:
    """Σ_k |e^H v_k|² = SNR / snr_max for normalised V (..., N, K) → (...): lscbench.model.signal's SNR for the unit
    channel conj(e), unit gain and unit noise."""
    return sensing_snr(np.conj(slots.e), V, 1.0, 1.0)


def _rates(slots: _Slots, V: np.ndarray) -> np.ndarray:
    """Σ_m log2(1 + SINR_m) for normalised V (..., N, K) → (...): lscbench.model.signal's sum-rate for the channels
    a_m at unit noise."""
    return sum_rate(np.swapaxes(slots.a, -1, -2), V, 1.0)


def _objective(slots: _Slots, V: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Rate + weight·(sensing energy), weight (...) in bits per unit energy."""
    return _rates(slots, V) + weight * _sensing_energy(slots, V)


def _feasible_objective(slots: _Slots, V: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """The objective, or −inf where V is below the energy floor."""
    value = _objective(slots, V, weight)
    return value if slots.goal is None else np.where(_sensing_energy(slots, V) >= slots.goal, value, -np.inf)


def _unit_power(V: np.ndarray) -> np.ndarray:
    norm = np.sqrt(np.sum(V.real**2 + V.imag**2, axis=(-2, -1), keepdims=True))
    return V / np.where(norm > 0, norm, 1.0)


def _starts(Hc: np.ndarray, slots: _Slots, scenario: Scenario, seed: int) -> np.ndarray:
    """Start points (S, B, N, M+1), each with unit power: RZF and MRT with sensing shares, random beams, and RZF
    on every proper subset of at most SUBSET_MAX_SIZE UAVs (the others' beams zero).

    The random starts are fixed random combinations of the unit directions conj(h_m)/‖h_m‖ and conj(h_s)/‖h_s‖,
    which span every optimal beam; drawn once per call from ``seed`` and applied to every slot alike, they make
    each slot's answer independent of the other slots in the batch.
    """
    s = scenario
    Wc_rzf = rzf_beams(Hc, s.noise_uav_w, 1.0)
    directions = np.conj(np.swapaxes(slots.a, -1, -2))
    directions = directions / np.linalg.norm(directions, axis=-2, keepdims=True)
    Wc_mrt = _unit_power(directions)
    e = slots.e[..., None]
    starts = [np.concatenate([np.sqrt(1 - r) * Wc_rzf, np.sqrt(r) * e], axis=-1) for r in RZF_SENSING_SHARES]
    starts.append(np.concatenate([np.sqrt(1 - MRT_SENSING_SHARE) * Wc_mrt, np.sqrt(MRT_SENSING_SHARE) * e], axis=-1))
    basis = np.concatenate([directions, e], axis=-1)  # (B, N, M+1)
    rng = np.random.default_rng(seed)
    k = basis.shape[-1]
    for _ in range(RANDOM_STARTS):
        mix = rng.standard_normal((k, k)) + 1j * rng.standard_normal((k, k))
        starts.append(_unit_power(basis @ mix))
    m = Hc.shape[-1]
    r = SUBSET_SENSING_SHARE
    for size in range(1, min(SUBSET_MAX_SIZE, m - 1) + 1):
        for served in itertools.combinations(range(m), size):
            Wc = np.zeros_like(Wc_rzf)
            Wc[..., list(served)] = rzf_beams(Hc[..., list(served)], s.noise_uav_w, 1.0)
            starts.append(np.concatenate([np.sqrt(1 - r) * Wc, np.sqrt(r) * e], axis=-1))
    return np.stack(starts)


def _secular_mu(d: np.ndarray, c2: np.ndarray, warm: np.ndarray | None = None, newton_steps: int = 30
                ) -> np.ndarray:
    """The μ ≥ 0 with Σ_i c2_i / (d_i + μ)² = 1, or 0 where that sum is already ≤ 1 at μ = 0.

    d (..., N) ≥ 0 eigenvalues, c2 (..., N) ≥ 0 squared coefficients. φ(μ) = p(μ)^(−1/2) − 1 is concave and
    increasing, so Newton's method from the left converges monotonically to the root. It starts at the larger of
    two lower bounds, ‖c‖ − max d (since p(μ) ≥ ‖c‖² / (max d + μ)²) and max_i (|c_i| − d_i) (since
    p(μ) ≥ c2_i / (d_i + μ)² for every i), or, given ``warm`` (...), the μ of the previous step of the same
    problem, one Newton step from there: from either side of the root that step lands at or left of it (the
    tangent of a concave function lies above it), and a few steps then reach it where some ten do from the bound.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        p0 = np.where(c2 > 0, c2 / d**2, 0.0).sum(axis=-1)
    free = (p0 <= 1.0) & np.all((d > 0) | (c2 == 0), axis=-1)
    d_max = d.max(axis=-1)
    norm_c = np.sqrt(c2.sum(axis=-1))
    lowest = np.maximum(np.maximum(norm_c - d_max, (np.sqrt(c2) - d).max(axis=-1)),
                        1e-14 * (d_max + norm_c + 1e-300))

    def newton(mu):
        inverse = 1.0 / (d + mu[..., None])
        terms = c2 * inverse * inverse
        root = np.sqrt(terms.sum(axis=-1))  # p^(1/2)
        phi = 1.0 / root - 1.0
        dphi = (terms * inverse).sum(axis=-1) / (root * root * root)
        return mu - phi / np.where(dphi > 0, dphi, np.inf), phi

    mu = lowest if warm is None else np.maximum(newton(np.maximum(warm, lowest))[0], lowest)
    # From the left φ ≤ 0, so φ > 0 means the start is already past the root. That happens only where the start's
    # floor exceeds a root near 0 (a coefficient of rounding size, ~1e-28, on a zero eigenvalue): Newton cannot
    # move such a μ, so it is done, and must not hold the batch's loop to its last step.
    # A problem stops where it converged, so its μ does not depend on how long the others in the batch take.
    searching = ~free
    for _ in range(newton_steps):
        step, phi = newton(mu)
        searching = searching & (phi <= -1e-12)
        if not np.any(searching):
            break
        mu = np.where(searching, np.maximum(step, mu), mu)
    return np.where(free, 0.0, mu)


def _wmmse_step(slots: _Slots, V: np.ndarray, weight: np.ndarray, warm: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """One minorise–maximise step from V (..., N, M+1) at per-problem weights (...) (bits per unit energy).
    Returns the new V and the step's power multiplier μ (...), which warm-starts the next step's (``warm``)."""
    m = slots.a.shape[-2]
    a = slots.a
    G = a @ V  # (..., M, K): a_m^T v_k
    P = G.real**2 + G.imag**2
    total = np.sum(P, axis=-1) + 1.0
    own = np.diagonal(G[..., :m], axis1=-2, axis2=-1)  # a_m^T v_m
    u = own / total  # MMSE receivers
    omega = total / (total - (own.real**2 + own.imag**2))  # 1 + SINR_m
    weighted = np.conj(a) * (omega * (u.real**2 + u.imag**2))[..., None]
    A = np.swapaxes(weighted, -1, -2) @ a
    B = np.zeros_like(V)
    B[..., :m] = np.swapaxes(np.conj(a), -1, -2) * (omega * u)[..., None, :]
    kappa = LN2 * weight  # the objective in nats per unit of sensing energy
    proj = np.einsum("...n,...nk->...k", np.conj(slots.e), V)  # e^H v_k
    B += kappa[..., None, None] * slots.e[..., :, None] * proj[..., None, :]
    d, Q = np.linalg.eigh(A)
    d = np.clip(d, 0.0, None)
    QH = np.swapaxes(np.conj(Q), -1, -2)
    C = QH @ B
    if slots.goal is None:
        X, mu = _power_limited(d, C, warm)
    else:
        X, mu = _energy_floored(d, C, (QH @ slots.e[..., None])[..., 0], proj, slots.goal, warm)
    return _unit_power(Q @ X), mu


def _power_limited(d: np.ndarray, C: np.ndarray, warm: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """In the eigenbasis of A (eigenvalues d (..., N)): X = (D + μI)⁻¹ C with the μ of the power budget."""
    mu = _secular_mu(d, np.sum(C.real**2 + C.imag**2, axis=-1), warm)
    return C / (d + mu[..., None])[..., None], mu


def _energy_floored(d, C, q_e, proj, goal, warm: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The surrogate's maximiser under the budget and the energy floor, in the eigenbasis of A, and its
    budget's multiplier μ (...), which warm-starts the next step's (``warm``).

    The energy's linearisation at the current point, L(V) = 2 Re Σ_k conj(e^H v0_k) e^H v_k − E0, is a lower
    bound of the energy, so L ≥ goal keeps every step feasible. Its multiplier ν ≥ 0 adds ν·g_k,
    g_k = e (e^H v0_k), to the linear term, i.e. ν q_e proj^T to C in the eigenbasis. Then, per eigenvalue i,
    power = Σ_i (c2_i + 2ν r_i + ν² g_i)/(d_i + μ)² and L = 2 Σ_i (r_i + ν g_i)/(d_i + μ) − E0, with
    c2_i = Σ_k |C_ik|², r_i = Re(conj(q_e,i) Σ_k conj(proj_k) C_ik) and g_i = |q_e,i|² E0, so the multipliers
    are found on those scalars alone. L grows with ν, so the floor is slack where the budget's μ alone (ν = 0)
    meets it; elsewhere ``_floor_multipliers`` finds them. d (..., N); C (..., N, K); q_e = Q^H e (..., N);
    proj = e^H v0_k (..., K); goal (...).
    """
    energy0 = np.sum(proj.real**2 + proj.imag**2, axis=-1)
    c2 = np.sum(C.real**2 + C.imag**2, axis=-1)
    r = np.real(np.conj(q_e) * np.sum(np.conj(proj)[..., None, :] * C, axis=-1))
    g = (q_e.real**2 + q_e.imag**2) * energy0[..., None]
    mu = _secular_mu(d, c2, warm)
    nu = np.zeros(goal.shape)
    # L ≤ 2√E0 − E0 for unit power: from a point too far below the floor (an extrapolation) it cannot be met, and
    # the caller rejects the step as infeasible.
    binding = ((2 * np.sum(r * _inverse(d, mu), axis=-1) - energy0 < goal)
               & (2 * np.sqrt(energy0) - energy0 >= goal * (1 + FLOOR_MARGIN)))
    if np.any(binding):
        rows = np.flatnonzero(binding)
        start = mu[rows] if warm is None else warm[rows]
        mu[rows], nu[rows] = _floor_multipliers(d[rows], c2[rows], r[rows], g[rows], energy0[rows], goal[rows],
                                                start)
    C = C + nu[..., None, None] * q_e[..., :, None] * proj[..., None, :]
    return C * _inverse(d, mu)[..., None], mu


def _inverse(d: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """1/(d_i + μ) (..., N), and 0 where d_i + μ = 0: the budget's μ is 0 only where it is slack, and then every
    zero eigenvalue has no linear term (``_secular_mu``), so its coordinate of the maximiser is 0."""
    shifted = d + mu[..., None]
    return np.divide(1.0, shifted, out=np.zeros_like(shifted), where=shifted > 0)


# The floor's multipliers aim at L = goal + FLOOR_MARGIN·(goal + E0), so that the budget's tolerance (|φ| ≤
# FLOOR_POWER_TOL, which the step's scaling to unit power turns into a change of L of at most about
# FLOOR_POWER_TOL·(goal + E0)) cannot sink L below the floor.
FLOOR_MARGIN = 1e-9
FLOOR_POWER_TOL = 1e-12
FLOOR_STEPS = 60


def _floor_multipliers(d, c2, r, g, energy0, goal, start):
    """The multipliers (μ, ν) (P,) of a binding floor that can be met (the scalars of ``_energy_floored``, rows
    P), by a safeguarded Newton search on μ alone, from ``start`` (P,).

    Where the floor binds, L = goal, which is affine in ν: ν(μ) = ((goal + E0)/2 − Σ r_i/s_i) / Σ g_i/s_i,
    s_i = d_i + μ. Along that line the power falls as μ grows (the maximiser of a concave quadratic minus μ‖X‖²
    on an affine set), so φ(μ) = power^(−1/2) − 1 has one root, which Newton's method finds inside a bracket that
    it keeps, bisecting where a step leaves it. μ = 0 where the power is at most 1 there (every d_i > 0)."""
    aim = goal + FLOOR_MARGIN * (goal + energy0)
    half_sum = (aim + energy0) / 2

    def at(mu):
        inverse = 1.0 / (d + mu[..., None])
        inverse2 = inverse * inverse
        sum_r, sum_g = np.sum(r * inverse, axis=-1), np.sum(g * inverse, axis=-1)
        nu = (half_sum - sum_r) / sum_g
        dnu = (np.sum(r * inverse2, axis=-1) * sum_g + (half_sum - sum_r) * np.sum(g * inverse2, axis=-1)) / sum_g**2
        n = nu[..., None]
        weight = np.maximum(c2 + 2 * n * r + n * n * g, 0.0)
        power = np.sum(weight * inverse2, axis=-1)
        dpower = np.sum(-2 * weight * inverse2 * inverse + 2 * (r + n * g) * dnu[..., None] * inverse2, axis=-1)
        return nu, power ** -0.5 - 1.0, -0.5 * power ** -1.5 * dpower

    zero = np.zeros(goal.shape)
    low, high = zero, np.full(goal.shape, np.inf)
    free = np.all(d > 0, axis=-1)
    if np.any(free):
        with np.errstate(divide="ignore", invalid="ignore"):
            free &= at(zero)[1] >= 0
    mu = np.where(free, 0.0, np.maximum(start, 1e-12 * (np.max(d, axis=-1) + 1e-300)))
    nu = np.zeros(goal.shape)
    searching = ~free
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for _ in range(FLOOR_STEPS):
            nu_mu, phi, dphi = at(mu)
            nu = np.where(searching, nu_mu, nu)
            searching &= np.abs(phi) > FLOOR_POWER_TOL
            if not np.any(searching):
                break
            low, high = np.where(searching & (phi < 0), mu, low), np.where(searching & (phi > 0), mu, high)
            step = mu - phi / dphi
            inside = np.isfinite(step) & (step > low) & (step < high)
            fallback = np.where(np.isfinite(high), 0.5 * (low + high), 4 * np.maximum(mu, low))
            mu = np.where(searching, np.where(inside, step, fallback), mu)
    # A search that has not converged keeps the feasible end of its bracket (power ≤ 1, so the step's scaling
    # raises L), where it has one.
    done_high = searching & np.isfinite(high)
    if np.any(done_high):
        nu = np.where(done_high, at(np.where(done_high, high, mu))[0], nu)
        mu = np.where(done_high, high, mu)
    return mu, nu


def _squarem(slots: _Slots, V: np.ndarray, weight: np.ndarray, max_cycles: int, tol: float):
    """Iterate the WMMSE step from V (P, N, K), one problem per row, with SQUAREM extrapolation (Varadhan and
    Roland, 2008): from V, V1 = F(V) and V2 = F(V1) it tries F(V − 2αr + α²v), r = V1 − V, v = V2 − 2V1 + V,
    α = −‖r‖/‖v‖ ≤ −1, and keeps the better of that and V2, never a worse point than V. A cycle costs three
    steps and usually gains as much as dozens of plain ones. Problems leave the loop when a cycle's relative gain
    is below ``tol``. Returns V, objective (P,), converged (P,) and the WMMSE steps run."""
    value = _feasible_objective(slots, V, weight)
    converged = np.zeros(value.shape, dtype=bool)
    active = np.arange(len(value))
    mu = None  # each problem's last power multiplier, once it has one
    steps = 0
    for _ in range(max_cycles):
        if not len(active):
            break
        sub, w, V0, v0 = _subset(slots, active), weight[active], V[active], value[active]
        V1, mu1 = _wmmse_step(sub, V0, w, None if mu is None else mu[active])
        V2, mu2 = _wmmse_step(sub, V1, w, mu1)
        r, v = V1 - V0, V2 - 2 * V1 + V0
        norm_r = np.sqrt(np.sum(r.real**2 + r.imag**2, axis=(-2, -1)))
        norm_v = np.sqrt(np.sum(v.real**2 + v.imag**2, axis=(-2, -1)))
        alpha = np.minimum(-norm_r / np.where(norm_v > 0, norm_v, 1.0), -1.0)[:, None, None]
        V3, mu3 = _wmmse_step(sub, _unit_power(V0 - 2 * alpha * r + alpha**2 * v), w, mu2)
        mu = np.zeros(len(value)) if mu is None else mu
        mu[active] = mu3
        steps += 3
        f2, f3 = _feasible_objective(sub, V2, w), _feasible_objective(sub, V3, w)
        candidate = np.where((f3 >= f2)[:, None, None], V3, V2)
        new = np.maximum(f2, f3)
        better = new >= v0
        V[active] = np.where(better[:, None, None], candidate, V0)
        value[active] = np.maximum(new, v0)
        done = (new - v0) <= tol * np.maximum(np.abs(v0), 1e-12)
        converged[active[done]] = True
        active = active[~done]
    return V, value, converged, steps


def _tiled(slots: _Slots, copies: int) -> _Slots:
    """The B slots repeated ``copies`` times, copy-major: row c·B + b is slot b."""
    return _Slots(np.tile(slots.a, (copies, 1, 1)), np.tile(slots.e, (copies, 1)), np.tile(slots.snr_max, copies),
                  None if slots.goal is None else np.tile(slots.goal, copies))


def _best_of_starts(slots: _Slots, starts: np.ndarray, weight: np.ndarray, max_cycles: int, tol: float):
    """Run every start (S, B, N, K) at weights (B,) for SCREEN_CYCLES cycles, go on from each slot's SCREEN_KEEP
    best to convergence, and keep each slot's best: V (B, N, K), converged (B,) and the WMMSE steps of the
    longest run. Each slot's answer depends on its own starts alone."""
    n_starts, batch = starts.shape[:2]
    screen = min(SCREEN_CYCLES, max_cycles)
    V, value, screened, steps = _squarem(_tiled(slots, n_starts), starts.reshape((-1,) + starts.shape[2:]).copy(),
                                         np.tile(weight, n_starts), screen, tol)
    keep = min(SCREEN_KEEP, n_starts)
    # A stable sort, so that ties keep the starts' order on every machine.
    leaders = np.argsort(-value.reshape(n_starts, batch), axis=0, kind="stable")[:keep]  # (keep, B)
    V = V.reshape((n_starts, batch) + V.shape[1:])[leaders, np.arange(batch)]
    V, value, converged, more = _squarem(_tiled(slots, keep), V.reshape((-1,) + V.shape[2:]),
                                         np.tile(weight, keep), max_cycles - screen, tol)
    converged |= screened.reshape(n_starts, batch)[leaders, np.arange(batch)].reshape(-1)
    best = np.argmax(value.reshape(keep, batch), axis=0)
    rows = best * batch + np.arange(batch)
    return V[rows], converged[rows], steps + more


def _padded(V: np.ndarray, columns: int) -> np.ndarray:
    """V (..., N, K) with zero columns appended up to ``columns`` (M+N: the sensing block padded)."""
    out = np.zeros(V.shape[:-1] + (columns,), dtype=complex)
    out[..., : V.shape[-1]] = V
    return out


def solve_slots(
    Hc: np.ndarray,
    hs: np.ndarray,
    scenario: Scenario,
    lam: float | np.ndarray = 0.0,
    snr_target: float | np.ndarray | None = None,
    max_cycles: int = 100,
    tol: float = 1e-10,
    seed: int = 0,
) -> EngineResult:
    """Solve the per-slot problem for a batch of slots.

    Hc: complex (B, N, M); hs: complex (B, N); lam: λ ≥ 0, scalar or (B,); snr_target: Γ_b (linear), scalar or
    (B,), or None. ``seed`` fixes the random starts, so each slot's answer is a function of its own inputs
    alone, whatever else is in the batch. Never raises
    on a bad slot: its status says what happened.
    """
    s = scenario
    Hc = np.asarray(Hc, dtype=complex)
    hs = np.asarray(hs, dtype=complex)
    batch = Hc.shape[0]
    lam = np.broadcast_to(np.asarray(lam, dtype=float), (batch,))
    valid = np.all(np.isfinite(Hc), axis=(-2, -1)) & np.all(np.isfinite(hs), axis=-1) & np.isfinite(lam) & (lam >= 0)
    target = None if snr_target is None else np.broadcast_to(np.asarray(snr_target, dtype=float), (batch,))
    if target is not None:
        valid &= np.isfinite(target)
    Hc_ok = np.where(valid[:, None, None], Hc, 1.0)
    hs_ok = np.where(valid[:, None], hs, 1.0)
    slots = _normalise(Hc_ok, hs_ok, s)
    starts = _starts(Hc_ok, slots, s, seed)
    weight = np.where(valid, lam, 0.0) / s.snr_min_lin * slots.snr_max
    V, converged, iterations = _best_of_starts(slots, starts, weight, max_cycles, tol)
    status = np.where(converged, "optimal", "max_iter").astype(object)

    V = _padded(V, s.n_antennas + s.n_uavs)
    if target is not None:
        goal = np.where(valid, target, 0.0) / slots.snr_max  # as sensing energy
        infeasible = goal > 1.0
        short = (_sensing_energy(slots, V) < goal) & ~infeasible
        if np.any(short):
            # From every start, and from the unconstrained answer, each moved onto the floor by the repair, the
            # iteration keeps the SNR target at every step.
            # Points on the penalty path (more weight on the SNR) add starts near the target's SNR; each is followed
            # from the previous one, from the unconstrained answer on (on `bench engine`'s target problems of seeds
            # 0 and 1 never worse than running every start at each weight, better by > 0.1 % on 3 of 240, and the
            # target problems 10 % faster).
            sub = _subset(slots, short)
            path, point = [], V[short][..., : s.n_uavs + 1]
            for nu in PENALTY_PATH:
                point = _squarem(sub, point.copy(), weight[short] + nu, max_cycles, tol)[0]
                path.append(point)
            sub = _Slots(sub.a, sub.e, sub.snr_max, goal[short])
            floored = np.stack([_repair_energy(sub, V0, sub.goal)
                                for V0 in (*starts[:, short], V[short][..., : s.n_uavs + 1], *path)])
            V_short, converged_short, more = _best_of_starts(sub, floored, weight[short],
                                                             min(max_cycles, FLOORED_MAX_CYCLES), max(tol, FLOORED_TOL))
            V[short] = _padded(V_short, s.n_antennas + s.n_uavs)
            status[short] = np.where(converged_short, "optimal", "max_iter")
            iterations = max(iterations, more)
        V[infeasible] = _padded(_matched(slots, infeasible, s.n_uavs + 1, s.n_uavs), s.n_antennas + s.n_uavs)
        status[infeasible] = "infeasible"

    W = np.sqrt(s.p_max_w) * V
    W[~valid] = 0.0
    status[~valid] = "invalid_input"
    rate = np.where(valid, sum_rate(Hc_ok, W, s.noise_uav_w), np.nan)
    snr = np.where(valid, sensing_snr(hs_ok, W, s.noise_gbs_w, s.sensing_gain_lin), np.nan)
    return EngineResult(W=W, rate=rate, snr=snr, objective=rate + lam / s.snr_min_lin * snr,
                        status=status, iterations=iterations)


def refine_slots(Hc: np.ndarray, hs: np.ndarray, scenario: Scenario, W: np.ndarray, lam: float | np.ndarray = 0.0,
                 max_cycles: int = 5) -> np.ndarray:
    """Improve the beams W (B, N, M+N) of B slots (Hc (B, N, M), hs (B, N)) by at most ``max_cycles`` SQUAREM
    cycles of the engine's iteration at λ (scalar or (B,)), without an SNR target, started from W alone: its M
    beams and first sensing column, which are all the engine uses without a target. For a caller whose channels
    move a little between calls and who cannot afford ``solve_slots``'s starts each time. The objective never
    falls below that of W's columns scaled to full power. Returns W (B, N, M+N) in watts."""
    s = scenario
    slots = _normalise(np.asarray(Hc, dtype=complex), np.asarray(hs, dtype=complex), s)
    weight = np.broadcast_to(np.asarray(lam, dtype=float), (len(slots.a),)) / s.snr_min_lin * slots.snr_max
    V = _unit_power(np.asarray(W, dtype=complex)[..., : s.n_uavs + 1])
    V, _, _, _ = _squarem(slots, V, weight, max_cycles, tol=1e-10)
    return np.sqrt(s.p_max_w) * _padded(V, s.n_antennas + s.n_uavs)


def _subset(slots: _Slots, mask: np.ndarray) -> _Slots:
    return _Slots(slots.a[mask], slots.e[mask], slots.snr_max[mask], None if slots.goal is None else slots.goal[mask])


def _repair_energy(slots: _Slots, V: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Move the least share θ of the power to the matched beam, in a column of its own, so that the sensing
    energy (linear in θ: (1−θ)E + θ) reaches ``goal`` (B,) ≤ 1. V (B, N, K) → (B, N, K+1) with N ≥ 2."""
    if V.shape[-2] == 1:  # one antenna: every unit-power V already has all its energy on the target
        return V
    energy = _sensing_energy(slots, V)
    aim = np.minimum(goal * (1 + 1e-12), 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        theta = np.where(energy < aim, (aim - energy) / (1.0 - energy), 0.0)
    theta = np.clip(np.nan_to_num(theta, nan=1.0), 0.0, 1.0)
    return np.concatenate([np.sqrt(1 - theta)[:, None, None] * V, np.sqrt(theta)[:, None, None] * slots.e[..., None]],
                          axis=-1)


def _matched(slots: _Slots, mask: np.ndarray, columns: int, m: int) -> np.ndarray:
    """All power on the matched sensing beam (the first sensing column) for the slots in ``mask``."""
    V = np.zeros((int(np.sum(mask)), slots.e.shape[-1], columns), dtype=complex)
    V[:, :, m] = slots.e[mask]
    return V
