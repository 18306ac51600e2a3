"""The learning interface of the model: state encoding and action decoding (methods.md §4, §9).

State S(t) = [Re H_c, Im H_c, Re H_s, Im H_s, U(t)], flattened row-major and scaled by fixed constants of the
scenario so that typical entries are O(1). Actor outputs y ∈ [−1, 1]^(2NM+2N²+M) decode to W and headings.

``Formulation`` holds the options of what a learner sees and how its action is read (methods.md §9): the
mission features, a time feature, and the beams as coefficients on the channels' span instead of W itself.
Its defaults are the paper's formulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lscbench.model.arrays import array_device, as_real, namespace
from lscbench.model.channel import distance_to_gbs, path_gain
from lscbench.model.mobility import wrap_angle
from lscbench.model.scenario import ConfigError, Scenario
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


def state_dim(scenario: Scenario, observe_mission: bool = False, time_feature: bool = False) -> int:
    """Length of the encoded state: 2NM + 2N² + 2M, plus 2M offsets with ``observe_mission``, plus the time
    feature (T − t)/T with either option (once)."""
    n, m = scenario.n_antennas, scenario.n_uavs
    return 2 * n * m + 2 * n * n + 2 * m + (2 * m if observe_mission else 0) + int(observe_mission or time_feature)


def time_feature(t: int, n_slots: int) -> float:
    """(T − t)/T: the share of the episode left at slot t, 1 at its start."""
    return (n_slots - t) / n_slots


def encode_state(Hc, hs, positions, scenario: Scenario, scale: StateScale, mission=None, t: int | None = None):
    """Encode S(t) as float32 (..., state_dim), on numpy arrays or torch tensors (differentiable on torch).

    Hc: complex (..., N, M); hs: complex (..., N); positions U(t): (..., M, 2) m.
    ``mission`` = (uav_end (..., M, 2), t) appends the offsets u^F − u(t) and (T − t)/T (``observe_mission``);
    ``t`` alone appends (T − t)/T (the time feature).
    """
    xp = namespace(Hc, hs, positions)
    batch = Hc.shape[:-2]
    Hs = hs[..., :, None] * hs[..., None, :]
    out = xp.empty(batch + (state_dim(scenario, mission is not None, t is not None),), dtype=xp.float32,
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
    if t is not None:
        out[..., -1] = time_feature(t, scenario.n_slots)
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
    return scale_to_power(A, scenario.p_max_w), decode_headings(y[..., 2 * nm + 2 * nn :])


def decode_headings(y):
    """The heading part of an action, y (..., M) in [−1, 1] → a = π y (..., M) rad (methods.md §4)."""
    return math.pi * y


def direct_action_dim(scenario: Scenario) -> int:
    """Length of a direct action y: 2NM + 2N² + M (the entries of W, then the headings; methods.md §4)."""
    n, m = scenario.n_antennas, scenario.n_uavs
    return 2 * n * m + 2 * n * n + m


def span_action_dim(scenario: Scenario) -> int:
    """Length of a span action: Re C and Im C of the (M+1)×(M+1) coefficients, then M headings."""
    m = scenario.n_uavs
    return 2 * (m + 1) ** 2 + m


def span_basis(Hc, hs):
    """[conj(H_c), conj(h_s)] with unit-norm columns, the matched beams of each UAV and of the target:
    H_c (..., N, M), h_s (..., N) complex → (..., N, M+1). (The gains are h^T w, so conj(h) is matched.)"""
    xp = namespace(Hc, hs)
    basis = xp.conj(xp.concat([Hc, hs[..., None]], axis=-1))
    norms = xp.sqrt(xp.sum(xp.real(basis) ** 2 + xp.imag(basis) ** 2, axis=-2, keepdims=True))
    return basis / xp.where(norms > 0, norms, xp.ones_like(norms))


def span_to_direct(y, Hc, hs, scenario: Scenario):
    """A span action y (..., 2(M+1)² + M) → the direct action (..., 2NM+2N²+M) it stands for (methods.md §9).

    y holds Re C then Im C, C (M+1)×(M+1) row-major, rows over the ``span_basis`` columns and columns over the
    streams: W_c = B C[:, :M], the sensing stream W_s = [B C[:, M], 0 …] (rank one, which the span admits),
    headings as in the direct layout. The beam part is divided by its Frobenius norm, so every entry is in
    [−1, 1]; ``decode_action`` then scales it to P_max, as for a direct action.
    """
    n, m = scenario.n_antennas, scenario.n_uavs
    xp = namespace(y, Hc, hs)
    y = as_real(xp, y)
    batch = y.shape[:-1]
    k = (m + 1) ** 2
    coefficients = xp.reshape(y[..., :k], batch + (m + 1, m + 1)) + 1j * xp.reshape(y[..., k : 2 * k],
                                                                                      batch + (m + 1, m + 1))
    A = span_basis(Hc, hs) @ coefficients  # (..., N, M+1): the M UAV streams, then the sensing stream
    norm = xp.sqrt(xp.sum(xp.real(A) ** 2 + xp.imag(A) ** 2, axis=(-2, -1)))
    A = A / xp.where(norm > 0, norm, xp.ones_like(norm))[..., None, None]
    out = xp.zeros(batch + (direct_action_dim(scenario),), dtype=y.dtype, device=array_device(y))
    nm = n * m
    out[..., :nm] = xp.reshape(xp.real(A[..., :m]), batch + (nm,))
    out[..., nm : 2 * nm] = xp.reshape(xp.imag(A[..., :m]), batch + (nm,))
    nn = n * n  # column 0 of A_s, row-major N×N, is every N-th entry; the rest of W_s stays zero
    out[..., 2 * nm : 2 * nm + nn : n] = xp.real(A[..., m])
    out[..., 2 * nm + nn : 2 * nm + 2 * nn : n] = xp.imag(A[..., m])
    out[..., 2 * nm + 2 * n * n :] = y[..., 2 * k :]
    return out


@dataclass(frozen=True)
class Formulation:
    """What a learner observes and how its action is read (methods.md §9); the defaults are the paper's."""

    observe_mission: bool = False
    """Append each UAV's offset to its destination, and the time feature (``deeplsc-mission``)."""
    time_feature: bool = False
    """Append (T − t)/T: with γ = 1 the value of a state depends on the slots left."""
    action_space: str = "direct"
    """``direct`` (the entries of W, paper eq. 19) or ``span`` (coefficients on the channels' span)."""

    def __post_init__(self) -> None:
        if self.action_space not in ("direct", "span"):
            raise ConfigError(f"action_space: must be one of direct, span, got {self.action_space!r}")

    def state_dim(self, scenario: Scenario) -> int:
        return state_dim(scenario, self.observe_mission, self.time_feature)

    def action_dim(self, scenario: Scenario) -> int:
        return span_action_dim(scenario) if self.action_space == "span" else direct_action_dim(scenario)

    def observe(self, Hc, hs, positions, t: int, uav_end, scenario: Scenario, scale: StateScale):
        """S(t) as this formulation encodes it (``encode_state``'s shapes), on numpy or torch."""
        mission = (uav_end, t) if self.observe_mission else None
        return encode_state(Hc, hs, positions, scenario, scale, mission, t if self.time_feature else None)

    def stored_action(self, y: np.ndarray, W: np.ndarray, headings: np.ndarray, scenario: Scenario) -> np.ndarray:
        """The action as applied (methods.md §4), in the learner's layout (..., action_dim): for direct actions
        ``encode_applied_action`` of W (..., N, M+N); for span ones the played coefficients y (..., action_dim)
        at unit norm. Both end with the flown headings (..., M) rad as wrap(a)/π."""
        if self.action_space == "direct":
            return encode_applied_action(W, headings, scenario)
        coefficients = y[..., : -scenario.n_uavs]
        norm = np.linalg.norm(coefficients, axis=-1, keepdims=True)
        return np.concatenate([coefficients / np.maximum(norm, 1e-12), wrap_angle(headings) / np.pi], axis=-1)

    def decode(self, y, Hc, hs, scenario: Scenario):
        """Action y (..., action_dim) → W (..., N, M+N) at P_max and headings (..., M) rad; H_c (..., N, M) and
        h_s (..., N) are the slot's channels, which span actions are coefficients on."""
        if self.action_space == "span":
            y = span_to_direct(y, Hc, hs, scenario)
        return decode_action(y, scenario)


def encode_applied_action(W: np.ndarray, headings: np.ndarray, scenario: Scenario) -> np.ndarray:
    """The stored direct action (methods.md §4): W/√P_max in the decoding layout, then wrap(a)/π →
    (..., action_dim).

    W: complex (..., N, M+N); headings: (..., M) rad, as flown (straight-flight ones included).
    """
    m = scenario.n_uavs
    batch = W.shape[:-2]
    Wn = W / np.sqrt(scenario.p_max_w)
    Wc, Ws = Wn[..., :m], Wn[..., m:]
    flat = lambda a: a.reshape(batch + (-1,))  # noqa: E731
    parts = [flat(Wc.real), flat(Wc.imag), flat(Ws.real), flat(Ws.imag), wrap_angle(headings) / np.pi]
    return np.concatenate(parts, axis=-1)
