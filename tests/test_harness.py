"""The harness at scale: statistics, sweeps, resume after a kill, fault isolation, Ray, regression checks."""

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lscbench import Scenario, compare, methods, regress
from lscbench.harness.stats import Bootstrap, iqm, iqm_interval, probability_of_improvement
from lscbench.cli import parse_sweep, parse_sweeps
from lscbench.harness import api
from lscbench.harness.api import sweep_scenarios
from lscbench.harness.evaluate import cpu_model
from lscbench.model.scenario import ConfigError

from conftest import SHARES_SMALL_SMOKE, SMALL_SMOKE, SMALL_SMOKE_REFERENCE, assert_same_rows, compare_command

SMALL = [item for text in SMALL_SMOKE for item in ("--set", text)]
VARYING = ["wall_s", "decide_ms"]  # timing columns: the only ones that may differ between two runs


def episodes_of(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "episodes.parquet").drop(columns=VARYING)


# ---- statistics -----------------------------------------------------------------------------------------
def test_iqm_interval_treats_shared_episodes_as_one_sample(rng):
    """Every run plays the same eval episodes: copies of one run add no information, so the interval must not
    narrow (resampling each run's episodes on its own would shrink it by about sqrt(5))."""
    scores = rng.normal(10, 3, 16)[None]
    one = iqm_interval(scores)
    five = iqm_interval(np.repeat(scores, 5, axis=0))
    assert five[1] - five[0] == pytest.approx(one[1] - one[0], rel=0.1)


def test_iqm_interval_carries_the_run_to_run_variation():
    """Runs that differ only by an offset, on episodes that all score alike within a run: the spread comes from
    the runs alone and must show in the interval."""
    scores = np.arange(4.0)[:, None] + np.zeros((4, 16))
    low, high = iqm_interval(scores)
    assert low < iqm(scores.ravel()) < high and high - low >= 1.0


def test_iqm_interval_covers_the_iqm_and_is_reproducible(rng):
    scores = rng.normal(10, 2, (2, 16)) + np.array([[0.0], [2.0]])
    low, high = iqm_interval(scores)
    assert low < iqm(scores.ravel()) < high
    assert (low, high) == iqm_interval(scores)
    wider = iqm_interval(scores, Bootstrap(confidence=0.99))
    assert wider[0] <= low and wider[1] >= high
    scores[1, 3] = np.nan  # an episode that one run failed is left out for every run
    assert iqm_interval(scores) == iqm_interval(np.delete(scores, 3, axis=1))
    assert np.isnan(iqm_interval(scores[:, :1])[0])


def test_probability_of_improvement_matches_pair_counting(rng):
    rows = []
    for episode in range(6):
        for method, runs, shift in (("a", 3, 0.3), ("b", 2, 0.0)):
            for run in range(runs):
                value = float(np.round(rng.normal(shift, 1.0), 1))  # rounding makes ties
                rows.append({"method": method, "run": run, "scenario_hash": "s", "episode_hash": f"e{episode}",
                             "sum_rate": value, "status": "ok"})
    frame = pd.DataFrame(rows)
    counted = []
    for _, group in frame.groupby("episode_hash"):
        a = group.loc[group["method"] == "a", "sum_rate"].to_numpy()
        b = group.loc[group["method"] == "b", "sum_rate"].to_numpy()
        counted.append(np.mean([(x > y) + 0.5 * (x == y) for x in a for y in b]))
    ab = probability_of_improvement(frame, "a", "b", metric="sum_rate")
    ba = probability_of_improvement(frame, "b", "a", metric="sum_rate")
    assert ab.probability == pytest.approx(np.mean(counted), abs=1e-12)
    assert ab.probability + ba.probability == pytest.approx(1.0, abs=1e-12)
    assert ab.low <= ab.probability <= ab.high and ab.episodes == 6


# ---- sweeps ---------------------------------------------------------------------------------------------
def test_sweeps_are_a_cross_product_in_order():
    base = Scenario.preset("default")
    scenarios = sweep_scenarios(base, parse_sweeps(["n_uavs=2,3", "n_slots=40,50"]))
    assert [(s.n_uavs, s.n_slots) for s in scenarios] == [(2, 40), (2, 50), (3, 40), (3, 50)]
    assert parse_sweep("gbs_xy=[0, 0],[0, 10]") == ("gbs_xy", [[0, 0], [0, 10]])
    assert parse_sweep("sensing_constraint=average,per_slot")[1] == ["average", "per_slot"]
    with pytest.raises(ConfigError, match="^n_uavs: must be an integer"):
        sweep_scenarios(base, parse_sweeps(["n_uavs=2,0"]))
    with pytest.raises(ConfigError, match="are the same scenario"):
        sweep_scenarios(base, parse_sweeps(["p_max=40,40.0"]))
    with pytest.raises(ConfigError, match="^--sweep: a field is swept twice: n_uavs, n_uavs"):
        parse_sweeps(["n_uavs=2,3", "n_uavs=4"])


def test_a_sweep_shares_the_target_paths_and_labels_every_row(tmp_path):
    out = tmp_path / "r"
    assert compare.main(["--methods", "random,zf-direct", "--episodes", "2", "--jobs", "1", "--sweep",
                         "n_uavs=2,3", "--vs", "random,zf-direct", "--out", str(out)]) == 0
    episodes = pd.read_parquet(out / "episodes.parquet")
    assert len(episodes) == 2 * 2 * 2 and episodes.groupby(["n_uavs", "method"]).size().eq(2).all()
    assert episodes.groupby("n_uavs")["scenario_hash"].nunique().eq(1).all()
    assert episodes["scenario_hash"].nunique() == 2 and (episodes["n_slots"] == 40).all()
    for name in ("uav_start_box_x_min", "target_start_z", "sensing_gain_db"):
        assert name in episodes.columns
    slots = pd.read_parquet(out / "slots.parquet")
    targets = {m: g.sort_values(["episode", "slot"])[["target_x", "target_y", "target_z"]].to_numpy()
               for m, g in slots[slots["method"] == "random"].groupby("n_uavs")}
    np.testing.assert_array_equal(targets[2], targets[3])  # system-model §8: part 0 depends only on the target
    assert "u2_x" in slots.columns and slots.loc[slots["n_uavs"] == 2, "u2_x"].isna().all()
    summary = (out / "summary.md").read_text()
    assert summary.startswith("| n_uavs | method |") and summary.count("P(random > zf-direct)") == 2
    meta = json.loads((out / "meta.json").read_text())
    assert meta["sweep"] == {"n_uavs": [2, 3]} and [s["n_uavs"] for s in meta["scenarios"]] == [2, 3]


# ---- fault isolation and resume ------------------------------------------------------------------------
def small_smoke_arguments(chosen: list[str], episodes: int, out: Path, *extra: str) -> list[str]:
    """The command line of the small-smoke reference's comparison, restricted to the ``chosen`` methods and its
    first ``episodes`` eval episodes."""
    comparison = dict(json.loads(SMALL_SMOKE_REFERENCE.read_text())["comparison"], methods=chosen, episodes=episodes)
    return [*compare_command(comparison, out, jobs=1), *extra]


RESUMED = ["random", "zf-direct", "sca", "deeplsc"]
"""A method of each kind: random, deterministic, trained, and the oracle, which runs one unit per episode."""
EPISODES = 2
"""Eval episodes of the resume test: sca's two block units, so that a kill can land between them."""


@SHARES_SMALL_SMOKE
def test_resume_after_sigkill_gives_the_uninterrupted_episodes(tmp_path, small_smoke):
    # sca splits its episodes into one unit each (harness §3): random, zf-direct, deeplsc and sca's 2 blocks = 5
    # units. The uninterrupted run is the session's small-smoke comparison, of which these are 4 methods.
    out = tmp_path / "killed"
    args = small_smoke_arguments(RESUMED, EPISODES, out)
    proc = subprocess.Popen([sys.executable, "-m", "lscbench.compare", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    units = out / "units"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if units.is_dir() and any(not p.name.startswith(".") for p in units.iterdir()):
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = [p for p in units.iterdir() if not p.name.startswith(".")]
    assert 1 <= len(done) < 5, "the kill should land between the first and the last unit"
    assert not (out / "episodes.parquet").exists()
    (units / f".{done[0].name}.abc.tmp").mkdir(exist_ok=True)  # as a kill during a unit's write leaves it

    assert compare.main([*args, "--resume"]) == 0
    meta = json.loads((out / "meta.json").read_text())
    assert len(meta["resumed_units"]) == len(done)
    assert not list(units.glob(".*.tmp"))
    resumed = pd.read_parquet(out / "episodes.parquet").drop(columns=VARYING)
    assert not resumed.duplicated(["scenario_hash", "method", "run", "episode"]).any()
    assert_same_rows(resumed, small_smoke.rows_of("episodes", RESUMED, EPISODES).drop(columns=VARYING))
    assert_same_rows(pd.read_parquet(out / "slots.parquet"), small_smoke.rows_of("slots", RESUMED, EPISODES))
    assert_same_rows(pd.read_parquet(out / "curves.parquet").drop(columns="train_wall_s"),
                     small_smoke.rows_of("curves", RESUMED).drop(columns="train_wall_s"))
    assert len(list(units.glob("sca-run0-*"))) == EPISODES  # one unit per episode:
    assert all(len(list(units.glob(f"sca-run0-*-ep{e}-{e}-*"))) == 1 for e in range(EPISODES))
    # Every unit says where it ran, and a learner with how many torch threads it trained.
    records = {p.name: json.loads((p / "unit.json").read_text()) for p in units.iterdir()}
    assert {r["machine"]["cpu"] for r in records.values()} == {cpu_model()}
    learner = next(r for name, r in records.items() if name.startswith("deeplsc-"))
    assert learner["machine"]["torch_threads"] >= 1


def session_processes(session: int) -> set[int]:
    """The processes of ``session`` that have not ended (zombies left out), from Linux's /proc."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            state, _, _, sid = stat.read_text().rsplit(")", 1)[1].split()[:4]
        except OSError:  # gone meanwhile
            continue
        if state != "Z" and int(sid) == session:
            found.add(int(stat.parent.name))
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the process table from /proc")
def test_a_sigterm_to_compare_stops_its_workers(tmp_path):
    """A plain ``kill PID`` of ``compare --jobs 2`` ended the parent alone: its fork server, the queue's manager
    and both workers went on training (here, two learners at quick, minutes each)."""
    args = ["--methods", "deeplsc,ac2", "--profile", "quick", "--episodes", "1", "--runs", "1", "--jobs", "2",
            "--out", str(tmp_path / "out")]
    parent = subprocess.Popen([sys.executable, "-m", "lscbench.compare", *args], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        # The parent, its resource tracker, the fork server, the queue's manager and the 2 workers (Linux, 3.11+).
        while len(session_processes(parent.pid)) < 6 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(session_processes(parent.pid)) >= 6, "the workers should have started"
        parent.send_signal(signal.SIGTERM)
        assert parent.wait(timeout=60) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 30
        while session_processes(parent.pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not session_processes(parent.pid)
    finally:
        with contextlib.suppress(ProcessLookupError):  # left behind, they would train on beside the test run
            os.killpg(parent.pid, signal.SIGKILL)
        parent.wait()


def test_episode_blocks_cover_every_episode_once():
    assert api.episode_blocks(None, 16) == [None]
    assert api.episode_blocks(4, 4) == [None]
    blocks = api.episode_blocks(3, 7)
    assert blocks == [(0, 3), (3, 6), (6, 7)]
    assert [e for first, stop in blocks for e in range(first, stop)] == list(range(7))


class FailingFit(methods.CausalMethod):
    name = "test-failing-fit"

    def fit(self, scenario, context):
        raise RuntimeError("no convergence")


def test_a_failing_unit_is_recorded_the_others_go_on_and_resume_retries_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(methods.registry._REGISTRY, FailingFit.name, FailingFit)
    out = tmp_path / "r"
    args = ["--methods", f"random,{FailingFit.name}", "--episodes", "2", "--jobs", "1", "--out", str(out), *SMALL]
    assert compare.main(args) == 1
    assert "1 failure(s)" in capsys.readouterr().err
    episodes = pd.read_parquet(out / "episodes.parquet")
    assert list(episodes.groupby("method", sort=False)["status"].unique().map(tuple)) == [("ok",), ("error",)]
    meta = json.loads((out / "meta.json").read_text())
    assert [e["stage"] for e in meta["errors"]] == ["fit"] and "no convergence" in meta["errors"][0]["traceback"]
    assert compare.main([*args, "--resume"]) == 1
    assert "resume: 1 of 2 units already finished" in capsys.readouterr().err


@SHARES_SMALL_SMOKE
def test_ray_executor_gives_the_local_episodes(tmp_path, small_smoke):
    ray = pytest.importorskip("ray")  # the lscbench[cluster] extra; CI installs it
    # The local run is the session's small-smoke comparison, in-process with one torch thread, as a Ray task has.
    # One eval episode, which sca plays as one unit (its episode blocks are the resume test's).
    local = {"episodes": small_smoke.rows_of("episodes", RESUMED, 1).drop(columns=VARYING),
             "curves": small_smoke.rows_of("curves", RESUMED).drop(columns="train_wall_s")}
    out = tmp_path / "ray"
    args = small_smoke_arguments(RESUMED, 1, out, "--executor", "ray")
    assert compare.main(args) == 0  # starts and stops its own Ray
    assert not ray.is_initialized()
    assert_same_rows(episodes_of(out), local["episodes"])
    assert_same_rows(pd.read_parquet(out / "curves.parquet").drop(columns="train_wall_s"),
                     local["curves"])  # deeplsc trained in a Ray worker as in-process, less the wall-clock seconds
    redone = next((out / "units").glob("zf-direct-*"))  # the cheapest unit: training under Ray is checked above
    shutil.rmtree(redone)
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    try:
        assert compare.main([*args, "--resume"]) == 0
    finally:
        ray.shutdown()
    # random, deeplsc and sca's episode block were kept; zf-direct ran again.
    assert len(json.loads((out / "meta.json").read_text())["resumed_units"]) == 3 and redone.is_dir()
    assert_same_rows(episodes_of(out), local["episodes"])


# ---- regression checks ----------------------------------------------------------------------------------
def test_regress_passes_on_a_rerun_and_names_a_perturbed_number(tmp_path, capsys):
    path = tmp_path / "tiny-smoke.json"
    path.write_text(json.dumps({
        "comparison": {"scenario": "default", "set": SMALL_SMOKE, "profile": "smoke", "episodes": 2, "seed": 0,
                       "methods": ["random", "zf-direct"]},
        "tolerances": {kind: {m: {"rel": 1e-6} for m in regress.METRICS} for kind in ("deterministic", "learning")},
    }))
    with pytest.raises(ConfigError, match="no reference sum_rate_mean, .* for random; run --update"):
        regress.load_reference(path)
    assert regress.main(["--update", "--references", str(tmp_path), "--jobs", "1"]) == 0
    reference = json.loads(path.read_text())
    assert set(reference["methods"]) == {"random", "zf-direct"}
    assert regress.main(["--references", str(tmp_path), "--jobs", "1"]) == 0
    value = reference["methods"]["zf-direct"]["sum_rate_mean"]
    reference["methods"]["zf-direct"]["sum_rate_mean"] = value * (1 + 1e-5)
    path.write_text(json.dumps(reference))
    capsys.readouterr()
    assert regress.main(["--references", str(tmp_path), "--jobs", "1"]) == 1
    drift = [line for line in capsys.readouterr().err.splitlines() if "drift:" in line]
    assert len(drift) == 1
    assert drift[0].startswith(f"regress tiny-smoke.json: drift: zf-direct sum_rate_mean: reference "
                               f"{value * (1 + 1e-5):.10g}, value {value:.10g}, tolerance rel 1e-06")


@SHARES_SMALL_SMOKE
def test_the_committed_small_smoke_reference_holds(small_smoke):
    """``python -m lscbench.regress``'s check (harness §5) of the committed reference, on the session's run of its
    comparison: CI's regression check."""
    assert small_smoke.code == 0
    reference = regress.load_reference(SMALL_SMOKE_REFERENCE)
    assert regress.check_numbers(reference, regress.numbers(small_smoke.episodes)) == []
    committed = sorted((Path(__file__).parents[1] / "benchmarks" / "reference").glob("*.json"))
    assert committed == [SMALL_SMOKE_REFERENCE], "a new reference file needs its check in the suite, as this one"


def test_committed_references_are_complete():
    files = sorted((Path(__file__).parents[1] / "benchmarks" / "reference").glob("*.json"))
    assert files
    for path in files:
        reference = regress.load_reference(path)
        assert set(reference["methods"]) == set(reference["comparison"]["methods"])
        for kind in {regress.tolerance_kind(method) for method in reference["comparison"]["methods"]}:
            assert set(reference["tolerances"][kind]) == set(regress.METRICS)
        assert reference["scenario_hash"] == regress.reference_scenario(reference["comparison"]).content_hash()


def test_the_nlp_oracle_is_held_to_its_own_tolerances_and_every_other_deterministic_method_to_1e_6(tmp_path):
    assert [regress.tolerance_kind(m) for m in ("sca", "sca-direct", "zf-direct", "apg-hybrid")] == \
        ["nlp", "deterministic", "deterministic", "learning"]
    numbers = {m: 100.0 for m in regress.METRICS}
    reference = {"comparison": {"methods": ["sca", "sca-direct"]},
                 "tolerances": {"deterministic": {m: {"rel": 1e-6} for m in regress.METRICS},
                                "nlp": {m: {"rel": 1e-3} for m in regress.METRICS}},
                 "methods": {"sca": numbers, "sca-direct": numbers}}
    moved = {m: 100.01 for m in regress.METRICS}  # 1e-4 relative: IPOPT's drift across CPUs, not the engine's
    lines = regress.drifts(reference, {"sca": moved, "sca-direct": moved})
    assert lines and all(line.startswith("sca-direct ") and line.endswith("(deterministic)") for line in lines)
    assert len(regress.drifts(reference, {"sca": {m: 100.2 for m in regress.METRICS}, "sca-direct": numbers})) \
        == len(regress.METRICS)
    path = tmp_path / "no-nlp.json"
    path.write_text(json.dumps({"comparison": {"scenario": "default", "profile": "smoke", "episodes": 1, "seed": 0,
                                               "methods": ["sca"]},
                                "tolerances": {"deterministic": reference["tolerances"]["deterministic"]}}))
    with pytest.raises(ConfigError, match=r"tolerances\.nlp\.sum_rate_mean must be an object"):
        regress.load_reference(path, with_numbers=False)
