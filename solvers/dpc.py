"""The per-slot DPC sum-capacity bound (methods.md §2).

For UAV channels H_c = [h_1 … h_M] (N, M) and power P_max, the sum capacity of the MISO broadcast channel
(dirty-paper coding, no sensing requirement) equals, by MAC–BC duality, the sum capacity of the dual uplink under
a sum-power constraint. With powers as shares p of P_max and s = P_max/σ² (σ² the UAVs' noise power),

    C = max_{p ≥ 0, Σ p_m ≤ 1} f(p),   f(p) = log2 det(I_N + s Σ_m p_m conj(h_m) h_m^T)   [bps/Hz],

a concave maximisation. DPC achieves C and no linear beamformer does better with the same power, so C bounds the
sum-rate of every beamformer for that slot. Two solvers compute it:

- ``dual_mac_capacity`` (what ``dpc_bound`` uses): all slots at once in numpy. By Sylvester's identity
  f(p) = log2 det(I_M + D Γ D) with the M×M Gram matrix Γ = s H_c^T conj(H_c) and D = diag(√p); the gradient is
  g_m = ∂f/∂p_m = Q_mm / ln 2 with Q = Γ (I + PΓ)⁻¹, and the Hessian is −|Q_mk|² / ln 2. Sequential quadratic
  programming: each step maximises the exact second-order model of f over the simplex (an M-variable QP, solved
  exactly: its optimal support is guessed from the previous step and verified by the QP's KKT conditions, else
  found by trying every support), then an Armijo line search along the step. Every iterate is feasible, and near
  the optimum the step is Newton's on the optimal support, so the gap falls quadratically (3–5 steps on the
  benchmark's channels). f comes from an LDLᴴ factorisation summed with log1p, so it keeps full relative
  accuracy at low SNR, where the certificate's 1e−9 would otherwise be below f's rounding error.
  Certificate: f is concave, so for a feasible p and every feasible q, f(q) ≤ f(p) + g·(q − p); hence
  C ≤ f(p) + max_m g_m − g·p (the Frank–Wolfe gap: a linear function's maximum over {q ≥ 0, Σ q ≤ 1}, g ≥ 0).
  The value returned is that upper end, f(p) + gap, at a p whose gap is ≤ 1e−9 f(p), raised by 1e−12 relative
  against rounding: an upper bound on C by construction, and within 1e−9 relative of it. A slot that does not
  certify is left to the reference path.
- ``dpc_sum_capacity``: one slot in CVXPY, solved by Clarabel: the independent reference the tests compare
  against, and the fallback. Compiled once per (N, M); the complex determinant is half the log-det of its real
  representation. Clarabel can stop short (InsufficientProgress) on nearly parallel channels, where it gives NaN.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import cvxpy as cp
import numpy as np

from lscbench.model.channel import uav_channels
from lscbench.model.scenario import Scenario
from solvers.hermitian import real_form

LN2 = np.log(2.0)

GAP_RTOL = 1e-9
"""A slot is certified when its Frank–Wolfe gap is at most this share of f(p)."""
MAX_STEPS = 50
"""SQP steps before the uncertified slots are given up (to the fallback); slots typically certify in 3–6."""
MAX_ENUMERATED_M = 10
"""Largest M whose QP may try all 2^M − 1 supports; beyond it every slot goes to the fallback."""
ARMIJO = 1e-4
"""Sufficient-increase constant of the line search."""
ROUNDING = 1e-13
"""Relative slack of the line search: near the optimum f changes by less than its rounding error."""
MAX_HALVINGS = 40
"""Line-search halvings before a slot counts as stalled."""
BOUND_MARGIN = 1e-12
"""Relative allowance added to the certified value: f and g are computed in floating point, and a beamformer
that achieves the capacity (one UAV, or parallel ones) must not edge past the bound by a rounding error."""
RIDGE = 1e-12
"""Relative ridge on the model's curvature |Q|², singular for exactly parallel channels (whose split is free)."""


@dataclass(frozen=True)
class DualMACSolution:
    """``dual_mac_capacity`` per slot; every array has the channels' leading shape (...)."""

    capacity: np.ndarray
    """Certified upper bound on the sum capacity, (f(p) + gap)·(1 + BOUND_MARGIN), bps/Hz (NaN where
    ``certified`` is False)."""
    achieved: np.ndarray
    """f(p) at the returned powers, bps/Hz: a lower bound on the sum capacity (the dual uplink achieves it)."""
    powers: np.ndarray
    """(..., M) dual uplink powers p as shares of P_max, p ≥ 0, Σ p = 1."""
    gap: np.ndarray
    """Frank–Wolfe gap max_m g_m − g·p at the returned powers, bps/Hz: achieved ≤ C ≤ achieved + gap."""
    certified: np.ndarray
    """bool: gap ≤ rtol·f(p) was reached within the step budget."""


def _log_det_one_plus(C: np.ndarray) -> np.ndarray:
    """log det(I + C) in nats for Hermitian PSD C (B, M, M) → (B,), to a few ε relative however small C is.

    An LDLᴴ factorisation of I + C whose pivots d_i ≥ 1 are kept as their excess c_i = d_i − 1
    = C_ii − Σ_{j<i} |ℓ_ij|² d_j, so f = Σ log1p(c_i). Taking the log of a pivot formed as 1 + c_i would carry
    an absolute error ε, a relative error ε/c_i at low SNR (log(1 + 1e−8) keeps 8 correct digits).
    """
    m = C.shape[-1]
    L = np.zeros_like(C)
    d = np.zeros(C.shape[:-1])
    f = np.zeros(C.shape[0])
    for i in range(m):
        Ld = L[:, i, :i] * d[:, :i]  # ℓ_ij d_j, j < i
        c = np.real(C[:, i, i]) - np.real(np.sum(Ld * np.conj(L[:, i, :i]), axis=-1))
        d[:, i] = 1.0 + c
        f += np.log1p(c)
        # ℓ_ki = (C_ki − Σ_j ℓ_kj d_j conj(ℓ_ij)) / d_i for k > i (I is diagonal, so off it I + C = C).
        below = C[:, i + 1 :, i] - (L[:, i + 1 :, :i] @ np.conj(Ld)[:, :, None])[..., 0]
        L[:, i + 1 :, i] = below / d[:, i, None]
    return f


def _evaluate(gram: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """f(p) in nats (B,), its gradient g (B, M) in nats per share and Q (B, M, M), the Hessian being −|Q|².

    gram: Γ (B, M, M) Hermitian PSD; p: (B, M) feasible powers, zeros allowed. Everything is M×M: I + DΓD has
    eigenvalues ≥ 1, so its factorisation and solve are safe however small some p_m is.
    """
    d = np.sqrt(p)
    dg = d[:, :, None] * gram  # D Γ
    C = dg * d[:, None, :]  # D Γ D, Hermitian PSD
    f = _log_det_one_plus(C)
    # Γ Hermitian, so (DΓ)^H = Γ D, and Q = Γ − Γ D (I + DΓD)⁻¹ D Γ = Γ (I + P Γ)⁻¹ (Woodbury).
    Q = gram - np.conj(np.swapaxes(dg, -1, -2)) @ np.linalg.solve(np.eye(gram.shape[-1]) + C, dg)
    g = np.real(np.diagonal(Q, axis1=-2, axis2=-1))
    return f, g, Q


@lru_cache(maxsize=None)
def _all_supports(m: int) -> np.ndarray:
    """Every nonempty subset of the M users as a 0/1 float mask (2^M − 1, M)."""
    codes = np.arange(1, 2**m)
    return ((codes[:, None] >> np.arange(m)) & 1).astype(float)


def _qp_on_supports(
    p: np.ndarray, g: np.ndarray, K: np.ndarray, F: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The model's maximiser over {x : Σ x = 1, x_m = 0 off the support}, for S supports per slot.

    Model: g·d − ½ dᵀKd with d = x − p. p, g (B, M); K (B, M, M) PD; F (B, S, M) 0/1 support masks.
    Returns x (B, S, M), the model's value (B, S), −inf where x is not ≥ 0, and whether x satisfies the
    QP's KKT conditions on the whole simplex (x ≥ 0 and no user off the support would gain), (B, S).
    """
    m = p.shape[-1]
    Z = 1.0 - F
    pz = p[:, None, :] * Z  # the powers the support sets to zero: d = −p there
    # Stationarity on the support: K_FF d_F = g_F + K_FZ p_Z − ν 1, with Σ_F d_F = Σ_Z p_Z.
    rhs = F * (g[:, None, :] + np.swapaxes(K @ np.swapaxes(pz, -1, -2), -1, -2))
    Kt = K[:, None] * (F[..., :, None] * F[..., None, :]) + Z[..., :, None] * np.eye(m)
    sol = np.linalg.solve(Kt, np.stack([rhs, F], axis=-1))
    u, v = sol[..., 0], sol[..., 1]
    nu = (np.sum(F * u, axis=-1) - np.sum(pz, axis=-1)) / np.sum(F * v, axis=-1)
    x = F * (p[:, None, :] + u - nu[..., None] * v)
    d = x - p[:, None, :]
    Kd = np.swapaxes(K @ np.swapaxes(d, -1, -2), -1, -2)
    slope = g[:, None, :] - Kd  # the model's gradient at x: ν on the support
    feasible = np.all(x >= 0.0, axis=-1)
    value = np.where(feasible, np.sum(d * (g[:, None, :] - 0.5 * Kd), axis=-1), -np.inf)
    scale = np.max(np.abs(g), axis=-1)[:, None, None]
    kkt = feasible & np.all(Z * (slope - nu[..., None]) <= 1e-12 * scale, axis=-1)
    return x, value, kkt


def _qp_step(p: np.ndarray, g: np.ndarray, Q: np.ndarray, guess: np.ndarray) -> np.ndarray:
    """The maximiser x (B, M) over the simplex of f's second-order model at p (g, Q from ``_evaluate``).

    The model is concave, so a support whose equality-constrained maximiser meets the KKT conditions gives the
    global maximiser. ``guess`` (B, M) bool is tried first (the previous step's support, right near the optimum);
    slots where it fails try every support and keep the feasible one of highest model value (the maximiser has
    some support, and is feasible).
    """
    m = p.shape[-1]
    K = np.abs(Q) ** 2
    ridge = np.maximum(RIDGE * np.max(np.diagonal(K, axis1=-2, axis2=-1), axis=-1), np.finfo(float).tiny)
    K = K + ridge[:, None, None] * np.eye(m)
    x, _, kkt = _qp_on_supports(p, g, K, guess[:, None, :].astype(float))
    x = x[:, 0]
    redo = np.flatnonzero(~kkt[:, 0])
    if redo.size:
        supports = np.broadcast_to(_all_supports(m), (redo.size, 2**m - 1, m))
        xs, value, _ = _qp_on_supports(p[redo], g[redo], K[redo], supports)
        x[redo] = xs[np.arange(redo.size), np.argmax(value, axis=-1)]
    # Σ x = 1 holds only to rounding relative to the solve's terms (~1e−11 when the users' gains span 1e12);
    # an x above the simplex would make f(x) and the certificate too large, so project it back.
    x = np.maximum(x, 0.0)
    return x / np.sum(x, axis=-1, keepdims=True)


def dual_mac_capacity(
    Hc: np.ndarray, snr: float, rtol: float = GAP_RTOL, max_steps: int = MAX_STEPS
) -> DualMACSolution:
    """Sum capacity of the dual MAC for many slots at once, each with a duality-gap certificate.

    Hc: complex (..., N, M) UAV channels; snr: s = P_max/σ² (linear, W/W). Returns per slot the certified upper
    bound (f(p) + gap)·(1 + BOUND_MARGIN) in bps/Hz, with gap ≤ rtol·f(p) (see the module docstring). Slots with
    non-finite channels, or that do not certify within ``max_steps`` SQP steps (or M > MAX_ENUMERATED_M), have
    ``certified`` False and capacity NaN.
    """
    Hc = np.asarray(Hc, dtype=complex)
    lead, (n, m) = Hc.shape[:-2], Hc.shape[-2:]
    H = Hc.reshape(-1, n, m)
    count = len(H)
    gram = snr * (np.swapaxes(H, -1, -2) @ np.conj(H))  # Γ_mk = s h_m^T conj(h_k)
    gram = 0.5 * (gram + np.conj(np.swapaxes(gram, -1, -2)))  # exactly Hermitian, as the LDLᴴ assumes
    best_p = np.full((count, m), 1.0 / m)
    f_out, gap_out = np.full(count, np.nan), np.full(count, np.inf)
    certified = np.zeros(count, dtype=bool)
    finite = np.all(np.isfinite(gram), axis=(-2, -1))
    live = np.flatnonzero(finite) if m <= MAX_ENUMERATED_M else np.array([], dtype=int)
    G, P = gram[live], best_p[live]
    support = np.ones(P.shape, dtype=bool)
    f, g, Q = _evaluate(G, P) if live.size else (None, None, None)
    steps = 0
    while live.size:
        gap = np.maximum(np.max(g, axis=-1) - np.sum(P * g, axis=-1), 0.0)  # ≥ 0 on the simplex, but rounding
        better = gap < gap_out[live]  # keep each slot's point of smallest gap
        index = live[better]
        best_p[index], f_out[index], gap_out[index] = P[better], f[better], gap[better]
        certified[index] |= gap[better] <= rtol * f[better]
        keep = ~certified[live]
        if steps == max_steps or not keep.any():
            break
        live, G, P, f, g, Q, support = live[keep], G[keep], P[keep], f[keep], g[keep], Q[keep], support[keep]
        steps += 1
        x = _qp_step(P, g, Q, support)
        support = x > 0.0
        d = x - P
        slope = np.sum(g * d, axis=-1)  # ≥ ½dᵀKd ≥ 0, as the model's gain g·d − ½dᵀKd at x is ≥ 0 (x = P is allowed)
        # Armijo backtracking along the segment P → x (inside the simplex); the trial's evaluation is kept.
        alpha = np.ones(len(P))
        new = [P.copy(), f.copy(), g.copy(), Q.copy()]
        pending = np.arange(len(P))
        for _ in range(MAX_HALVINGS):
            trial = P[pending] + alpha[pending, None] * d[pending]
            trial /= np.sum(trial, axis=-1, keepdims=True)  # on the simplex to rounding, so f(trial) ≤ C
            ft, gt, Qt = _evaluate(G[pending], trial)
            base = f[pending]
            ok = ft >= base + ARMIJO * alpha[pending] * slope[pending] - ROUNDING * np.abs(base)
            for array, value in zip(new, (trial, ft, gt, Qt)):
                array[pending[ok]] = value[ok]
            pending = pending[~ok]
            if not pending.size:
                break
            alpha[pending] *= 0.5
        moved = np.ones(len(P), dtype=bool)
        moved[pending] = False  # stalled: no ascent found, so no certificate to come; left to the fallback
        P, f, g, Q = (array[moved] for array in new)
        live, G, support = live[moved], G[moved], support[moved]
    gap_out[~np.isfinite(gap_out)] = np.nan  # slots never evaluated
    capacity = np.where(certified, (f_out + gap_out) * (1.0 + BOUND_MARGIN) / LN2, np.nan)
    return DualMACSolution(
        capacity=capacity.reshape(lead), achieved=(f_out / LN2).reshape(lead), powers=best_p.reshape(*lead, m),
        gap=(gap_out / LN2).reshape(lead), certified=certified.reshape(lead),
    )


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
    """Sum capacity in bps/Hz of one slot by CVXPY + Clarabel: Hc complex (N, M). NaN if the solver fails.

    The reference path: ``dpc_bound`` uses ``dual_mac_capacity`` and comes here only for slots it cannot certify.
    """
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


def dpc_sum_capacities(Hc: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Sum capacity in bps/Hz of many slots: Hc complex (T, N, M) → (T,).

    ``dual_mac_capacity`` for all slots at once; a slot it does not certify is solved by ``dpc_sum_capacity``
    (Clarabel) instead, and is NaN if that fails too or its channel is not finite.
    """
    Hc = np.asarray(Hc)
    snr = scenario.p_max_w / scenario.noise_uav_w
    try:
        solution = dual_mac_capacity(Hc, snr, rtol=GAP_RTOL, max_steps=MAX_STEPS)  # read now: tests patch them
        out, certified = solution.capacity.copy(), solution.certified
    except np.linalg.LinAlgError:  # not expected (I + DΓD ⪰ I), but a bound must not raise through the harness
        out, certified = np.full(len(Hc), np.nan), np.zeros(len(Hc), dtype=bool)
    for t in np.flatnonzero(~certified):
        if np.all(np.isfinite(Hc[t])):
            out[t] = dpc_sum_capacity(Hc[t], scenario)
    return out


def dpc_bound(positions: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Per-slot bound along a trajectory: UAV positions u(0 … T−1) (T, M, 2) m → (T,) bps/Hz."""
    return dpc_sum_capacities(uav_channels(positions, scenario), scenario)
