"""The oracle's episode ascent (solvers/episode_ascent.py) and the engine's warm refinement it rests on."""

import numpy as np

from lscbench import Scenario, make_episodes
from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.constraints import collision_violations, mission_met, speed_met
from lscbench.model.mobility import straight_flight_path
from lscbench.model.signal import sensing_snr, sum_rate
from solvers.engine import refine_slots, solve_slots
from solvers.episode_ascent import AscentSettings, ascend, heading_starts
from test_engine import stacked
from test_model_based import hovering_target_scenario
from test_sca import random_slots, small_scenario


def objective(Hc, hs, W, s, lam):
    return (sum_rate(Hc, W, s.noise_uav_w)
            + lam / s.snr_min_lin * sensing_snr(hs, W, s.noise_gbs_w, s.sensing_gain_lin))


def test_refinement_never_lowers_the_objective_and_keeps_a_converged_answer():
    s = Scenario.preset("default")
    Hc, hs = stacked(random_slots(s, 12, seed=3))
    for lam in (0.0, 1.0):
        rough = solve_slots(Hc, hs, s, lam=lam, max_cycles=1).W
        refined = refine_slots(Hc, hs, s, rough, lam=lam, max_cycles=5)
        assert np.all(objective(Hc, hs, refined, s, lam) >= objective(Hc, hs, rough, s, lam) * (1 - 1e-12))
        assert np.all(np.sum(np.abs(refined) ** 2, axis=(-2, -1)) <= s.p_max_w * (1 + 1e-9))
        converged = solve_slots(Hc, hs, s, lam=lam).W
        kept = objective(Hc, hs, refine_slots(Hc, hs, s, converged, lam=lam), s, lam)
        assert np.all(kept >= objective(Hc, hs, converged, s, lam) * (1 - 1e-12))
        np.testing.assert_allclose(kept, objective(Hc, hs, converged, s, lam), rtol=1e-6)


def ascend_episode(s, episode, settings=AscentSettings(steps=60)):
    start, end, target = episode.uav_start[0], episode.uav_end[0], episode.target[0]
    hs = channel_vector(target[:-1], s)
    starts = heading_starts(start, end, s.gbs_xy, s.n_slots, settings, np.random.default_rng(0))
    return ascend(s, start, end, target, hs, 0.5, starts, settings), hs


def test_ascent_plans_keep_every_rule_and_beat_their_straight_start():
    s = small_scenario(n_uavs=2)
    episode = make_episodes(s, 1, seed=0)
    (plans, rates), hs = ascend_episode(s, episode)
    straight = straight_flight_path(episode.uav_start[0], episode.uav_end[0], s.n_slots, s.uav_speed)
    assert collision_violations(straight, s.uav_altitude, episode.target[0], s.d_min).sum() == 0
    Hc = uav_channels(straight[:-1], s)
    straight_rate = sum_rate(Hc, solve_slots(Hc, hs, s, lam=0.5).W, s.noise_uav_w).sum()
    assert rates[0] >= straight_rate  # the first start is the straight flight, kept unless bettered
    assert max(rates) > 1.01 * straight_rate
    for plan in plans:
        np.testing.assert_array_equal(plan[0], episode.uav_start[0])
        assert speed_met(plan, s.uav_speed) and mission_met(plan, episode.uav_end[0])
        assert collision_violations(plan, s.uav_altitude, episode.target[0], s.d_min).sum() == 0


def test_ascent_steers_around_a_target_on_the_straight_flights():
    s = hovering_target_scenario()
    episode = make_episodes(s, 1, seed=0)
    straight = straight_flight_path(episode.uav_start[0], episode.uav_end[0], s.n_slots, s.uav_speed)
    assert collision_violations(straight, s.uav_altitude, episode.target[0], s.d_min).sum() > 0
    (plans, rates), _ = ascend_episode(s, episode, AscentSettings(steps=60, perturbed_starts=0))
    assert plans[0] is not None and np.isfinite(rates[0])  # the straight start, pushed off the target
    assert collision_violations(plans[0], s.uav_altitude, episode.target[0], s.d_min).sum() == 0
