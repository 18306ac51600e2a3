"""The constraint checks of system-model §7, on whole trajectories.

Shapes: UAV positions (..., T+1, M, 2) in metres at a common altitude, target (..., T+1, 3) in metres,
beamformers (..., T, N, M+N) complex, per-slot SNRs (..., T) linear. Every function runs on numpy arrays or
torch tensors (``lscbench.model.arrays``).
"""

from __future__ import annotations


import functools

from lscbench.model.arrays import namespace
from lscbench.model.channel import uav_xyz
from lscbench.model.signal import total_power

POWER_RTOL = 1e-6
MISSION_ATOL = 1e-6
SPEED_RTOL = 1e-6


def pairwise_uav_distances(positions, altitude: float):
    """3-D distances between UAVs: (..., M, 2) → (..., M, M), zero on the diagonal."""
    xp = namespace(positions)
    xyz = uav_xyz(positions, altitude)
    diff = xyz[..., :, None, :] - xyz[..., None, :, :]
    return xp.sqrt(xp.sum(diff**2, axis=-1))


def target_distances(positions, altitude: float, target):
    """3-D distance from each UAV to the target: (..., M, 2) and (..., 3) → (..., M)."""
    xp = namespace(positions, target)
    return xp.linalg.vector_norm(uav_xyz(positions, altitude) - target[..., None, :], axis=-1)


@functools.cache
def _pairs(m: int) -> tuple[list[int], list[int]]:
    """The first and second indices of the unordered pairs i < j of m UAVs."""
    return [i for i in range(m) for _ in range(i + 1, m)], [j for i in range(m) for j in range(i + 1, m)]


def _squared_pair_separations(positions):
    """Squared distances of the unordered UAV pairs: (..., M, 2) → (..., M(M−1)/2). All UAVs fly at one
    altitude, so UAV–UAV distances are horizontal; squared distances avoid square roots."""
    xp = namespace(positions)
    first, second = _pairs(positions.shape[-2])
    pair = positions[..., first, :] - positions[..., second, :]
    return xp.sum(pair**2, axis=-1)


def _squared_separations(positions, altitude: float, target):
    """Squared distances of the unordered UAV pairs (..., M(M−1)/2) and of each UAV to the target (..., M)."""
    xp = namespace(positions, target)
    to_target = positions - target[..., None, :2]
    dz2 = (altitude - target[..., 2:3]) ** 2
    return _squared_pair_separations(positions), xp.sum(to_target**2, axis=-1) + dz2


def uav_pair_violations(positions, d_min: float):
    """UAV pairs closer than D_min, the UAV–UAV part of ``collision_violations``: (..., M, 2) → int (...)."""
    xp = namespace(positions)
    return xp.sum(xp.astype(_squared_pair_separations(positions) < d_min**2, xp.int64), axis=-1)


def collision_violations(positions, altitude: float, target, d_min: float):
    """Violations at each time: unordered UAV pairs closer than D_min plus UAVs closer than D_min to the target.

    positions (..., M, 2), target (..., 3) → int (...). Applied to (..., T+1, M, 2) it counts per slot.
    """
    xp = namespace(positions, target)
    pairs, to_target = _squared_separations(positions, altitude, target)
    limit = d_min**2
    return (xp.sum(xp.astype(pairs < limit, xp.int64), axis=-1)
            + xp.sum(xp.astype(to_target < limit, xp.int64), axis=-1))


def closeness(positions, altitude: float, target, d_min: float):
    """d²/D_min² of the unordered UAV pairs, then of each UAV to the target (the pairs of ``collision_violations``,
    in that order): (..., M, 2) and (..., 3) → (..., M(M−1)/2 + M); below 1 is a violation."""
    xp = namespace(positions, target)
    pairs, to_target = _squared_separations(positions, altitude, target)
    return xp.concat([pairs, to_target], axis=-1) / d_min**2


def collision_surrogate(positions, altitude: float, target, d_min: float, sharpness: float = 10.0):
    """A smooth stand-in for ``collision_violations`` that learners differentiate (methods.md §9): → (...).

    Σ softplus(k (1 − d²/D_min²)) / k over the same pairs, k = ``sharpness``: about the count of violations
    well inside D_min, a vanishing penalty well outside it, and a gradient pushing pairs apart in between.
    Never used to score; the harness counts ``collision_violations``.
    """
    xp = namespace(positions, target)
    z = sharpness * (1.0 - closeness(positions, altitude, target, d_min))
    softplus = xp.clip(z, min=0.0) + xp.log1p(xp.exp(-xp.abs(z)))
    return xp.sum(softplus, axis=-1) / sharpness


def collided_moves(positions, altitude: float, target, d_min: float):
    """Whether the move of slot t (to u(t+1), against q(t+1)) collides: (..., T+1, M, 2) → bool (..., T)."""
    return collision_violations(positions[..., 1:, :, :], altitude, target[..., 1:, :], d_min) > 0


def mission_met(positions, uav_end):
    """‖u_m(T) − u_m^F‖ ≤ 1e−6 m for every m: (..., T+1, M, 2) and (..., M, 2) → bool (...)."""
    xp = namespace(positions, uav_end)
    return xp.all(xp.linalg.vector_norm(positions[..., -1, :, :] - uav_end, axis=-1) <= MISSION_ATOL, axis=-1)


def speed_met(positions, speed: float):
    """Every move is at most v (relative tolerance 1e−6): (..., T+1, M, 2) → bool (...)."""
    xp = namespace(positions)
    steps = xp.linalg.vector_norm(positions[..., 1:, :, :] - positions[..., :-1, :, :], axis=-1)
    return xp.all(steps <= speed * (1 + SPEED_RTOL), axis=(-2, -1))


def power_met(W, p_max: float):
    """‖W(t)‖_F² ≤ P_max (1 + 1e−6) in every slot: (..., T, N, K) → bool (...)."""
    xp = namespace(W)
    return xp.all(total_power(W) <= p_max * (1 + POWER_RTOL), axis=-1)


def sensing_met(snr, snr_min: float, mode: str):
    """The sensing requirement on per-slot SNRs (..., T), linear: ``average`` compares the linear mean with
    Γ_min, ``per_slot`` every slot → bool (...)."""
    xp = namespace(snr)
    if mode == "average":
        return xp.mean(snr, axis=-1) >= snr_min
    return xp.all(snr >= snr_min, axis=-1)
