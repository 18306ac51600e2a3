"""The system model's formulas written out in numpy from the spec (system-model §3, §5–§7), sharing no code with
``lscbench.model``: the independent path that tests hold the model, the env and the harness to."""

import math

import numpy as np

from lscbench.model.scenario import Scenario


def channels(xyz: np.ndarray, s: Scenario) -> np.ndarray:
    """system-model §5: h = √ω c for nodes at xyz (..., 3) → (..., N)."""
    assert not s.path_loss_on_squared_distance
    d = np.sqrt(np.sum((xyz[..., :2] - np.asarray(s.gbs_xy)) ** 2, axis=-1) + xyz[..., 2] ** 2)
    omega = 10 ** (s.ref_path_loss / 10) * (d / s.ref_distance) ** (-s.path_loss_exponent)
    n = np.arange(s.n_antennas)
    c = np.exp(1j * 2 * np.pi * s.antenna_spacing * n * (xyz[..., 2] / d)[..., None])
    return np.sqrt(omega)[..., None] * c


def uav_xyz(positions: np.ndarray, s: Scenario) -> np.ndarray:
    return np.concatenate([positions, np.full(positions.shape[:-1] + (1,), s.uav_altitude)], axis=-1)


def watts(dbm: float) -> float:
    """A power in dBm, in watts."""
    return 10 ** ((dbm - 30) / 10)


def slot_sinrs(positions: np.ndarray, W: np.ndarray, s: Scenario) -> np.ndarray:
    """system-model §6: SINR_m(t) for u(0 … T) (T+1, M, 2), W (T, N, M+N) → (T, M), linear."""
    H = channels(uav_xyz(positions[:-1], s), s)  # (T, M, N): row m is h_m
    G = np.abs(np.einsum("tmn,tnk->tmk", H, W)) ** 2  # |h_m^T w_k|²
    signal = np.einsum("tmm->tm", G[:, :, : s.n_uavs])
    return signal / (G.sum(axis=-1) - signal + watts(s.noise_uav))


def slot_rates(positions: np.ndarray, W: np.ndarray, s: Scenario) -> np.ndarray:
    """system-model §6: R(t) = Σ_m log2(1 + SINR_m) for u(0 … T) (T+1, M, 2), W (T, N, M+N) → (T,)."""
    return np.log2(1 + slot_sinrs(positions, W, s)).sum(axis=-1)


def slot_snrs(target: np.ndarray, W: np.ndarray, s: Scenario) -> np.ndarray:
    """system-model §6: SNR(t) = G_s ‖h_s h_s^T W‖_F² / σ_b² for q(0 … T) (T+1, 3) → (T,), linear."""
    hs = channels(target[:-1], s)
    Hs = hs[:, :, None] * hs[:, None, :]
    return 10 ** (s.sensing_gain_db / 10) * np.sum(np.abs(Hs @ W) ** 2, axis=(-2, -1)) / watts(s.noise_gbs)


def slot_powers(W: np.ndarray) -> np.ndarray:
    return np.sum(np.abs(W) ** 2, axis=(-2, -1))


def collisions(positions: np.ndarray, target: np.ndarray, s: Scenario) -> int:
    """system-model §7: (t, pair) below D_min, UAV–UAV and UAV–target, in 3-D, t = 0 … T."""
    xyz = uav_xyz(positions, s)
    count = 0
    for t in range(len(xyz)):
        for m in range(s.n_uavs):
            count += np.linalg.norm(xyz[t, m] - target[t]) < s.d_min
            for i in range(m + 1, s.n_uavs):
                count += np.linalg.norm(xyz[t, m] - xyz[t, i]) < s.d_min
    return int(count)


def straight_move(u: np.ndarray, end: np.ndarray, v: float) -> np.ndarray:
    """system-model §3: u + min(v, ‖u^F − u‖)·(u^F − u)/‖u^F − u‖; at u^F the UAV hovers. (2,) → (2,)."""
    gap = end - u
    norm = np.linalg.norm(gap)
    return u.copy() if norm == 0 else u + min(v, norm) * gap / norm


def rule_forces_straight(u: np.ndarray, end: np.ndarray, t: int, s: Scenario) -> bool:
    """system-model §3: the heading is applied only if ⌈‖u − u^F‖/v − 1e−9⌉ < T − t − 1."""
    return math.ceil(np.linalg.norm(u - end) / s.uav_speed - 1e-9) >= s.n_slots - t - 1
