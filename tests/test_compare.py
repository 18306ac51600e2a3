import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from lscbench import Scenario, compare, make_episodes, methods
from lscbench.encoding import direct_action_dim
from lscbench.harness.evaluate import Unit, run_unit, score_trajectory
from lscbench.harness.executors import Progress, estimated_seconds, longest_first, run_local
from lscbench.methods.base import CausalMethod, Decision
from lscbench.profiles import PROFILES, Profile

import spec_physics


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
    (["--episodes", "0"], "error: episodes: must be an integer >= 1"),
    (["--episodes", "many"], "error: argument --episodes: invalid int value: 'many'"),
    (["--seed", "-1"], "error: seed: must be an integer >= 0"),
    (["--sweep", "n_uavs=2,9"], "error: n_uavs: must be an integer in [1, 8]"),
    (["--sweep", "n_uavs"], "error: --sweep: expected FIELD=V1,V2,..."),
    (["--sweep", "n_uavs=2,2"], "error: --sweep n_uavs: a value is listed twice"),
    (["--sweep", "p_max=40,40.0"], "error: sweeps: {'p_max': 40.0} and {'p_max': 40} are the same scenario"),
    (["--jobs", "0"], "error: jobs: must be an integer >= 1"),
    (["--sweep", "n_uavs=2,3", "--set", "n_uavs=2"], "error: sweeps: n_uavs is also given in overrides"),
    (["--vs", "random"], "error: versus: expected two different methods A,B"),
    (["--methods", "random,zf-direct", "--vs", "random,sca"], "error: versus: 'sca' is not among"),
    (["--executor", "dask"], "error: executor: must be one of local, ray"),
    (["--ray-address", "auto"], "error: ray_address: only with executor ray"),
    (["--device", "tpu"], "error: device: must be cpu, cuda or cuda:N"),
    (["--device", "cuda:x"], "error: device: must be cpu, cuda or cuda:N (N an integer >= 0), got 'cuda:x'"),
    (["--no-such-flag"], "error: unrecognized arguments: --no-such-flag"),
]


@pytest.fixture
def earlier_results(tmp_path):
    """A folder of bad scenario files, and an earlier results folder that no bad command may touch."""
    (tmp_path / "unknown_field.toml").write_text("n_uavs = 3\nbogus = 1\n")
    (tmp_path / "broken.toml").write_text("n_uavs = = 3\n")
    (tmp_path / "wrong_type.toml").write_text('n_uavs = "four"\n')
    (tmp_path / "nan_power.toml").write_text("p_max = nan\n")
    out = tmp_path / "earlier"
    out.mkdir()
    (out / "summary.md").write_text("an earlier run\n")
    yield out
    assert sorted(p.name for p in out.iterdir()) == ["summary.md"]
    assert (out / "summary.md").read_text() == "an earlier run\n"


def bad_command(case, tmp_path, out):
    args, message = case
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    return [*args, "--out", str(out), "--resume"], message.replace("{tmp}", str(tmp_path))


def assert_one_line_error(code, stdout, stderr, message, args):
    assert code == 2, (args, stderr)
    assert stderr.startswith(message), (args, stderr)
    assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr, args
    assert stdout == "", args


@pytest.mark.parametrize("case", BAD_COMMANDS, ids=[" ".join(args) for args, _ in BAD_COMMANDS])
def test_bad_input_is_one_line_without_traceback_and_loses_nothing(case, tmp_path, earlier_results, capsys,
                                                                   monkeypatch):
    monkeypatch.chdir(tmp_path)
    args, message = bad_command(case, tmp_path, earlier_results)
    try:
        code = compare.main(args)
    except SystemExit as exc:  # argparse's own errors leave through OneLineParser.error
        code = exc.code
    assert_one_line_error(code, *capsys.readouterr(), message, args)


# The interpreter's own path, once for each way out: a ConfigError returned by main and an argparse error.
@pytest.mark.parametrize("case", [BAD_COMMANDS[1], BAD_COMMANDS[-1]], ids=["config-error", "argparse-error"])
def test_bad_input_from_the_command_line_is_one_line(case, tmp_path, earlier_results):
    args, message = bad_command(case, tmp_path, earlier_results)
    proc = subprocess.run([sys.executable, "-m", "lscbench.compare", *args], capture_output=True, text=True,
                          cwd=tmp_path)
    assert_one_line_error(proc.returncode, proc.stdout, proc.stderr, message, args)


def test_resume_without_a_folder_is_refused_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert compare.main(["--resume"]) == 2
    assert capsys.readouterr().err.startswith("error: --resume: give the results directory")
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


def test_each_unit_records_the_torch_threads_of_the_process_that_trained_it(monkeypatch):
    """A learner's curve depends on its torch threads, so unit.json records them; they must be the worker's
    share (cores // jobs), not the parent's, which may not have loaded torch at all."""
    import os

    monkeypatch.setattr(os, "cpu_count", lambda: 4)  # so that --jobs 2 gives each worker 2 threads
    s = Scenario.preset("default").replace(n_uavs=2, n_slots=20, uav_speed=20.0)
    tiny = Profile("tiny", training_episodes=2, runs=2, fit_episodes=1)
    units = [Unit("ac2", run, s, 1, 0, tiny) for run in (0, 1)]
    reported: dict[int, list[int]] = {}
    progress = Progress(on_training=lambda unit, records: reported.setdefault(unit.run, []).extend(
        r["episode"] for r in records))
    assert [r.machine["torch_threads"] for r in run_local(units, 2, progress)] == [2, 2]
    assert reported == {0: [0, 1], 1: [0, 1]}  # a worker's batched reports hold every record, in order
    import torch

    assert [r.machine["torch_threads"] for r in run_local(units, 1)] == [torch.get_num_threads()] * 2


def test_a_worker_reports_its_training_records_in_batches_and_loses_none(monkeypatch):
    from lscbench.harness import executors

    clock = [0.0]
    monkeypatch.setattr(executors.time, "monotonic", lambda: clock[0])
    sent = []
    reports = executors.TrainingReports("unit", type("Events", (), {"put": staticmethod(sent.append)})())
    record = {"episode": 0, "sum_rate": 1.0, "sensing_snr_db": 2.0, "not shown": 3.0}
    for episode in range(5):  # within REPORT_EVERY_S: held back
        reports.add(dict(record, episode=episode))
    assert sent == []
    clock[0] += executors.REPORT_EVERY_S
    reports.add(dict(record, episode=5))
    reports.add(dict(record, episode=6))
    reports.flush()  # the unit's end
    assert [(unit, [r["episode"] for r in records]) for unit, records in sent] == [
        ("unit", [0, 1, 2, 3, 4, 5]), ("unit", [6])]
    assert all(set(r) == set(executors.TRAINING_FIELDS) for _, records in sent for r in records)


def test_harness_scores_agree_with_the_environment():
    """The harness's scoring of a recorded trajectory against the env, and both against the spec's physics.

    The env's per-step physics and ``score_trajectory`` call the same model functions, so comparing them checks
    only that slots and rows line up (slot t is scored with u(t), q(t) and W(t), row i with episode i). The
    physics itself is recomputed below from system-model §5–§7, written out in numpy from the scenario's fields
    in their configuration units (``spec_physics``), sharing no code with ``lscbench.model``.
    """
    from lscbench.env import BatchEnv
    from lscbench.model.channel import uav_channels
    from lscbench.model.signal import sinr

    s = Scenario.preset("default")
    eps = make_episodes(s, 3, seed=2)
    env = BatchEnv(s, eps)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(s.n_slots):
        env.step(rng.uniform(-1, 1, (3, direct_action_dim(s))))

    for i in range(3):
        u, W = env.positions[i], env.W[i]
        record, per_slot = score_trajectory(s, eps, i, u, W)
        # Slot alignment: the harness's per-slot arrays are the env's, slot for slot.
        np.testing.assert_allclose(per_slot["rate"], env.rate[i], rtol=1e-12)
        np.testing.assert_allclose(per_slot["snr"], env.snr[i], rtol=1e-12)
        assert record["sum_rate"] == pytest.approx(env.rate[i].sum(), rel=1e-12)
        assert record["sensing_snr_db"] == pytest.approx(10 * np.log10(env.snr[i].mean()), rel=1e-12)
        assert record["mission_ok"] and record["power_ok"] and record["speed_ok"]

        # The physics, from the spec: per-UAV SINR and rate, sensing SNR, power, collisions and the record.
        spec_sinr, spec_snr = spec_physics.slot_sinrs(u, W, s), spec_physics.slot_snrs(eps.target[i], W, s)
        spec_rate, spec_collisions = np.log2(1.0 + spec_sinr).sum(axis=1), spec_physics.collisions(u, eps.target[i], s)
        np.testing.assert_allclose(sinr(uav_channels(u[:-1], s), W, s.noise_uav_w), spec_sinr, rtol=1e-10)
        np.testing.assert_allclose(env.rate[i], spec_rate, rtol=1e-10)
        np.testing.assert_allclose(per_slot["rate"], spec_rate, rtol=1e-10)
        np.testing.assert_allclose(env.snr[i], spec_snr, rtol=1e-10)
        np.testing.assert_allclose(per_slot["snr"], spec_snr, rtol=1e-10)
        np.testing.assert_allclose(per_slot["power"], np.sum(np.abs(W) ** 2, axis=(1, 2)), rtol=1e-12)
        # eq. 19 scales every W to P_max
        np.testing.assert_allclose(per_slot["power"], spec_physics.watts(s.p_max), rtol=1e-12)
        assert record["sum_rate"] == pytest.approx(spec_rate.sum(), rel=1e-10)
        assert record["mean_rate"] == pytest.approx(spec_rate.mean(), rel=1e-10)
        assert record["sensing_snr_db"] == pytest.approx(10 * np.log10(spec_snr.mean()), rel=1e-10)
        assert record["min_slot_snr_db"] == pytest.approx(10 * np.log10(spec_snr.min()), rel=1e-10)
        assert record["sensing_ok"] == (spec_snr.mean() >= 10 ** (s.snr_min / 10))
        assert record["n_collisions"] == spec_collisions
        assert record["mission_ok"] == bool(np.all(np.linalg.norm(u[-1] - eps.uav_end[i], axis=-1) <= 1e-6))
        assert record["feasible"] == (record["sensing_ok"] and spec_collisions == 0)  # the rest hold, above
        # The DPC bound caps every beamformer's sum-rate in every slot (methods.md §2).
        assert np.all(per_slot["bound"] >= spec_rate)
        assert record["bf_efficiency"] == pytest.approx(spec_rate.sum() / per_slot["bound"].sum(), rel=1e-10)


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
    assert capsys.readouterr().err.startswith("error: device: cuda was asked for")
    assert not (tmp_path / "x").exists()


def test_units_are_submitted_longest_first_by_the_static_estimate():
    s, smoke = Scenario.preset("default"), PROFILES["smoke"]
    units = [Unit("random", 0, s, 2, 0, smoke), Unit("deeplsc", 0, s, 2, 0, smoke), Unit("ac2", 0, s, 2, 0, smoke),
             Unit("sca", 0, s, 2, 0, smoke, block=(0, 1)), Unit("sca", 0, s, 2, 0, smoke, block=(1, 2))]
    order = longest_first(units)
    assert sorted(u.label for u in order) == sorted(u.label for u in units)
    estimates = [estimated_seconds(u) for u in order]
    assert estimates == sorted(estimates, reverse=True)
    assert [u.label for u in order[:2]] == [units[3].label, units[4].label]  # the oracle's blocks, in plan order
    assert order.index(units[1]) < order.index(units[2])  # equal estimates keep their plan order
    assert order[-1] is units[0]
    longer = Unit("random", 0, s.replace(n_slots=2 * s.n_slots), 2, 0, smoke)
    assert estimated_seconds(longer) == pytest.approx(2 * estimated_seconds(units[0]))
