import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
import pytest

from lscbench import Scenario, compare, make_episodes, methods
from lscbench.harness.evaluate import Unit, run_unit, score_trajectory
from lscbench.harness.executors import Progress, run_local
from lscbench.methods.base import CausalMethod, Decision
from lscbench.profiles import PROFILES


def test_compare_random_writes_results(tmp_path):
    out = tmp_path / "r"
    assert compare.main(["--methods", "random", "--episodes", "2", "--jobs", "1", "--out", str(out)]) == 0
    for name in ("episodes.parquet", "slots.parquet", "meta.json", "summary.md"):
        assert (out / name).stat().st_size > 0
    episodes = pd.read_parquet(out / "episodes.parquet")
    assert len(episodes) == 2 and set(episodes["status"]) == {"ok"}
    assert episodes.groupby("episode")["episode_hash"].nunique().eq(1).all()
    assert episodes["episode_hash"].nunique() == 2
    evals = make_episodes(Scenario.preset("default"), 2, seed=0, split="eval")
    assert list(episodes["episode_hash"]) == [evals.hash(0), evals.hash(1)]
    for column in ("sum_rate", "mean_rate", "sensing_snr_db", "min_slot_snr_db", "mission_ok", "n_collisions",
                   "power_ok", "sensing_ok", "feasible", "decide_ms", "method", "oracle", "run", "episode",
                   "scenario_hash", "seed", "wall_s"):
        assert column in episodes.columns
    assert episodes["mission_ok"].all() and episodes["power_ok"].all()
    slots = pd.read_parquet(out / "slots.parquet")
    T = 40
    assert len(slots) == 2 * (T + 1)
    per_episode = slots[slots["slot"] < T].groupby("episode")["rate"].sum()
    np.testing.assert_allclose(per_episode.to_numpy(), episodes["sum_rate"].to_numpy(), rtol=1e-12)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["scenario"]["n_uavs"] == 4 and meta["profile"]["name"] == "quick" and meta["errors"] == []
    assert "random" in (out / "summary.md").read_text()


# (command line, the start of its one-line message): harness §4. "{tmp}" is the test's folder.
BAD_COMMANDS = [
    (["--methods", "nope"], "error: methods: unknown method 'nope'; registered: "),
    (["--set", "n_uavs=0"], "error: n_uavs: must be an integer in [1, 8]"),
    (["--set", "n_slots=1"], "error: n_slots: must be an integer in [2, 10000]"),
    (["--set", "p_max=inf"], "error: p_max: must be a number in (-inf, inf)"),
    (["--set", "n_uavs=four"], "error: n_uavs: must be an integer"),
    (["--set", "antennas=4"], "error: antennas: unknown scenario field; allowed: "),
    (["--set", "uav_start_box=[[10, 0], [0, 1]]"], "error: uav_start_box: must be [[x_min, x_max]"),
    (["--set", "n_slots=20"], "error: uav_start_box, uav_end_box: the farthest start-end pair"),
    (["--set", "n_uavs"], "error: --set: expected FIELD=VALUE"),
    (["--set", "sensing_constraint=sometimes"], "error: sensing_constraint: must be one of average, per_slot"),
    (["--scenario", "{tmp}/missing.toml"], "error: scenario: cannot read file"),
    (["--scenario", "nosuchpreset"], "error: scenario: unknown preset 'nosuchpreset'"),
    (["--scenario", "{tmp}/unknown_field.toml"], "error: bogus: unknown scenario field"),
    (["--scenario", "{tmp}/broken.toml"], "error: scenario: {tmp}/broken.toml is not valid TOML"),
    (["--scenario", "{tmp}/wrong_type.toml"], "error: n_uavs: must be an integer in [1, 8], got 'four'"),
    (["--scenario", "{tmp}/nan_power.toml"], "error: p_max: must be a number"),
    (["--profile", "huge"], "error: profile: must be one of smoke, quick, paper"),
    (["--episodes", "0"], "error: --episodes: must be an integer >= 1"),
    (["--episodes", "many"], "error: argument --episodes: invalid int value: 'many'"),
    (["--seed", "-1"], "error: --seed: must be an integer >= 0"),
    (["--sweep", "n_uavs=2,9"], "error: n_uavs: must be an integer in [1, 8]"),
    (["--sweep", "n_uavs"], "error: --sweep: expected FIELD=V1,V2,..."),
    (["--sweep", "n_uavs=2,2"], "error: --sweep n_uavs: a value is listed twice"),
    (["--sweep", "p_max=40,40.0"], "error: --sweep: {'p_max': 40.0} and {'p_max': 40} are the same scenario"),
    (["--jobs", "0"], "error: --jobs: must be an integer >= 1"),
    (["--sweep", "n_uavs=2,3", "--set", "n_uavs=2"], "error: --sweep n_uavs: the field is also given with --set"),
    (["--vs", "random"], "error: --vs: expected two different methods A,B"),
    (["--methods", "random,zf-direct", "--vs", "random,sca"], "error: --vs: 'sca' is not among"),
    (["--executor", "dask"], "error: --executor: must be one of local, ray"),
    (["--ray-address", "auto"], "error: --ray-address: only with --executor ray"),
    (["--device", "tpu"], "error: --device: must be cpu, cuda or cuda:N"),
    (["--no-such-flag"], "error: unrecognized arguments: --no-such-flag"),
]


def test_bad_input_is_one_line_without_traceback_and_loses_nothing(tmp_path):
    (tmp_path / "unknown_field.toml").write_text("n_uavs = 3\nbogus = 1\n")
    (tmp_path / "broken.toml").write_text("n_uavs = = 3\n")
    (tmp_path / "wrong_type.toml").write_text('n_uavs = "four"\n')
    (tmp_path / "nan_power.toml").write_text("p_max = nan\n")
    out = tmp_path / "earlier"
    out.mkdir()
    (out / "summary.md").write_text("an earlier run\n")

    def run(case):
        args, message = case
        args = [a.replace("{tmp}", str(tmp_path)) for a in args]
        proc = subprocess.run([sys.executable, "-m", "lscbench.compare", *args, "--out", str(out), "--resume"],
                              capture_output=True, text=True, cwd=tmp_path)
        return args, message.replace("{tmp}", str(tmp_path)), proc

    assert len(BAD_COMMANDS) >= 15
    with ThreadPoolExecutor(max_workers=2) as pool:
        for args, message, proc in pool.map(run, BAD_COMMANDS):
            assert proc.returncode == 2, (args, proc.stderr)
            assert proc.stderr.startswith(message), (args, proc.stderr)
            assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr, args
            assert proc.stdout == "", args
    assert sorted(p.name for p in out.iterdir()) == ["summary.md"]
    assert (out / "summary.md").read_text() == "an earlier run\n"
    proc = subprocess.run([sys.executable, "-m", "lscbench.compare", "--resume"], capture_output=True, text=True,
                          cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.startswith("error: --resume: give the results directory")
    assert not (tmp_path / "results").exists()


def test_process_pool_gives_the_same_records_as_in_process():
    s = Scenario.preset("default").replace(n_slots=36)
    units = [Unit("random", run, s, 3, 4, PROFILES["smoke"]) for run in (0, 1)]
    columns = ["method", "run", "episode", "episode_hash", "sum_rate", "sensing_snr_db", "n_collisions"]
    frames = []
    for jobs in (1, 2):
        calls = []
        results = sorted(run_local(units, jobs, Progress(on_episode=lambda: calls.append(1))), key=lambda r: r.unit.run)
        assert len(calls) == 6
        frames.append(pd.DataFrame([row for r in results for row in r.episodes])[columns])
    pd.testing.assert_frame_equal(frames[0], frames[1])


def test_harness_scores_agree_with_the_environment():
    """Two code paths: the env's per-step physics and the harness's scoring of the recorded trajectory."""
    from lscbench.env import BatchEnv

    s = Scenario.preset("default")
    eps = make_episodes(s, 3, seed=2)
    env = BatchEnv(s, eps)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(s.n_slots):
        env.step(rng.uniform(-1, 1, (3, s.action_dim)))
    for i in range(3):
        record, per_slot = score_trajectory(s, eps, i, env.positions[i], env.W[i])
        np.testing.assert_allclose(per_slot["rate"], env.rate[i], rtol=1e-12)
        np.testing.assert_allclose(per_slot["snr"], env.snr[i], rtol=1e-12)
        assert record["sum_rate"] == pytest.approx(env.rate[i].sum(), rel=1e-12)
        assert record["sensing_snr_db"] == pytest.approx(10 * np.log10(env.snr[i].mean()), rel=1e-12)
        assert record["mission_ok"] and record["power_ok"] and record["speed_ok"]


class ExplodingMethod(CausalMethod):
    name = "test-exploding"

    def start_episode(self, scenario, mission, rng):
        return self

    def decide(self, state):
        if state.t == 3:
            raise FloatingPointError("solver diverged")
        n, m = state.Hc.shape
        return Decision(np.full((n, m + n), 1e-3 + 0j))


def test_a_failing_method_is_recorded_and_the_run_goes_on(monkeypatch):
    monkeypatch.setitem(methods.registry._REGISTRY, ExplodingMethod.name, ExplodingMethod)
    result = run_unit(Unit(ExplodingMethod.name, 0, Scenario.preset("default"), 2, 0, PROFILES["smoke"]))
    assert [r["status"] for r in result.episodes] == ["error", "error"]
    assert len(result.errors) == 2 and "solver diverged" in result.errors[0]["traceback"]
    assert not any(r["feasible"] for r in result.episodes)


@pytest.mark.parametrize("method", ["deeplsc", "apg", "apg-hybrid"])
def test_cuda_without_a_gpu_is_refused_before_any_work(tmp_path, monkeypatch, capsys, method):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert compare.main(["--methods", method, "--device", "cuda", "--out", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.startswith("error: --device: cuda was asked for")
    assert not (tmp_path / "x").exists()
