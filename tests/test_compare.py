import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from lscbench import Scenario, compare, make_episodes, methods
from lscbench.evaluate import Unit, run_unit, score_trajectory
from lscbench.executors import Progress, run_local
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


def test_bad_input_is_one_line_without_traceback(tmp_path):
    for args, field in ((["--methods", "nope"], "methods"), (["--set", "n_uavs=0"], "n_uavs"),
                        (["--scenario", str(tmp_path / "none.toml")], "scenario"), (["--episodes", "0"], "--episodes")):
        proc = subprocess.run([sys.executable, "-m", "lscbench.compare", *args, "--out", str(tmp_path / "x")],
                              capture_output=True, text=True)
        assert proc.returncode == 2
        assert proc.stderr.strip().startswith(f"error: {field}") and len(proc.stderr.strip().splitlines()) == 1
        assert "Traceback" not in proc.stderr
    assert not (tmp_path / "x").exists()
    proc = subprocess.run([sys.executable, "-m", "lscbench.compare", "--methods", "nope"],
                          capture_output=True, text=True)
    assert "registered: " in proc.stderr and "random" in proc.stderr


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


def test_cuda_without_a_gpu_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert compare.main(["--methods", "deeplsc", "--device", "cuda", "--out", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.startswith("error: --device: cuda was asked for")
    assert not (tmp_path / "x").exists()
