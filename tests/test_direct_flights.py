"""Direct flights (methods.md §2): collision-free where straight flights collide, straight where they do not."""

import numpy as np
import pytest

from lscbench import Scenario, make_episodes
from lscbench.harness.evaluate import method_rng, rollout_causal
from lscbench.methods.base import FitContext
from lscbench.methods.model_based import ZFDirect
from lscbench.model.constraints import mission_met, pairwise_uav_distances, speed_met
from lscbench.model.mobility import straight_flight_path
from solvers.direct_flights import direct_flights, uav_violations

# Two UAVs over a 200 m square, 30 slots of 10 m: the straight flights take 20 slots and meet at its centre.
SQUARE = Scenario.preset("default").replace(
    n_uavs=2, n_slots=30, uav_start_box=((-100.0, 0.0), (-100.0, 0.0)), uav_end_box=((0.0, 100.0), (0.0, 100.0)))
CROSSING = {"head-on": ([[-100.0, 0.0], [100.0, 0.0]], [[100.0, 0.0], [-100.0, 0.0]]),
            "at right angles": ([[-100.0, 0.0], [0.0, -100.0]], [[100.0, 0.0], [0.0, 100.0]]),
            "side by side, crossing": ([[-100.0, -6.0], [-100.0, 6.0]], [[100.0, 6.0], [100.0, -6.0]])}
DEVIATION_BOUND = 2.0
"""The stated bound, in units of D_min: no UAV of a crossing mission strays farther than this from its straight
flight (two UAVs that meet need only to part by D_min)."""


@pytest.mark.parametrize("name", sorted(CROSSING))
def test_direct_flights_of_crossing_missions_keep_d_min_and_the_mission(name):
    start, end = (np.array(a) for a in CROSSING[name])
    s = SQUARE
    straight = straight_flight_path(start, end, s.n_slots, s.uav_speed)
    assert uav_violations(straight, s) > 0  # the constructed straight flights do collide
    flights = direct_flights(start, end, s)
    assert flights.found
    distances = pairwise_uav_distances(flights.positions, s.uav_altitude)[:, 0, 1]
    assert np.all(distances >= s.d_min), distances.min()
    assert np.array_equal(flights.positions[0], start) and mission_met(flights.positions, end)
    assert speed_met(flights.positions, s.uav_speed)
    strayed = np.linalg.norm(flights.positions - straight, axis=-1)
    assert strayed.max() <= DEVIATION_BOUND * s.d_min
    np.testing.assert_allclose(flights.deviation_m, np.sqrt(np.mean(strayed**2)))


def test_direct_flights_that_need_no_detour_are_the_straight_flights_bit_for_bit():
    s = Scenario.preset("default")
    episodes = make_episodes(s, 16, seed=0)
    kept = 0
    for i in range(len(episodes)):
        straight = straight_flight_path(episodes.uav_start[i], episodes.uav_end[i], s.n_slots, s.uav_speed)
        flights = direct_flights(episodes.uav_start[i], episodes.uav_end[i], s)
        assert flights.found and uav_violations(flights.positions, s) == 0
        if uav_violations(straight, s) == 0:
            kept += 1
            assert np.array_equal(flights.positions, straight) and flights.deviation_m == 0.0
        else:  # the least-deviation detour: close to the straight lines, but not on them
            assert 0.0 < flights.deviation_m < s.d_min
    assert 0 < kept < len(episodes)  # both branches are tested


def test_zf_direct_flies_the_direct_flights_and_records_that_they_were_found():
    s = SQUARE
    method = ZFDirect()
    method.fit(s, FitContext(run=0, training_seed=0, training_episodes=4))
    episodes = make_episodes(s, 3, seed=0)
    for row in range(len(episodes)):
        done = rollout_causal(method, s, episodes, row, method_rng(0, 0, row))
        expected = direct_flights(episodes.uav_start[row], episodes.uav_end[row], s)
        np.testing.assert_allclose(done.positions, expected.positions, rtol=0, atol=1e-9)
        assert done.record_fields == {"direct_flights_found": True}
