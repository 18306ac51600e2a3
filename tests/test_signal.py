import numpy as np
import pytest

from conftest import random_complex
from lscbench import Scenario, channel_vector, sensing_snr, sinr, sum_rate
from lscbench.model.signal import max_sensing_snr, scale_to_power, total_power


def loop_sinr(Hc, W, noise):
    """SINR_m of paper eq. 10 written as explicit sums over k, for one slot."""
    n, m = Hc.shape
    out = np.empty(m)
    for u in range(m):
        h = Hc[:, u]
        gains = [abs(sum(h[i] * W[i, k] for i in range(n))) ** 2 for k in range(W.shape[1])]
        out[u] = gains[u] / (sum(g for k, g in enumerate(gains) if k != u) + noise)
    return out


def loop_snr(hs, W, noise, gain):
    """G_s ‖H_s W‖_F² / σ² with H_s = h_s h_s^T formed explicitly."""
    Hs = np.outer(hs, hs)
    total = 0.0
    for k in range(W.shape[1]):
        for i in range(len(hs)):
            total += abs(sum(Hs[i, j] * W[j, k] for j in range(len(hs)))) ** 2
    return gain * total / noise


@pytest.mark.parametrize("n,m", [(1, 1), (3, 2), (6, 4)])
def test_sinr_rate_snr_match_explicit_loops(rng, n, m):
    batch = (2, 3)
    Hc = random_complex(rng, batch + (n, m))
    W = random_complex(rng, batch + (n, m + n))
    hs = random_complex(rng, batch + (n,))
    noise, gain = 0.7, 3.0
    got_sinr, got_rate = sinr(Hc, W, noise), sum_rate(Hc, W, noise)
    got_snr = sensing_snr(hs, W, noise, gain)
    assert got_sinr.shape == batch + (m,) and got_rate.shape == batch and got_snr.shape == batch
    for idx in np.ndindex(*batch):
        expected = loop_sinr(Hc[idx], W[idx], noise)
        np.testing.assert_allclose(got_sinr[idx], expected, rtol=1e-12)
        np.testing.assert_allclose(got_rate[idx], np.sum(np.log2(1 + expected)), rtol=1e-12)
        np.testing.assert_allclose(got_snr[idx], loop_snr(hs[idx], W[idx], noise, gain), rtol=1e-12)


def test_transpose_not_hermitian(rng):
    """UAVs receive h^T x: conjugating the channel must change the SINR of a generic beam."""
    Hc, W = random_complex(rng, (4, 2)), random_complex(rng, (4, 6))
    assert not np.allclose(sinr(Hc, W, 1.0), sinr(Hc.conj(), W, 1.0))


def test_scaled_beamformers_use_exactly_p_max(rng):
    A = random_complex(rng, (5, 6, 10)) * rng.uniform(1e-6, 1e3, (5, 1, 1))
    W = scale_to_power(A, 10.0)
    np.testing.assert_allclose(total_power(W), 10.0, rtol=1e-12)
    # Scaling keeps the direction.
    np.testing.assert_allclose(W / np.linalg.norm(W, axis=(1, 2), keepdims=True),
                               A / np.linalg.norm(A, axis=(1, 2), keepdims=True), rtol=1e-12)


def test_paper_preset_max_sensing_snr_at_target_start():
    s = Scenario.preset("paper")
    hs = channel_vector(np.array(s.target_start), s)
    # All power on the matched beam conj(h_s), in the first sensing column.
    W = np.zeros((s.n_antennas, s.n_uavs + s.n_antennas), dtype=complex)
    W[:, s.n_uavs] = np.sqrt(s.p_max_w) * hs.conj() / np.linalg.norm(hs)
    matched = sensing_snr(hs, W, s.noise_gbs_w, s.sensing_gain_lin)
    bound = max_sensing_snr(hs, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin)
    np.testing.assert_allclose(matched, bound, rtol=1e-12)
    assert abs(10 * np.log10(bound) - (-61.0)) <= 0.5


def test_max_sensing_snr_bounds_every_beam(rng):
    s = Scenario.preset("default")
    hs = channel_vector(np.array(s.target_start), s)
    W = scale_to_power(random_complex(rng, (200, s.n_antennas, s.n_uavs + s.n_antennas)), s.p_max_w)
    snr = sensing_snr(hs, W, s.noise_gbs_w, s.sensing_gain_lin)
    assert np.all(snr <= max_sensing_snr(hs, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin) * (1 + 1e-12))
