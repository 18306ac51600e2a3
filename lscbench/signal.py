"""Transmit power, SINR, sum-rate and sensing SNR (system-model §6, paper eqs. 9–12).

Every function is batched: leading axes are batch axes. Channels use a plain transpose, h_m^T x.
Powers are in watts, rates in bps/Hz, SNRs as linear ratios.
"""

from __future__ import annotations

import numpy as np


def total_power(W: np.ndarray) -> np.ndarray:
    """‖W‖_F² in watts for W (..., N, K) → (...)."""
    return np.sum(np.abs(W) ** 2, axis=(-2, -1))


def scale_to_power(A: np.ndarray, p_max: float) -> np.ndarray:
    """√(P_max / ‖A‖_F²) · A (paper eq. 19): (..., N, K) → same shape with ‖W‖_F² = P_max.

    An all-zero A carries no direction and stays zero.
    """
    norm2 = total_power(A)
    factor = np.sqrt(p_max / np.where(norm2 > 0, norm2, 1.0)) * (norm2 > 0)
    return A * factor[..., None, None]


def received_gains(Hc: np.ndarray, W: np.ndarray) -> np.ndarray:
    """|h_m^T w_k|² for Hc (..., N, M) and W (..., N, K) → (..., M, K), in watts per unit noise-free power."""
    G = np.swapaxes(Hc, -1, -2) @ W
    return G.real**2 + G.imag**2


def sinr(Hc: np.ndarray, W: np.ndarray, noise_power: float) -> np.ndarray:
    """SINR_m = |h_m^T w_m|² / (Σ_{k≠m} |h_m^T w_k|² + σ²) (paper eq. 10) → (..., M).

    Hc: complex (..., N, M); W = [W_c, W_s]: complex (..., N, M+N); the first M columns serve UAVs 0 … M−1.
    """
    gains = received_gains(Hc, W)
    m = Hc.shape[-1]
    signal = np.diagonal(gains[..., :m], axis1=-2, axis2=-1)
    interference = np.sum(gains, axis=-1) - signal
    return signal / (interference + noise_power)


def sum_rate(Hc: np.ndarray, W: np.ndarray, noise_power: float) -> np.ndarray:
    """R = Σ_m log2(1 + SINR_m) in bps/Hz (paper eq. 11) → (...)."""
    return np.sum(np.log2(1.0 + sinr(Hc, W, noise_power)), axis=-1)


def sensing_snr(hs: np.ndarray, W: np.ndarray, noise_power: float, gain: float) -> np.ndarray:
    """SNR = G_s ‖H_s W‖_F² / σ_b² with H_s = h_s h_s^T (paper eq. 12, system-model §6) → (...).

    hs: complex (..., N); W: complex (..., N, K); ``gain`` is G_s, linear.
    Since H_s is rank one, ‖H_s W‖_F² = ‖h_s‖² · ‖h_s^T W‖².
    """
    proj = (hs[..., None, :] @ W)[..., 0, :]
    energy = np.sum(np.abs(hs) ** 2, axis=-1) * np.sum(proj.real**2 + proj.imag**2, axis=-1)
    return gain * energy / noise_power


def max_sensing_snr(hs: np.ndarray, p_max: float, noise_power: float, gain: float) -> np.ndarray:
    """The largest SNR any W with ‖W‖_F² ≤ P_max reaches: G_s P_max ‖h_s‖⁴ / σ_b² → (...).

    ‖H_s‖₂ = ‖h_s‖² because H_s = h_s h_s^T has rank one; the maximiser puts all power on conj(h_s).
    """
    return gain * p_max * np.sum(np.abs(hs) ** 2, axis=-1) ** 2 / noise_power
