"""Line-of-sight channels from the GBS's uniform linear array (system-model §5, paper eqs. 7–8).

Every function runs on numpy arrays or torch tensors (``lscbench.model.arrays``).
"""

from __future__ import annotations

import math

from lscbench.model.arrays import array_device, as_real, namespace
from lscbench.model.scenario import Scenario


def distance_to_gbs(xyz, gbs_xy):
    """3-D distance (m) from the GBS at (gbs_xy, 0) to nodes at ``xyz`` (..., 3) → (...)."""
    xp = namespace(xyz)
    xyz = as_real(xp, xyz)
    dxy = xyz[..., :2] - as_real(xp, gbs_xy, like=xyz)
    return xp.sqrt(xp.sum(dxy**2, axis=-1) + xyz[..., 2] ** 2)


def path_gain(distance, scenario: Scenario):
    """Linear power gain ω at ``distance`` (m), same shape.

    ω = L_0 (d / D_0)^(−ς) (system-model §9.2); with ``path_loss_on_squared_distance`` the paper's literal
    eq. 7, ω = L_0 D_0 / (d²)^ς. Written with plain arithmetic so that it also accepts CasADi expressions.
    """
    s = scenario
    d = distance
    if s.path_loss_on_squared_distance:
        return s.ref_path_loss_lin * s.ref_distance / (d**2) ** s.path_loss_exponent
    return s.ref_path_loss_lin * (d / s.ref_distance) ** (-s.path_loss_exponent)


def steering_vector(cos_psi, n_antennas: int, spacing: float):
    """ULA steering vector c_n = exp(j 2π (d/λ) n cos ψ), n = 0 … N−1: (...) → complex (..., N).

    Built as powers of the inter-element phasor, which costs one complex exponential per node, not per antenna.
    """
    xp = namespace(cos_psi)
    cos_psi = as_real(xp, cos_psi)
    phasor = xp.exp(1j * (2.0 * math.pi * spacing) * cos_psi)
    factors = xp.broadcast_to(phasor[..., None], cos_psi.shape + (n_antennas - 1,))
    return xp.cumulative_prod(factors, axis=-1, include_initial=True)


def channel_vector(xyz, scenario: Scenario):
    """Channel h = √ω · c(ψ) from the GBS to nodes at ``xyz`` (..., 3) in metres → complex (..., N).

    The AoD satisfies cos ψ = z / d (paper eq. 8), z being the node's height above the GBS.
    """
    xp = namespace(xyz)
    xyz = as_real(xp, xyz)
    d = distance_to_gbs(xyz, scenario.gbs_xy)
    c = steering_vector(xyz[..., 2] / d, scenario.n_antennas, scenario.antenna_spacing)
    return xp.sqrt(path_gain(d, scenario))[..., None] * c


def uav_xyz(positions, altitude: float):
    """Horizontal UAV positions (..., 2) in metres at a common altitude → (..., 3)."""
    xp = namespace(positions)
    positions = as_real(xp, positions)
    z = xp.full(positions.shape[:-1] + (1,), float(altitude), dtype=xp.float64, device=array_device(positions))
    return xp.concat([positions, z], axis=-1)


def uav_channels(positions, scenario: Scenario):
    """H_c for horizontal UAV positions (..., M, 2) → complex (..., N, M); column m is h_m."""
    xp = namespace(positions)
    return xp.matrix_transpose(channel_vector(uav_xyz(positions, scenario.uav_altitude), scenario))
