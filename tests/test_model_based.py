import numpy as np
import pandas as pd
import pytest

from lscbench import Scenario, compare, make_episodes
from lscbench.calibrate import calibrate
from lscbench.calibrate import main as calibrate_main
from lscbench.episodes import straight_flight_channels
from lscbench.methods.base import FitContext
from lscbench.methods.model_based import (
    ZFDirect,
    direct_flight_channels,
    share_intervals,
    smallest_covering,
    smallest_covering_share,
    zf_share_beams,
)
from lscbench.model.signal import sensing_snr

from conftest import SHARES_SMALL_SMOKE, SMALL_SMOKE

MODEL_BASED = "random,zf-direct,sca-direct,sca"
# The tests run on SMALL_SMOKE, the regression reference's small scenario: the oracle solves it in seconds per
# episode instead of minutes, which keeps CI within its time; the properties below do not depend on its size. The
# ones on the default preset read the session's small-smoke comparison, which runs every method of the reference.


def run_compare(tmp_path, scenario, episodes, methods=MODEL_BASED, overrides=()):
    out = tmp_path / scenario
    sets = [item for text in overrides for item in ("--set", text)]
    code = compare.main(["--methods", methods, "--scenario", scenario, *sets, "--profile", "smoke",
                         "--episodes", str(episodes), "--jobs", "1", "--out", str(out)])
    return code, pd.read_parquet(out / "episodes.parquet"), pd.read_parquet(out / "slots.parquet"), out


@SHARES_SMALL_SMOKE
def test_sca_oracle_meets_every_constraint_and_beats_sca_direct(small_smoke):
    assert small_smoke.code == 0 and set(small_smoke.episodes["status"]) == {"ok"}
    episodes = small_smoke.episodes
    sca = episodes[episodes["method"] == "sca"].set_index("episode")
    straight = episodes[episodes["method"] == "sca-direct"].set_index("episode")
    assert sca["oracle"].all() and not straight["oracle"].any()
    # The harness computed these from the oracle's positions: speed, end points, collisions, power, sensing.
    assert sca["feasible"].all() and sca["speed_ok"].all() and sca["mission_ok"].all()
    assert (sca["n_collisions"] == 0).all()
    for episode, row in straight.iterrows():
        if row["feasible"]:
            assert sca.loc[episode, "sum_rate"] >= row["sum_rate"]
    assert "sca (oracle)" in (small_smoke.out / "summary.md").read_text()


@SHARES_SMALL_SMOKE
def test_every_method_stays_below_the_dpc_bound(small_smoke):
    episodes, slots = small_smoke.episodes, small_smoke.slots
    assert (episodes["bf_efficiency"] <= 1 + 1e-6).all() and (episodes["bf_efficiency"] > 0).all()
    rows = slots[slots["slot"] < 20]  # the last row of an episode holds the final positions u(T), no rate
    assert len(rows) == len(episodes) * 20
    assert (rows["rate"] <= rows["bound"] * (1 + 1e-6)).all()


@SHARES_SMALL_SMOKE
def test_sanity_ordering_of_the_methods(small_smoke):
    episodes, slots = small_smoke.episodes, small_smoke.slots
    by = {m: g.set_index("episode") for m, g in episodes.groupby("method")}
    mean = {m: g["sum_rate"].mean() for m, g in by.items()}
    # In the mean: a better method of the family earns more.
    assert mean["random"] < mean["zf-direct"] < mean["sca-direct"] <= mean["sca"]
    # Per episode where it must hold: the oracle beats a feasible sca-direct (test above), and no beam beats
    # the DPC bound on the oracle's own trajectory.
    sca_slots = slots[(slots["method"] == "sca") & slots["rate"].notna()]
    bound = sca_slots.groupby("episode")["bound"].sum()
    assert np.all(by["sca"]["sum_rate"] <= bound.loc[by["sca"].index] * (1 + 1e-6))


def test_zf_direct_senses_in_the_null_space_of_the_uavs():
    s = Scenario.preset("default")
    episodes = make_episodes(s, 2, seed=0, split="train")
    Hc, hs = straight_flight_channels(s, episodes)
    W = zf_share_beams(Hc, hs, s, 0.3)
    leak = np.abs(np.swapaxes(Hc, -1, -2) @ W[..., s.n_uavs:]) ** 2  # |h_m^T W_s|², watts at UAV m
    assert np.all(leak <= 1e-9 * s.noise_uav_w)  # a billionth of the noise: no interference at all
    # the sensing beam carries its share of the budget and senses, and the SNR is linear in the share (the
    # columns only scale), which fit_sensing_share relies on
    np.testing.assert_allclose(np.sum(np.abs(W[..., s.n_uavs:]) ** 2, axis=(-2, -1)), 0.3 * s.p_max_w, rtol=1e-9)
    snr = {share: sensing_snr(hs, zf_share_beams(Hc, hs, s, share), s.noise_gbs_w, s.sensing_gain_lin)
           for share in (0.0, 0.3, 1.0)}
    assert np.all(snr[1.0] > 0)
    np.testing.assert_allclose(snr[0.3], 0.7 * snr[0.0] + 0.3 * snr[1.0], rtol=1e-9)


def hovering_target_scenario() -> Scenario:
    """Two UAVs on 12 slots whose straight flights pass a target hovering at their altitude."""
    return Scenario.preset("default").replace(
        n_slots=12, n_uavs=2, n_antennas=4, uav_start_box=((-130.0, -120.0), (85.0, 95.0)),
        uav_end_box=((-40.0, -30.0), (85.0, 95.0)), target_start=(-80.0, 90.0, 80.0), target_speed=0.5,
        target_elevation0=0.0, gm_mean_elevation=0.0, gm_std_elevation=0.0)


def test_oracle_avoids_a_target_on_the_straight_flights_and_beats_a_known_feasible_plan():
    from lscbench.model.constraints import collision_violations
    from lscbench.harness.evaluate import score_trajectory
    from lscbench.methods.model_based import SCAOracle
    from lscbench.model.channel import channel_vector
    from lscbench.model.mobility import straight_flight_path

    s = hovering_target_scenario()
    episodes = make_episodes(s, 2, seed=0)
    for i in range(2):
        straight = straight_flight_path(episodes.uav_start[i], episodes.uav_end[i], s.n_slots, s.uav_speed)
        assert collision_violations(straight, s.uav_altitude, episodes.target[i], s.d_min).sum() > 0
        # A known feasible plan: each UAV at uniform speed along its start–end line, bent 20 m away from the
        # other by a half sine (the upper one up, the lower one down: at most v per slot, clear of the target),
        # with the least-slack engine beams.
        start, end = episodes.uav_start[i], episodes.uav_end[i]
        share = np.linspace(0.0, 1.0, s.n_slots + 1)[:, None, None]
        side = np.where(start[:, 1] >= start[:, 1].mean(), 1.0, -1.0)[:, None]
        known = start + share * (end - start) + 20.0 * np.sin(np.pi * share) * side * np.array([0.0, 1.0])
        hs = channel_vector(episodes.target[i, :-1], s)
        known_W = SCAOracle._beams(known, hs, s).W[0]
        known_record, _ = score_trajectory(s, episodes, i, known, known_W)
        assert known_record["feasible"]
        plan = SCAOracle().plan(s, episodes.select([i]), np.random.default_rng(i))
        record, _ = score_trajectory(s, episodes, i, plan.positions, plan.W)
        assert record["n_collisions"] == 0 and record["feasible"]
        assert record["sum_rate"] >= known_record["sum_rate"]


def test_paper_preset_runs_everything_and_reports_sensing_unmet(tmp_path):
    code, episodes, _, _ = run_compare(tmp_path, "paper", 1, overrides=SMALL_SMOKE)
    assert code == 0
    assert set(episodes["status"]) == {"ok"} and set(episodes["method"]) == set(MODEL_BASED.split(","))
    assert not episodes["sensing_ok"].any() and not episodes["feasible"].any()
    assert (episodes["sensing_snr_db"] < -60).all()


def test_zf_direct_share_covers_the_most_train_episodes_with_the_least_power():
    s = Scenario.preset("default").replace(n_uavs=1)  # one UAV: the requirement is met in most episodes
    method = ZFDirect()
    method.fit(s, FitContext(run=0, training_seed=0, training_episodes=40))
    episodes = make_episodes(s, 40, seed=0, split="train")
    Hc, hs = direct_flight_channels(s, episodes)

    def covered(share):
        snr = sensing_snr(hs, zf_share_beams(Hc, hs, s, share), s.noise_gbs_w, s.sensing_gain_lin)
        return np.mean(snr.mean(axis=-1) >= s.snr_min_lin * (1 - 1e-9))

    grid = np.linspace(0, 1, 201)
    best = max(covered(r) for r in grid)
    assert covered(method.share) >= min(best, 0.95)
    assert all(covered(r) < covered(method.share) for r in grid if r < method.share - 1e-9)


def test_smallest_covering_share_handles_snr_that_falls_with_the_share():
    # Episode intervals of ρ: [0.2, 1], [0.5, 1], [0, 0.1] (sensing beam weaker than the leak), and empty.
    low, high = np.array([0.2, 0.5, 0.0, 0.7]), np.array([1.0, 1.0, 0.1, 0.6])
    assert smallest_covering_share(low, high, coverage=0.5) == 0.5  # 2 of 4 first at 0.5 ([0.2, 1] and [0.5, 1])
    assert smallest_covering_share(low, high, coverage=0.25) == 0.0
    assert smallest_covering_share(low, high, coverage=0.95) == 0.5  # unreachable: most coverage, least ρ
    a, b = np.array([[2.0, 0.5]]), np.array([[1.0, 1.5]])  # slot 0 falls with ρ, slot 1 rises
    lo, hi = share_intervals(a, b, goal=1.0)
    np.testing.assert_allclose([lo[0], hi[0]], [0.5, 1.0])


def test_smallest_covering():
    assert smallest_covering(np.array([0.3, 0.1, 0.2] * 10 + [0.9])) == 0.3  # 95 % of 31 needs 30 episodes
    assert smallest_covering(np.array([0.5, np.inf, 0.2])) == 0.5  # 95 % unreachable: meet as many as possible
    assert smallest_covering(np.array([np.inf, np.inf])) == 0.0


def test_calibration_classifies_the_presets():
    paper = calibrate(Scenario.preset("paper"), 2, progress=False)
    assert set(paper["classes"]) == {"infeasible"}
    assert np.all(paper["max_db"] < 1.0) and np.all(paper["leak_db"] < paper["max_db"])
    # default binds (docs/system-model.md): rate-only beams miss Γ_min, beams that trade rate for it can meet it
    default = Scenario.preset("default")
    binding = calibrate(default, 2, progress=False)
    assert set(binding["classes"]) == {"binding"}
    assert np.all(binding["leak_db"] < default.snr_min) and np.all(binding["max_db"] >= default.snr_min)
    assert calibrate_main(["--seed", "-1"]) == 2
