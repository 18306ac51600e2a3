"""Closed-form beamformers shared by the model-based methods.

Channels follow system-model §1: UAV m receives h_m^T x, so the effective downlink matrix is H_c^T.
"""

from __future__ import annotations

import numpy as np


def rzf_beams(Hc: np.ndarray, noise_power: float, power: float) -> np.ndarray:
    """Regularised zero-forcing (MMSE) beams W_c = G^H (G G^H + (M σ²/P) I)^−1, G = H_c^T, scaled to ``power``.

    Hc: complex (..., N, M) → W_c complex (..., N, M) with ‖W_c‖_F² = power (watts).
    """
    m = Hc.shape[-1]
    G = np.swapaxes(Hc, -1, -2)
    GH = np.conj(np.swapaxes(G, -1, -2))
    gram = G @ GH + (m * noise_power / max(power, 1e-300)) * np.eye(m)
    Wc = GH @ np.linalg.inv(gram)
    norm2 = np.sum(np.abs(Wc) ** 2, axis=(-2, -1), keepdims=True)
    return Wc * np.sqrt(power / norm2)


def matched_sensing_beam(hs: np.ndarray, power: float) -> np.ndarray:
    """W_s with all ``power`` on conj(h_s) in its first column: hs (..., N) → complex (..., N, N).

    It maximises ‖H_s W_s‖_F² for H_s = h_s h_s^T.
    """
    n = hs.shape[-1]
    Ws = np.zeros(hs.shape + (n,), dtype=complex)
    Ws[..., :, 0] = np.sqrt(power) * np.conj(hs) / np.linalg.norm(hs, axis=-1, keepdims=True)
    return Ws


def beam_covariances(W: np.ndarray, n_uavs: int) -> np.ndarray:
    """The covariances of W = [W_c, W_s] (..., N, M+N): R_m = w_m w_m^H for each UAV and R_s = W_s W_s^H last,
    (..., M+1, N, N), in the units of W squared."""
    Wc, Ws = W[..., :n_uavs], W[..., n_uavs:]
    Rc = np.einsum("...im,...jm->...mij", Wc, np.conj(Wc))
    Rs = Ws @ np.conj(np.swapaxes(Ws, -1, -2))
    return np.concatenate([Rc, Rs[..., None, :, :]], axis=-3)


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
