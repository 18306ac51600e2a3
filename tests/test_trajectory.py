import numpy as np

from lscbench import make_episodes
from lscbench.episodes import straight_flight_channels
from lscbench.model.channel import uav_channels
from lscbench.model.constraints import collision_violations, mission_met, speed_met
from lscbench.model.mobility import straight_flight_path
from lscbench.model.signal import sum_rate
from solvers.lambda_fit import beamform
from solvers.trajectory import trajectory_nlp
from test_sca import small_scenario


def test_trajectory_step_is_feasible_and_agrees_with_the_numpy_physics():
    s = small_scenario(n_uavs=3)
    ep = make_episodes(s, 1, seed=2)
    Hc, hs = straight_flight_channels(s, ep)
    W = beamform(Hc, hs, s, lam=0.0).W[0]
    start = straight_flight_path(ep.uav_start[0], ep.uav_end[0], s.n_slots, s.uav_speed)
    result = trajectory_nlp(s).solve(W, ep.target[0], start)
    assert result.success
    rate = sum_rate(uav_channels(result.positions[:-1], s), W, s.noise_uav_w).sum()
    assert abs(rate - result.objective) <= 1e-9 * abs(rate)  # CasADi's objective is the harness's physics
    assert rate >= sum_rate(uav_channels(start[:-1], s), W, s.noise_uav_w).sum()
    assert speed_met(result.positions, s.uav_speed) and mission_met(result.positions, ep.uav_end[0])
    np.testing.assert_array_equal(result.positions[0], ep.uav_start[0])
    assert collision_violations(result.positions, s.uav_altitude, ep.target[0], s.d_min).sum() == 0
    assert trajectory_nlp(s) is trajectory_nlp(s)  # built once per scenario
