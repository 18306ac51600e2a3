"""``python -m lscbench.bench oracle``: the oracle's standing over stored units, on hand-made unit folders."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lscbench import bench
from lscbench.model.scenario import ConfigError


def store_unit(root, folder, method, rows, n_uavs=2, n_slots=3):
    """A unit folder under ``root/folder/units`` holding episode ``rows`` (episode, sum_rate, feasible, wall_s)
    and slots with ``n_uavs`` UAVs over slots 0 … ``n_slots``."""
    unit = root / folder / "units" / f"{method}-unit"
    unit.mkdir(parents=True)
    episodes = pd.DataFrame([dict(method=method, run=0, episode=e, episode_hash=f"h{e}", scenario_hash="s",
                                  sum_rate=rate, feasible=ok, wall_s=wall) for e, rate, ok, wall in rows])
    episodes.to_parquet(unit / "episodes.parquet")
    slots = pd.DataFrame({"slot": range(n_slots + 1), **{f"u{m}_{axis}": 0.0 for m in range(n_uavs) for axis in "xy"}})
    slots.to_parquet(unit / "slots.parquet")


def test_leads_pair_feasible_records_of_one_episode_in_one_folder(tmp_path):
    store_unit(tmp_path, "quick/a", "sca", [(0, 100.0, True, 2.0), (1, 100.0, True, 4.0), (2, 100.0, False, 9.0)])
    # Episode 1's learner is infeasible and episode 2's oracle is: neither may count, however high its rate.
    store_unit(tmp_path, "quick/a", "apg", [(0, 103.0, True, 0.1), (1, 500.0, False, 0.1), (2, 500.0, True, 0.1)])
    # The same scenario and episodes in another folder pair with that folder's oracle only.
    store_unit(tmp_path, "paper/a", "sca", [(0, 200.0, True, 1.0)])
    store_unit(tmp_path, "paper/a", "apg", [(0, 190.0, True, 0.1)])
    leads = bench.oracle_leads(bench.stored_episodes(tmp_path)).set_index("folder")
    assert sorted(leads.index) == ["paper/a", "quick/a"]
    assert leads.loc["quick/a", "lead"] == pytest.approx(0.03)
    assert leads.loc["paper/a", "lead"] == pytest.approx(-0.05)
    lines = bench.bench_oracle(tmp_path)
    assert lines[-1].startswith("largest lead over sca: +3.00% by apg on quick/a")
    assert "eval episode 0 run 0: 103.00 against 100.00" in lines[-1]
    assert any("quick/a" in line and "M=2 T=3: median    4.0 s, max    9.0 s over 3 episodes" in line for line in lines)


def test_a_folder_without_units_is_an_error_naming_it(tmp_path):
    with pytest.raises(ConfigError, match=f"--results: {tmp_path} holds no stored units"):
        bench.bench_oracle(tmp_path)
    assert bench.main(["oracle", "--results", str(tmp_path)]) == 2


@pytest.mark.parametrize(("argv", "message"), [
    (["env", "--repeats", "0"], "--repeats: must be an integer >= 1, got 0"),
    (["jobs", "--eval-episodes", "0"], "--eval-episodes: must be an integer >= 1, got 0"),
    (["engine", "--engine-slots", "-3"], "--engine-slots: must be an integer >= 1, got -3"),
    (["train", "--method", "apg", "--profile", "huge"], "--profile: must be one of smoke, quick, paper, got 'huge'"),
])
def test_an_option_out_of_range_is_one_line_naming_it_before_any_work(argv, message, capsys):
    assert bench.main(argv) == 2
    out, err = capsys.readouterr()
    assert err == f"error: {message}\n" and out == ""  # refused before the machine line, let alone a timing


def test_the_gradient_check_reaches_single_uav_capacity_and_no_more():
    """``bench engine``'s independent check: with one UAV and no sensing weight the optimum is MRT at full power,
    log2(1 + P‖h‖²/σ²); the check must reach it (else it could not catch an engine that misses it) and never
    exceed it (its objective is the model's)."""
    from lscbench import Scenario
    from test_engine import stacked
    from test_sca import random_slots, single_uav_capacities

    s = Scenario.preset("default").replace(n_uavs=1)
    Hc, hs = stacked(random_slots(s, 4, seed=3))
    capacity = single_uav_capacities(Hc, s)[:, 0]
    check = bench.gradient_check(Hc, hs, s, lam=0.0, starts=4)
    assert np.all(check <= capacity * (1 + 1e-12))
    np.testing.assert_allclose(check, capacity, rtol=1e-6)


def test_the_best_schedule_is_the_least_makespan_and_never_below_the_simple_bounds():
    # Two workers: {25.2} against {21.9, 7.2, 0.6} (makespan 29.7) loses to {25.2, 0.6} against {21.9, 7.2} (29.1).
    assert bench.best_makespan([0.0, 7.2, 25.2, 21.9, 0.6], 2) == pytest.approx(29.1)
    assert bench.best_makespan([3, 3, 2, 2, 2], 2) == 6  # 3+3 | 2+2+2, where longest-first gives 7
    assert bench.best_makespan([1, 2, 3], 1) == 6
    durations = list(np.random.default_rng(0).uniform(1, 10, 9))
    for workers in (2, 3):
        assert bench.best_makespan(durations, workers) >= max(max(durations), sum(durations) / workers) - 1e-12
