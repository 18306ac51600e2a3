"""Scoring puts constraints first (harness §1): the feasible sum-rate, the closest approaches and the summary."""

import numpy as np
import pandas as pd
import pytest

from lscbench import Scenario, make_episodes
from lscbench.harness.results import complete_episodes
from lscbench.harness.evaluate import failed_record, slot_rows
from lscbench.harness.stats import probability_of_improvement, summary_table, terminal_table
from lscbench.model.mobility import straight_flight_path
from lscbench.model.record import episode_records, feasible_score
from lscbench.model.signal import scale_to_power


def test_feasible_score_is_the_sum_rate_where_feasible_and_zero_elsewhere():
    rates = np.array([120.5, 80.0, np.nan, 0.0])
    feasible = np.array([True, False, False, True])
    np.testing.assert_array_equal(feasible_score(rates, feasible), [120.5, 0.0, 0.0, 0.0])


def constructed_records(collide: bool):
    """Two episodes of a two-UAV scenario on straight flights, with UAV 1 moved onto UAV 0 in slot 5 when
    ``collide``; and the positions, targets and per-slot arrays they were scored from."""
    s = Scenario.preset("default").replace(n_uavs=2)
    episodes = make_episodes(s, 2, seed=3)
    positions = straight_flight_path(episodes.uav_start, episodes.uav_end, s.n_slots, s.uav_speed)
    if collide:
        positions[:, 5, 1] = positions[:, 5, 0] + [3.0, 4.0]  # 5 m apart at slot 5
    rng = np.random.default_rng(0)
    shape = (2, s.n_slots, s.n_antennas, s.n_uavs + s.n_antennas)
    W = scale_to_power(rng.standard_normal(shape) + 1j * rng.standard_normal(shape), s.p_max_w)
    records, arrays = episode_records(s, positions, W, episodes.target, episodes.uav_end)
    return s, episodes, positions, records, arrays


def test_an_episode_that_breaks_d_min_scores_zero_whatever_its_rate():
    _, _, _, records, _ = constructed_records(collide=True)
    for record in records:
        assert record["n_collisions"] >= 1 and not record["feasible"] and record["sum_rate"] > 0
        assert record["feasible_sum_rate"] == 0.0
        assert record["min_uav_distance_m"] == pytest.approx(5.0)
    s = Scenario.preset("default").replace(n_uavs=2, snr_min=-200.0)  # sensing met by any beam
    episodes = make_episodes(s, 2, seed=3)
    positions = straight_flight_path(episodes.uav_start, episodes.uav_end, s.n_slots, s.uav_speed)
    W = scale_to_power(np.ones((2, s.n_slots, s.n_antennas, s.n_uavs + s.n_antennas), complex), s.p_max_w)
    records = episode_records(s, positions, W, episodes.target, episodes.uav_end)[0]
    assert any(record["feasible"] for record in records)
    for record in records:
        if record["feasible"]:
            assert record["feasible_sum_rate"] == record["sum_rate"] > 0


def test_stored_rows_without_the_new_columns_are_completed_as_new_records_are_scored():
    """Units stored before feasible_sum_rate and the closest approaches existed get them from their own record
    and their recorded positions (slots.parquet): the same values as scoring the episodes afresh."""
    s, episodes, positions, records, arrays = constructed_records(collide=True)
    rows, slots = [], []
    for e, record in enumerate(records):
        keys = {"method": "m", "run": 0, "episode": e}
        rows.append(dict(keys, **record, status="ok"))
        slots += slot_rows(keys, positions[e], episodes.target[e], {k: v[e] for k, v in arrays.items()}, [None] * 40)
    fresh = pd.DataFrame(rows)
    stored = fresh.drop(columns=["feasible_sum_rate", "min_uav_distance_m", "min_target_distance_m"])
    completed = complete_episodes(stored.iloc[::-1], pd.DataFrame(slots).sample(frac=1.0, random_state=0), s)
    completed = completed.sort_values("episode")
    for column in ("feasible_sum_rate", "min_uav_distance_m", "min_target_distance_m"):
        np.testing.assert_allclose(completed[column], fresh[column], rtol=1e-12)
    assert complete_episodes(fresh, pd.DataFrame(slots), s).equals(fresh)
    # A unit whose episodes all failed stored no slots: its rows score 0 and have no distances, not a KeyError.
    failed = stored.assign(sum_rate=np.nan, feasible=False, status="error")
    completed = complete_episodes(failed, pd.DataFrame(), s)
    assert (completed["feasible_sum_rate"] == 0).all()
    assert completed[["min_uav_distance_m", "min_target_distance_m"]].isna().all().all()


def summary_rows() -> pd.DataFrame:
    """A scenario where 'crash' earns the most raw rate but breaks D_min in 3 of its 4 episodes."""
    rows = []
    for method, rate, feasible, oracle in (("crash", 500.0, (True, False, False, False), False),
                                           ("careful", 300.0, (True,) * 4, False),
                                           ("sca", 400.0, (True,) * 4, True), ("random", 10.0, (False,) * 4, False)):
        for episode, ok in enumerate(feasible):
            rows.append({"scenario_hash": "s", "method": method, "oracle": oracle, "run": 0, "episode": episode,
                         "status": "ok", "sum_rate": rate, "feasible": ok, "feasible_sum_rate": rate * ok,
                         "mission_ok": True, "sensing_ok": True, "power_ok": True, "speed_ok": True,
                         "n_collisions": 0 if ok else 2, "min_uav_distance_m": 12.0 if ok else 4.0,
                         "min_target_distance_m": 30.0,
                         "bf_efficiency": 0.5, "sensing_snr_db": 1.5, "decide_ms": 1.0, "solver_warnings": 0})
    return pd.DataFrame(rows)


def test_the_summary_ranks_by_feasible_sum_rate_and_reports_the_raw_one_beside_it():
    table = summary_table(summary_rows(), {("s", "careful"): 12.0}).set_index("method")
    assert list(table.index) == ["sca (oracle)", "careful", "crash", "random"]
    crash = table.loc["crash"]
    assert crash["feasible_%"] == 25.0 and crash["collision_free_%"] == 25.0
    assert crash["feasible_sum_rate_mean"] == pytest.approx(125.0) and crash["sum_rate_mean"] == 500.0
    assert crash["sum_rate_feasible_mean"] == 500.0 and crash["violations_mean"] == pytest.approx(1.5)
    assert crash["min_uav_distance_m"] == 4.0 and crash["of_oracle"] == pytest.approx(125 / 400)
    assert table.loc["careful", "score"] == pytest.approx(300 / 400)  # random's feasible sum-rate is 0
    assert table.loc["careful", "train_s"] == 12.0


def test_a_failed_episode_scores_zero_so_failing_cannot_raise_a_methods_mean():
    # 'flaky' scores 100 where it finishes and fails on two episodes; 'steady' scores 80 on all four. Leaving the
    # failures out would rank flaky first at 100.
    rows = []
    for method, rates in (("flaky", (100.0, 100.0, None, None)), ("steady", (80.0,) * 4)):
        for run in (0, 1):
            for episode, rate in enumerate(rates):
                record = failed_record() if rate is None else {
                    "sum_rate": rate, "feasible": True, "feasible_sum_rate": rate, "mission_ok": True,
                    "sensing_ok": True, "power_ok": True, "speed_ok": True, "n_collisions": 0,
                    "min_uav_distance_m": 12.0, "min_target_distance_m": 30.0, "bf_efficiency": 0.5,
                    "sensing_snr_db": 1.5, "solver_warnings": 0}
                rows.append(dict(record, scenario_hash="s", method=method, oracle=False, run=run, episode=episode,
                                 episode_hash=f"e{episode}", decide_ms=1.0,
                                 status="ok" if rate is not None else "error"))
    episodes = pd.DataFrame(rows)
    table = summary_table(episodes, {}).set_index("method")
    assert list(table.index) == ["steady", "flaky"]
    flaky = table.loc["flaky"]
    assert flaky["feasible_sum_rate_mean"] == 50.0 and flaky["feasible_%"] == 50.0 and flaky["errors"] == 4
    assert flaky["sum_rate_mean"] == 100.0  # the raw figure is over the finished episodes only
    assert np.isfinite(flaky["iqm_ci_low"]) and flaky["iqm_ci_low"] <= 50.0 <= flaky["iqm_ci_high"]
    # steady beats flaky on the two failed episodes and loses on the two others: one half, not zero
    assert probability_of_improvement(episodes, "steady", "flaky").probability == 0.5


def test_the_terminal_summary_fits_120_columns():
    rows = summary_rows().replace({"method": {"careful": "sb3-recurrentppo-shaped"}})
    rows = pd.concat([rows.assign(n_uavs=m, scenario_hash=f"s{m}") for m in (2, 5)], ignore_index=True)
    table = summary_table(rows, {}, ["n_uavs"])
    text = terminal_table(table, ["n_uavs"])
    lines = text.splitlines()
    assert len(lines) == 1 + len(table) and max(map(len, lines)) <= 120
    assert "sb3-recurrentppo-shaped" in text and "sca (oracle)" in text and "31.2 %" in text
