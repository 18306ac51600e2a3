import numpy as np
import pytest

from lscbench import Scenario, channel_vector
from lscbench.model.channel import path_gain, uav_channels


@pytest.mark.parametrize("literal", [False, True])
def test_gain_at_reference_distance_is_L0(literal):
    s = Scenario.preset("paper").replace(path_loss_on_squared_distance=literal)
    # A node straight above the GBS at the reference distance.
    h = channel_vector(np.array([*s.gbs_xy, s.ref_distance]), s)
    np.testing.assert_allclose(np.sum(np.abs(h) ** 2) / s.n_antennas, s.ref_path_loss_lin, rtol=1e-12)
    np.testing.assert_allclose(np.abs(h) ** 2, s.ref_path_loss_lin, rtol=1e-12)


def test_path_gain_exponent():
    s = Scenario.preset("default")
    ratio = path_gain(np.array(20.0), s) / path_gain(np.array(10.0), s)
    np.testing.assert_allclose(ratio, 2.0 ** -s.path_loss_exponent, rtol=1e-12)
    literal = s.replace(path_loss_on_squared_distance=True)
    np.testing.assert_allclose(path_gain(np.array(20.0), literal) / path_gain(np.array(10.0), literal),
                               4.0 ** -s.path_loss_exponent, rtol=1e-12)


def test_steering_phase_progression():
    s = Scenario.preset("default")
    xyz = np.array([30.0, 40.0, 80.0])  # d = sqrt(2500 + 6400), cos psi = 80 / d
    h = channel_vector(xyz, s)
    cos_psi = 80.0 / np.sqrt(30.0**2 + 40.0**2 + 80.0**2)
    np.testing.assert_allclose(h[1:] / h[:-1], np.exp(1j * 2 * np.pi * s.antenna_spacing * cos_psi), rtol=1e-12)


def test_channel_batching_and_layout():
    s = Scenario.preset("default")
    pos = np.random.default_rng(1).uniform(-100, 100, (3, 5, s.n_uavs, 2))
    Hc = uav_channels(pos, s)
    assert Hc.shape == (3, 5, s.n_antennas, s.n_uavs)
    h = channel_vector(np.array([*pos[2, 4, 1], s.uav_altitude]), s)
    np.testing.assert_allclose(Hc[2, 4, :, 1], h, rtol=1e-14)
