"""Transmit power, SINR, sum-rate and sensing SNR (system-model §6, paper eqs. 9–12).

Every function is batched: leading axes are batch axes. Channels use a plain transpose, h_m^T x.
Powers are in watts, rates in bps/Hz, SNRs as linear ratios. Every function runs on numpy arrays or torch
tensors (``lscbench.model.arrays``); on torch the results are differentiable.
"""

from __future__ import annotations

from lscbench.model.arrays import namespace


def _abs2(xp, z):
    """|z|² elementwise, real; written through Re and Im so that torch differentiates it everywhere."""
    return xp.real(z) ** 2 + xp.imag(z) ** 2


def total_power(W):
    """‖W‖_F² in watts for W (..., N, K) → (...)."""
    xp = namespace(W)
    return xp.sum(_abs2(xp, W), axis=(-2, -1))


def scale_to_power(A, p_max: float):
    """√(P_max / ‖A‖_F²) · A (paper eq. 19): (..., N, K) → same shape with ‖W‖_F² = P_max.

    An all-zero A carries no direction and stays zero.
    """
    xp = namespace(A)
    norm2 = total_power(A)
    nonzero = norm2 > 0
    factor = xp.sqrt(p_max / xp.where(nonzero, norm2, xp.ones_like(norm2))) * xp.astype(nonzero, norm2.dtype)
    return A * factor[..., None, None]


def received_gains(Hc, W):
    """|h_m^T w_k|² for Hc (..., N, M) and W (..., N, K) → (..., M, K), in watts per unit noise-free power."""
    xp = namespace(Hc, W)
    return _abs2(xp, xp.matrix_transpose(Hc) @ W)


def sinr(Hc, W, noise_power: float):
    """SINR_m = |h_m^T w_m|² / (Σ_{k≠m} |h_m^T w_k|² + σ²) (paper eq. 10) → (..., M).

    Hc: complex (..., N, M); W = [W_c, W_s]: complex (..., N, M+N); the first M columns serve UAVs 0 … M−1.
    """
    xp = namespace(Hc, W)
    gains = received_gains(Hc, W)
    m = Hc.shape[-1]
    signal = xp.linalg.diagonal(gains[..., :m])
    interference = xp.sum(gains, axis=-1) - signal
    return signal / (interference + noise_power)


def sum_rate(Hc, W, noise_power: float):
    """R = Σ_m log2(1 + SINR_m) in bps/Hz (paper eq. 11) → (...)."""
    xp = namespace(Hc, W)
    return xp.sum(xp.log2(1.0 + sinr(Hc, W, noise_power)), axis=-1)


def sensing_snr(hs, W, noise_power: float, gain: float):
    """SNR = G_s ‖H_s W‖_F² / σ_b² with H_s = h_s h_s^T (paper eq. 12, system-model §6) → (...).

    hs: complex (..., N); W: complex (..., N, K); ``gain`` is G_s, linear.
    Since H_s is rank one, ‖H_s W‖_F² = ‖h_s‖² · ‖h_s^T W‖².
    """
    xp = namespace(hs, W)
    proj = (hs[..., None, :] @ W)[..., 0, :]
    energy = xp.sum(_abs2(xp, hs), axis=-1) * xp.sum(_abs2(xp, proj), axis=-1)
    return gain * energy / noise_power


def max_sensing_snr(hs, p_max: float, noise_power: float, gain: float):
    """The largest SNR any W with ‖W‖_F² ≤ P_max reaches: G_s P_max ‖h_s‖⁴ / σ_b² → (...).

    ‖H_s‖₂ = ‖h_s‖² because H_s = h_s h_s^T has rank one; the maximiser puts all power on conj(h_s).
    """
    xp = namespace(hs)
    return gain * p_max * xp.sum(_abs2(xp, hs), axis=-1) ** 2 / noise_power
