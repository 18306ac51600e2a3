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
