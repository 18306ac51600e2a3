import numpy as np
import pandas as pd
import pytest

from lscbench import Scenario, compare, make_episodes
from lscbench.calibrate import calibrate
from lscbench.episodes import straight_flight_channels
from lscbench.methods.base import FitContext
from lscbench.methods.model_based import StraightZF, smallest_covering, zf_share_beams
from lscbench.signal import sensing_snr

MODEL_BASED = "random,straight-zf,sca-straight,sca"


# The regression reference's small scenario: the oracle solves it in seconds per episode instead of minutes,
# which keeps CI within its time; the properties below do not depend on the scenario's size.
SMALL = ["n_antennas=4", "n_uavs=2", "n_slots=20", "uav_speed=20"]


def run_compare(tmp_path, scenario, episodes, methods=MODEL_BASED, overrides=()):
    out = tmp_path / scenario
    sets = [item for text in overrides for item in ("--set", text)]
    code = compare.main(["--methods", methods, "--scenario", scenario, *sets, "--profile", "smoke",
                         "--episodes", str(episodes), "--jobs", "2", "--out", str(out)])
    return code, pd.read_parquet(out / "episodes.parquet"), pd.read_parquet(out / "slots.parquet"), out


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    return run_compare(tmp_path_factory.mktemp("default"), "default", 3, overrides=SMALL)


def test_sca_oracle_meets_every_constraint_and_beats_sca_straight(default_run):
    code, episodes, _, out = default_run
    assert code == 0 and set(episodes["status"]) == {"ok"}
    sca = episodes[episodes["method"] == "sca"].set_index("episode")
    straight = episodes[episodes["method"] == "sca-straight"].set_index("episode")
    assert sca["oracle"].all() and not straight["oracle"].any()
    # The harness computed these from the oracle's positions: speed, end points, collisions, power, sensing.
    assert sca["feasible"].all() and sca["speed_ok"].all() and sca["mission_ok"].all()
    assert (sca["n_collisions"] == 0).all()
    for episode, row in straight.iterrows():
        if row["feasible"]:
            assert sca.loc[episode, "sum_rate"] >= row["sum_rate"]
    assert "sca (oracle)" in (out / "summary.md").read_text()


def test_every_method_stays_below_the_dpc_bound(default_run):
    _, episodes, slots, _ = default_run
    assert (episodes["bf_efficiency"] <= 1 + 1e-6).all() and (episodes["bf_efficiency"] > 0).all()
    rows = slots[slots["slot"] < 20]  # the last row of an episode holds the final positions u(T), no rate
    assert len(rows) == len(episodes) * 20
    assert (rows["rate"] <= rows["bound"] * (1 + 1e-6)).all()


def test_paper_preset_runs_everything_and_reports_sensing_unmet(tmp_path):
    code, episodes, _, _ = run_compare(tmp_path, "paper", 1, overrides=SMALL)
    assert code == 0
    assert set(episodes["status"]) == {"ok"} and set(episodes["method"]) == set(MODEL_BASED.split(","))
    assert not episodes["sensing_ok"].any() and not episodes["feasible"].any()
    assert (episodes["sensing_snr_db"] < -60).all()


def test_straight_zf_share_is_the_smallest_that_covers_95_percent():
    s = Scenario.preset("default")
    method = StraightZF()
    method.fit(s, FitContext(run=0, seed=0, training_episodes=40))
    episodes = make_episodes(s, 40, seed=0, split="train")
    Hc, hs = straight_flight_channels(s, episodes)

    def covered(share):
        snr = sensing_snr(hs, zf_share_beams(Hc, hs, s, share), s.noise_gbs_w, s.sensing_gain_lin)
        return np.mean(snr.mean(axis=-1) >= s.snr_min_lin * (1 - 1e-9))

    assert 0 < method.share < 1
    assert covered(method.share) >= 0.95
    assert covered(method.share - 1e-3) < 0.95


def test_smallest_covering():
    assert smallest_covering(np.array([0.3, 0.1, 0.2] * 10 + [0.9])) == 0.3  # 95 % of 31 needs 30 episodes
    assert smallest_covering(np.array([0.5, np.inf, 0.2])) == 0.5  # 95 % unreachable: meet as many as possible
    assert smallest_covering(np.array([np.inf, np.inf])) == 0.0


def test_calibration_classifies_the_presets():
    paper = calibrate(Scenario.preset("paper"), 2, progress=False)
    assert set(paper["classes"]) == {"infeasible"}
    assert np.all(paper["max_db"] < 1.0) and np.all(paper["leak_db"] < paper["max_db"])
