"""Line-of-sight channels from the GBS's uniform linear array (system-model §5, paper eqs. 7–8)."""

from __future__ import annotations

import numpy as np

from lscbench.scenario import Scenario


def distance_to_gbs(xyz: np.ndarray, gbs_xy) -> np.ndarray:
    """3-D distance (m) from the GBS at (gbs_xy, 0) to nodes at ``xyz`` (..., 3) → (...)."""
    dxy = xyz[..., :2] - np.asarray(gbs_xy, dtype=float)
    return np.sqrt(np.sum(dxy**2, axis=-1) + xyz[..., 2] ** 2)


def path_gain(distance: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Linear power gain ω at ``distance`` (m), same shape.

    ω = L_0 (d / D_0)^(−ς) (system-model §9.2); with ``path_loss_on_squared_distance`` the paper's literal
    eq. 7, ω = L_0 D_0 / (d²)^ς. Written with plain arithmetic so that it also accepts CasADi expressions.
    """
    s = scenario
    d = distance
    if s.path_loss_on_squared_distance:
        return s.ref_path_loss_lin * s.ref_distance / (d**2) ** s.path_loss_exponent
    return s.ref_path_loss_lin * (d / s.ref_distance) ** (-s.path_loss_exponent)


def steering_vector(cos_psi: np.ndarray, n_antennas: int, spacing: float) -> np.ndarray:
    """ULA steering vector c_n = exp(j 2π (d/λ) n cos ψ), n = 0 … N−1: (...) → complex (..., N).

    Built as powers of the inter-element phasor, which costs one complex exponential per node, not per antenna.
    """
    cos_psi = np.asarray(cos_psi, dtype=float)
    phasor = np.exp(1j * 2.0 * np.pi * spacing * cos_psi)
    factors = np.empty(cos_psi.shape + (n_antennas,), dtype=complex)
    factors[..., 0] = 1.0
    factors[..., 1:] = phasor[..., None]
    return np.cumprod(factors, axis=-1)


def channel_vector(xyz: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Channel h = √ω · c(ψ) from the GBS to nodes at ``xyz`` (..., 3) in metres → complex (..., N).

    The AoD satisfies cos ψ = z / d (paper eq. 8), z being the node's height above the GBS.
    """
    xyz = np.asarray(xyz, dtype=float)
    d = distance_to_gbs(xyz, scenario.gbs_xy)
    c = steering_vector(xyz[..., 2] / d, scenario.n_antennas, scenario.antenna_spacing)
    return np.sqrt(path_gain(d, scenario))[..., None] * c


def uav_xyz(positions: np.ndarray, altitude: float) -> np.ndarray:
    """Horizontal UAV positions (..., 2) in metres at a common altitude → (..., 3)."""
    positions = np.asarray(positions, dtype=float)
    z = np.full(positions.shape[:-1] + (1,), float(altitude))
    return np.concatenate([positions, z], axis=-1)


def uav_channels(positions: np.ndarray, scenario: Scenario) -> np.ndarray:
    """H_c for horizontal UAV positions (..., M, 2) → complex (..., N, M); column m is h_m."""
    h = channel_vector(uav_xyz(positions, scenario.uav_altitude), scenario)
    return np.swapaxes(h, -1, -2)
