"""The constraint checks of system-model §7, on whole trajectories.

Shapes: UAV positions (..., T+1, M, 2) in metres at a common altitude, target (..., T+1, 3) in metres,
beamformers (..., T, N, M+N) complex, per-slot SNRs (..., T) linear.
"""

from __future__ import annotations

import numpy as np

from lscbench.channel import uav_xyz
from lscbench.signal import total_power

POWER_RTOL = 1e-6
MISSION_ATOL = 1e-6
SPEED_RTOL = 1e-6


def pairwise_uav_distances(positions: np.ndarray, altitude: float) -> np.ndarray:
    """3-D distances between UAVs: (..., M, 2) → (..., M, M), zero on the diagonal."""
    xyz = uav_xyz(positions, altitude)
    diff = xyz[..., :, None, :] - xyz[..., None, :, :]
    return np.sqrt(np.sum(diff**2, axis=-1))


def target_distances(positions: np.ndarray, altitude: float, target: np.ndarray) -> np.ndarray:
    """3-D distance from each UAV to the target: (..., M, 2) and (..., 3) → (..., M)."""
    return np.linalg.norm(uav_xyz(positions, altitude) - target[..., None, :], axis=-1)


def collision_violations(positions: np.ndarray, altitude: float, target: np.ndarray, d_min: float) -> np.ndarray:
    """Violations at each time: unordered UAV pairs closer than D_min plus UAVs closer than D_min to the target.

    positions (..., M, 2), target (..., 3) → int (...). Applied to (..., T+1, M, 2) it counts per slot.
    All UAVs fly at ``altitude``, so UAV–UAV distances are horizontal; squared distances avoid square roots.
    """
    m = positions.shape[-2]
    i, j = np.triu_indices(m, k=1)
    pair = positions[..., i, :] - positions[..., j, :]
    close_pairs = pair[..., 0] ** 2 + pair[..., 1] ** 2 < d_min**2
    to_target = positions - target[..., None, :2]
    dz2 = (altitude - target[..., 2:3]) ** 2
    close_target = to_target[..., 0] ** 2 + to_target[..., 1] ** 2 + dz2 < d_min**2
    return np.sum(close_pairs, axis=-1) + np.sum(close_target, axis=-1)


def collided_moves(positions: np.ndarray, altitude: float, target: np.ndarray, d_min: float) -> np.ndarray:
    """Whether the move of slot t (to u(t+1), against q(t+1)) collides: (..., T+1, M, 2) → bool (..., T)."""
    return collision_violations(positions[..., 1:, :, :], altitude, target[..., 1:, :], d_min) > 0


def mission_met(positions: np.ndarray, uav_end: np.ndarray) -> np.ndarray:
    """‖u_m(T) − u_m^F‖ ≤ 1e−6 m for every m: (..., T+1, M, 2) and (..., M, 2) → bool (...)."""
    return np.all(np.linalg.norm(positions[..., -1, :, :] - uav_end, axis=-1) <= MISSION_ATOL, axis=-1)


def speed_met(positions: np.ndarray, speed: float) -> np.ndarray:
    """Every move is at most v (relative tolerance 1e−6): (..., T+1, M, 2) → bool (...)."""
    steps = np.linalg.norm(np.diff(positions, axis=-3), axis=-1)
    return np.all(steps <= speed * (1 + SPEED_RTOL), axis=(-2, -1))


def power_met(W: np.ndarray, p_max: float) -> np.ndarray:
    """‖W(t)‖_F² ≤ P_max (1 + 1e−6) in every slot: (..., T, N, K) → bool (...)."""
    return np.all(total_power(W) <= p_max * (1 + POWER_RTOL), axis=-1)


def sensing_met(snr: np.ndarray, snr_min: float, mode: str) -> np.ndarray:
    """The sensing requirement on per-slot SNRs (..., T), linear: ``average`` compares the linear mean with
    Γ_min, ``per_slot`` every slot → bool (...)."""
    if mode == "average":
        return np.mean(snr, axis=-1) >= snr_min
    return np.all(snr >= snr_min, axis=-1)
