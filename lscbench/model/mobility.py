"""UAV kinematics with the constrained straight-flight rule (system-model §3) and the Gauss–Markov target
(system-model §4, paper eqs. 5–6).

Positions are in metres, speeds in metres per slot, angles in radians. Batch axes come first. Every function runs
on numpy arrays or torch tensors (``lscbench.model.arrays``).
"""

from __future__ import annotations

import math

from lscbench.model.arrays import array_device, as_real, namespace

# spec §9.5: an exact multiple of v must not round up.
CEIL_TOLERANCE = 1e-9


def heading_step(u, heading, speed: float):
    """u + v [cos a, sin a]: positions (..., 2) and headings (...) → (..., 2)."""
    xp = namespace(u, heading)
    return u + speed * xp.stack([xp.cos(heading), xp.sin(heading)], axis=-1)


def straight_step(u, u_end, speed: float):
    """One straight-flight move towards ``u_end`` by min(v, ‖u^F − u‖): (..., 2) → (..., 2).

    A UAV within v of its destination lands on it exactly, so missions are met to the bit.
    """
    xp = namespace(u, u_end)
    offset = u_end - u
    dist = xp.linalg.vector_norm(offset, axis=-1, keepdims=True)
    arrives = dist <= speed
    moved = u + speed * offset / xp.where(arrives, xp.ones_like(dist), dist)
    return xp.where(arrives, u_end, moved)


def straight_flight_path(u_start, u_end, n_slots: int, speed: float):
    """Positions u(0 … T) of straight flights from u^I to u^F: (..., M, 2) → (..., T+1, M, 2)."""
    xp = namespace(u_start, u_end)
    path = [as_real(xp, u_start)]
    for _ in range(n_slots):
        path.append(straight_step(path[-1], u_end, speed))
    return xp.stack(path, axis=-3)


def straight_heading(u, u_end):
    """Heading (radians, in (−π, π]) of the straight flight from u to u^F; 0 for a UAV already there."""
    xp = namespace(u, u_end)
    offset = u_end - u
    return xp.atan2(offset[..., 1], offset[..., 0])


def slots_needed(u, u_end, speed: float):
    """k = ⌈‖u − u^F‖ / v − 1e−9⌉, the fewest slots to reach u^F: (..., 2) → int (...)."""
    xp = namespace(u, u_end)
    dist = xp.linalg.vector_norm(u - u_end, axis=-1)
    return xp.astype(xp.ceil(dist / speed - CEIL_TOLERANCE), xp.int64)  # dist ≥ 0: the ceiling is ≥ −0


def must_fly_straight(u, u_end, t: int, n_slots: int, speed: float):
    """The constrained rule (paper eq. 20, zero-based): a policy heading is applied in slot t only while
    k(t) < T − t − 1; otherwise the UAV flies straight. (..., 2) → bool (...)."""
    return slots_needed(u, u_end, speed) >= n_slots - t - 1


def next_positions(u, u_end, heading, straight, speed: float):
    """Every UAV's position after one slot: u, u_end (..., M, 2) m; heading (..., M) rad; straight bool (..., M),
    true where the UAV flies straight → (..., M, 2) m. On torch, a UAV that flies straight passes no gradient
    to its policy heading. For the callers that need no flown headings (rollouts, the ascent, the safety
    layer's searches), which ``move_uavs`` adds at the cost of an atan2 and a wrap per call."""
    xp = namespace(u, u_end, heading, straight)
    straight = xp.astype(xp.asarray(straight), xp.bool)
    return xp.where(straight[..., None], straight_step(u, u_end, speed), heading_step(u, heading, speed))


def move_uavs(u, u_end, heading, straight, speed: float):
    """Move every UAV by one slot.

    u, u_end: (..., M, 2) m; heading: (..., M) rad; straight: bool (..., M), true where the UAV flies straight.
    Returns the new positions (``next_positions``) and the headings actually flown (..., M), wrapped to (−π, π].
    """
    xp = namespace(u, u_end, heading, straight)
    flown = xp.where(xp.astype(xp.asarray(straight), xp.bool), straight_heading(u, u_end), wrap_angle(heading))
    return next_positions(u, u_end, heading, straight, speed), flown


def wrap_angle(a):
    """Angle(s) in radians → (−π, π]."""
    xp = namespace(a)
    return math.pi - xp.remainder(math.pi - as_real(xp, a), 2.0 * math.pi)


def gauss_markov_angles(angle0: float, memory: float, mean: float, std: float, noise):
    """Angles of paper eq. 5: a(t) = μ a(t−1) + (1−μ) ξ + √(1−μ²) n(t) for t ≥ 1, a(0) = angle0.

    ``noise`` (..., T−1) holds standard-normal draws, scaled here by ``std``; returns (..., T) radians
    (all arguments in radians).
    """
    xp = namespace(noise)
    noise = as_real(xp, noise)
    innovation = (1.0 - memory) * mean + math.sqrt(1.0 - memory**2) * std * noise
    angles = [xp.full(noise.shape[:-1], float(angle0), dtype=xp.float64, device=array_device(noise))]
    for t in range(noise.shape[-1]):
        angles.append(memory * angles[-1] + innovation[..., t])
    return xp.stack(angles, axis=-1)


def target_path(q0, speed: float, azimuth, elevation):
    """Target positions of paper eq. 6: q(t+1) = q(t) + v_tar [cos ϕ cos φ, cos ϕ sin φ, sin ϕ](t).

    azimuth φ, elevation ϕ: (..., T) radians → positions (..., T+1, 3) m, starting at q0.
    """
    xp = namespace(azimuth, elevation)
    step = speed * xp.stack(
        [xp.cos(elevation) * xp.cos(azimuth), xp.cos(elevation) * xp.sin(azimuth), xp.sin(elevation)], axis=-1
    )
    start = xp.broadcast_to(as_real(xp, q0, like=step), step.shape[:-2] + (1, 3))
    return xp.concat([start, start + xp.cumulative_sum(step, axis=-2)], axis=-2)
