"""The learning interface of the model: state encoding and action decoding (methods.md §4).

State S(t) = [Re H_c, Im H_c, Re H_s, Im H_s, U(t)], flattened row-major and scaled by fixed constants of the
scenario so that typical entries are O(1). Actor outputs y ∈ [−1, 1]^(2NM+2N²+M) decode to W and headings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lscbench.model.arrays import array_device, as_real, namespace
from lscbench.model.channel import distance_to_gbs, path_gain
from lscbench.model.mobility import wrap_angle
from lscbench.model.scenario import Scenario
from lscbench.model.signal import scale_to_power


@dataclass(frozen=True)
class StateScale:
    """Multipliers applied to each block of the state."""

    channel: float  # 1/√ω at the centre of the UAVs' flight region, for H_c entries
    sensing: float  # 1/ω at the target's start, for H_s = h_s h_s^T entries
    position: float  # 1/(largest |coordinate| of the boxes), for U(t)
    offset: float  # 1/(T·v), for the offsets to the destinations


def state_scale(scenario: Scenario) -> StateScale:
    """The fixed feature scales of ``scenario``."""
    s = scenario
    centre_xy = np.mean([np.mean(s.uav_start_box, axis=1), np.mean(s.uav_end_box, axis=1)], axis=0)
    centre = np.array([*centre_xy, s.uav_altitude])
    gain_uav = float(path_gain(distance_to_gbs(centre, s.gbs_xy), s))
    gain_target = float(path_gain(distance_to_gbs(np.asarray(s.target_start), s.gbs_xy), s))
    extent = float(np.max(np.abs(np.concatenate([np.ravel(s.uav_start_box), np.ravel(s.uav_end_box)]))))
    return StateScale(
        channel=1.0 / np.sqrt(gain_uav),
        sensing=1.0 / gain_target,
        position=1.0 / max(extent, 1.0),
        offset=1.0 / (s.n_slots * s.uav_speed),
    )


def state_dim(scenario: Scenario, observe_mission: bool = False) -> int:
    """Length of the encoded state: 2NM + 2N² + 2M, plus 2M + 1 with ``observe_mission``."""
    n, m = scenario.n_antennas, scenario.n_uavs
    return 2 * n * m + 2 * n * n + 2 * m + (2 * m + 1 if observe_mission else 0)


def encode_state(Hc, hs, positions, scenario: Scenario, scale: StateScale, mission=None):
    """Encode S(t) as float32 (..., state_dim), on numpy arrays or torch tensors (differentiable on torch).

    Hc: complex (..., N, M); hs: complex (..., N); positions U(t): (..., M, 2) m.
    ``mission`` = (uav_end (..., M, 2), t) appends the offsets u^F − u(t) and (T − t)/T (``observe_mission``).
    """
    xp = namespace(Hc, hs, positions)
    batch = Hc.shape[:-2]
    Hs = hs[..., :, None] * hs[..., None, :]
    out = xp.empty(batch + (state_dim(scenario, mission is not None),), dtype=xp.float32,
                   device=array_device(positions))
    blocks = [
        (scale.channel, xp.real(Hc)),
        (scale.channel, xp.imag(Hc)),
        (scale.sensing, xp.real(Hs)),
        (scale.sensing, xp.imag(Hs)),
        (scale.position, positions),
    ]
    if mission is not None:
        uav_end, t = mission
        blocks.append((scale.offset, uav_end - positions))
        out[..., -1] = (scenario.n_slots - t) / scenario.n_slots
    start = 0
    for factor, block in blocks:  # written into slices of one array: concatenating copies were 3x slower
        size = block.shape[-2] * block.shape[-1]
        out[..., start : start + size] = xp.reshape(factor * block, batch + (size,))
        start += size
    return out


def decode_action(y, scenario: Scenario):
    """Actor output y (..., 2NM+2N²+M) → W (..., N, M+N) complex with ‖W‖_F² = P_max, headings (..., M) rad.

    Layout: Re A_c (N×M row-major), Im A_c, Re A_s (N×N row-major), Im A_s, then a_u = π y (methods.md §4).
    Runs on numpy arrays or torch tensors (differentiable on torch).
    """
    n, m = scenario.n_antennas, scenario.n_uavs
    xp = namespace(y)
    y = as_real(xp, y)
    batch = y.shape[:-1]
    nm, nn = n * m, n * n
    comm = xp.reshape(y[..., : 2 * nm], batch + (2, n, m))  # [Re A_c, Im A_c]
    sens = xp.reshape(y[..., 2 * nm : 2 * nm + 2 * nn], batch + (2, n, n))  # [Re A_s, Im A_s]
    A = xp.empty(batch + (n, m + n), dtype=xp.complex128, device=array_device(y))
    A[..., :m] = comm[..., 0, :, :] + 1j * comm[..., 1, :, :]  # slices of one array: a concatenation was slower
    A[..., m:] = sens[..., 0, :, :] + 1j * sens[..., 1, :, :]
    return scale_to_power(A, scenario.p_max_w), math.pi * y[..., 2 * nm + 2 * nn :]


def encode_applied_action(W: np.ndarray, headings: np.ndarray, scenario: Scenario) -> np.ndarray:
    """The stored action (methods.md §4): W/√P_max in the decoding layout, then wrap(a)/π → (..., action_dim).

    W: complex (..., N, M+N); headings: (..., M) rad, as flown (straight-flight ones included).
    """
    m = scenario.n_uavs
    batch = W.shape[:-2]
    Wn = W / np.sqrt(scenario.p_max_w)
    Wc, Ws = Wn[..., :m], Wn[..., m:]
    flat = lambda a: a.reshape(batch + (-1,))  # noqa: E731
    parts = [flat(Wc.real), flat(Wc.imag), flat(Ws.real), flat(Ws.imag), wrap_angle(headings) / np.pi]
    return np.concatenate(parts, axis=-1)
