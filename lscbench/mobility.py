"""UAV kinematics with the constrained straight-flight rule (system-model §3) and the Gauss–Markov target
(system-model §4, paper eqs. 5–6).

Positions are in metres, speeds in metres per slot, angles in radians. Batch axes come first.
"""

from __future__ import annotations

import numpy as np

# spec §9.5: an exact multiple of v must not round up.
CEIL_TOLERANCE = 1e-9


def heading_step(u: np.ndarray, heading: np.ndarray, speed: float) -> np.ndarray:
    """u + v [cos a, sin a]: positions (..., 2) and headings (...) → (..., 2)."""
    return u + speed * np.stack([np.cos(heading), np.sin(heading)], axis=-1)


def straight_step(u: np.ndarray, u_end: np.ndarray, speed: float) -> np.ndarray:
    """One straight-flight move towards ``u_end`` by min(v, ‖u^F − u‖): (..., 2) → (..., 2).

    A UAV within v of its destination lands on it exactly, so missions are met to the bit.
    """
    offset = u_end - u
    dist = np.linalg.norm(offset, axis=-1, keepdims=True)
    arrives = dist <= speed
    moved = u + speed * offset / np.where(arrives, 1.0, dist)
    return np.where(arrives, u_end, moved)


def straight_flight_path(u_start: np.ndarray, u_end: np.ndarray, n_slots: int, speed: float) -> np.ndarray:
    """Positions u(0 … T) of straight flights from u^I to u^F: (..., M, 2) → (..., T+1, M, 2)."""
    path = [np.asarray(u_start, dtype=float)]
    for _ in range(n_slots):
        path.append(straight_step(path[-1], u_end, speed))
    return np.stack(path, axis=-3)


def straight_heading(u: np.ndarray, u_end: np.ndarray) -> np.ndarray:
    """Heading (radians, in (−π, π]) of the straight flight from u to u^F; 0 for a UAV already there."""
    offset = u_end - u
    return np.arctan2(offset[..., 1], offset[..., 0])


def slots_needed(u: np.ndarray, u_end: np.ndarray, speed: float) -> np.ndarray:
    """k = ⌈‖u − u^F‖ / v − 1e−9⌉, the fewest slots to reach u^F: (..., 2) → int (...)."""
    dist = np.linalg.norm(u - u_end, axis=-1)
    return np.maximum(np.ceil(dist / speed - CEIL_TOLERANCE), 0).astype(np.int64)


def must_fly_straight(u: np.ndarray, u_end: np.ndarray, t: int, n_slots: int, speed: float) -> np.ndarray:
    """The constrained rule (paper eq. 20, zero-based): a policy heading is applied in slot t only while
    k(t) < T − t − 1; otherwise the UAV flies straight. (..., 2) → bool (...)."""
    return slots_needed(u, u_end, speed) >= n_slots - t - 1


def move_uavs(
    u: np.ndarray,
    u_end: np.ndarray,
    heading: np.ndarray,
    straight: np.ndarray,
    speed: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Move every UAV by one slot.

    u, u_end: (..., M, 2) m; heading: (..., M) rad; straight: bool (..., M), true where the UAV flies straight.
    Returns the new positions (..., M, 2) and the headings actually flown (..., M), wrapped to (−π, π].
    """
    straight = np.asarray(straight, dtype=bool)
    new_u = np.where(straight[..., None], straight_step(u, u_end, speed), heading_step(u, heading, speed))
    flown = np.where(straight, straight_heading(u, u_end), wrap_angle(heading))
    return new_u, flown


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angle(s) in radians → (−π, π]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


def gauss_markov_angles(
    angle0: float, memory: float, mean: float, std: float, noise: np.ndarray
) -> np.ndarray:
    """Angles of paper eq. 5: a(t) = μ a(t−1) + (1−μ) ξ + √(1−μ²) n(t) for t ≥ 1, a(0) = angle0.

    ``noise`` (..., T−1) holds standard-normal draws, scaled here by ``std``; returns (..., T) radians
    (all arguments in radians).
    """
    noise = np.asarray(noise, dtype=float)
    out = np.empty(noise.shape[:-1] + (noise.shape[-1] + 1,))
    out[..., 0] = angle0
    innovation = (1.0 - memory) * mean + np.sqrt(1.0 - memory**2) * std * noise
    for t in range(1, out.shape[-1]):
        out[..., t] = memory * out[..., t - 1] + innovation[..., t - 1]
    return out


def target_path(q0, speed: float, azimuth: np.ndarray, elevation: np.ndarray) -> np.ndarray:
    """Target positions of paper eq. 6: q(t+1) = q(t) + v_tar [cos ϕ cos φ, cos ϕ sin φ, sin ϕ](t).

    azimuth φ, elevation ϕ: (..., T) radians → positions (..., T+1, 3) m, starting at q0.
    """
    step = speed * np.stack(
        [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)], axis=-1
    )
    start = np.broadcast_to(np.asarray(q0, dtype=float), step.shape[:-2] + (1, 3))
    return np.concatenate([start, start + np.cumsum(step, axis=-2)], axis=-2)
