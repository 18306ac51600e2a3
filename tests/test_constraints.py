import numpy as np

from conftest import random_complex
from lscbench import Scenario, channel_vector, make_episodes, sensing_snr, sum_rate
from lscbench.model.channel import uav_channels
from lscbench.model.constraints import collided_moves, collision_violations, mission_met, power_met, sensing_met, speed_met
from lscbench.model.signal import scale_to_power


def test_collision_counts_by_hand():
    altitude, d_min = 80.0, 10.0
    # UAVs 0 and 1 are 5 m apart, and the target is 6 m above UAV 2.
    positions = np.array([[0.0, 0.0], [3.0, 4.0], [100.0, 0.0]])
    target = np.array([100.0, 0.0, 86.0])
    assert collision_violations(positions, altitude, target, d_min) == 2
    # Exactly D_min apart is allowed.
    positions = np.array([[0.0, 0.0], [6.0, 8.0], [100.0, 0.0]])
    target = np.array([100.0, 0.0, 90.0])
    assert collision_violations(positions, altitude, target, d_min) == 0


def test_collided_moves_attribute_to_the_moving_slot():
    altitude, d_min = 80.0, 10.0
    positions = np.zeros((4, 2, 2))
    positions[:, 1, 0] = [50.0, 40.0, 5.0, 50.0]  # UAV 1 comes within 5 m at time 2
    target = np.tile([0.0, 500.0, 80.0], (4, 1))
    np.testing.assert_array_equal(collided_moves(positions, altitude, target, d_min), [False, True, False])


def test_mission_speed_power_sensing_checks():
    positions = np.array([[[0.0, 0.0]], [[10.0, 0.0]], [[10.0, 10.0]]])
    assert mission_met(positions, np.array([[10.0, 10.0]]))
    assert not mission_met(positions, np.array([[10.0, 10.1]]))
    assert speed_met(positions, 10.0) and not speed_met(positions, 9.99)
    W = np.full((2, 3, 4), 0.5 + 0j)  # power 12 * 0.25 = 3 per slot
    assert power_met(W, 3.0) and not power_met(W, 2.99)
    snr = np.array([0.5, 1.7])
    assert sensing_met(snr, 1.1, "average") and not sensing_met(snr, 1.1, "per_slot")


def test_permuting_uavs_changes_nothing(rng):
    s = Scenario.preset("default")
    ep = make_episodes(s, 1, seed=3)
    T, M, N = s.n_slots, s.n_uavs, s.n_antennas
    # A trajectory that wanders so that some collisions happen.
    positions = ep.uav_start[0] + np.cumsum(rng.normal(0, 8, (T + 1, M, 2)), axis=0)
    positions[:, 1] = positions[:, 0] + rng.normal(0, 4, (T + 1, 2))
    W = scale_to_power(random_complex(rng, (T, N, M + N)), s.p_max_w)
    target = ep.target[0]
    hs = channel_vector(target[:-1], s)

    def metrics(pos, W):
        rate = sum_rate(uav_channels(pos[:-1], s), W, s.noise_uav_w)
        snr = sensing_snr(hs, W, s.noise_gbs_w, s.sensing_gain_lin)
        return rate, snr, collision_violations(pos, s.uav_altitude, target, s.d_min)

    base = metrics(positions, W)
    assert base[2].sum() > 0
    for perm in ([1, 0, 2, 3], [3, 2, 1, 0], [2, 3, 0, 1]):
        Wp = W.copy()
        Wp[..., :M] = W[..., perm]
        for got, want in zip(metrics(positions[:, perm], Wp), base):
            np.testing.assert_allclose(got, want, rtol=1e-12)
