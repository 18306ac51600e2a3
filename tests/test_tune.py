"""``python -m lscbench.tune`` and ``deeplsc-tuned`` (harness §7, methods.md §9): bad input, a resumable study
scored on the val split only, the written file and its provenance, and the refusal without a tuned file."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import optuna
import pytest

import lscbench
from lscbench import Scenario, compare, methods, tune
from lscbench.agents import SCHEMES
from lscbench.agents import tuned as tuned_files
from lscbench.agents.tuned import load_tuned, write_tuned
from lscbench.cli import parse_overrides, scenario_with_overrides
from lscbench.encoding import direct_action_dim, span_action_dim, state_dim
from lscbench.methods.base import FitContext
from lscbench.model.scenario import ConfigError

SMALL = ["--set", "n_uavs=2", "--set", "n_slots=20", "--set", "uav_speed=20"]


@pytest.mark.parametrize("change, message", [
    ({"--scheme": "apg"}, "error: --scheme: must be one of deeplsc,"),
    ({"--trials": "0"}, "error: --trials: must be an integer >= 1, got 0"),
    ({"--episodes": "2"}, "error: --episodes: must be an integer >= 4, got 2"),
    ({"--timeout": "-1"}, "error: --timeout: must be a number of seconds > 0"),
    ({"--study": "study.txt"}, "error: --study: must be an SQLite file ending in .sqlite or .db"),
    ({"--set": "n_uavs=0"}, "error: n_uavs: must be"),
])
def test_bad_input_is_one_line(tmp_path, capsys, change, message):
    options = {"--trials": "2", "--episodes": "8", "--study": str(tmp_path / "s.sqlite"), **change}
    assert tune.main([item for pair in options.items() for item in pair]) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1
    assert not (tmp_path / "s.sqlite").exists()


def test_a_study_resumes_scores_on_val_only_and_writes_its_best(tmp_path, monkeypatch, capsys):
    splits = []
    real = tune.make_episodes

    def spy(scenario, n, seed=0, split="eval", **kwargs):
        splits.append(split)
        return real(scenario, n, seed=seed, split=split, **kwargs)

    monkeypatch.setattr(tune, "make_episodes", spy)
    monkeypatch.setattr(tune, "tuned_path", lambda name: tmp_path / "tuned" / f"{name}.toml")
    study = tmp_path / "s.sqlite"
    argv = ["--trials", "2", "--episodes", "4", "--val-episodes", "2", "--study", str(study), *SMALL]
    assert tune.main(argv) == 0
    assert set(splits) == {"train", "val"}  # the eval split is never drawn
    assert tune.main(argv + ["--write"]) == 0  # the study already holds 2 trials: none is run again
    plan = tune.plan_study(tune.build_parser().parse_args(argv))
    trials = optuna.load_study(study_name=plan.study_name, storage=plan.storage).trials
    assert len(trials) == 2 and all(len(t.intermediate_values) == 4 for t in trials if t.state.name == "COMPLETE")
    out = capsys.readouterr().out
    assert "wrote" in out
    config, provenance = load_tuned(plan.scenario, tmp_path / "tuned")
    best = max((t for t in trials if t.state.name == "COMPLETE"), key=lambda t: t.value)
    assert config == tune.suggest_config(optuna.trial.FixedTrial(best.params), SCHEMES["deeplsc"])
    assert provenance["val_score"] == best.value and provenance["episodes_per_trial"] == 4
    assert provenance["scenario_hash"] == plan.scenario.content_hash() and provenance["seed"] == 0
    # A rewrite keeps the scenarios the file is reused on (the grid's), which no study sets.
    elsewhere = plan.scenario.replace(n_slots=plan.scenario.n_slots + 1)
    written = tmp_path / "tuned" / f"{plan.scenario_name}.toml"
    written.write_text(written.read_text().replace("[provenance]\n",
                                                   f"[provenance]\ntransfer_to = [\"{elsewhere.content_hash()}\"]\n"))
    assert tune.main(argv + ["--write"]) == 0
    assert load_tuned(elsewhere, tmp_path / "tuned") == (config, dict(load_tuned(plan.scenario, tmp_path / "tuned")[1],
                                                                      transferred_to=elsewhere.content_hash()))
    assert tune.main(argv[:1] + ["3"] + argv[2:]) == 0  # a larger --trials adds trials to the same study
    trials = optuna.load_study(study_name=plan.study_name, storage=plan.storage).trials
    assert len(trials) == 3
    assert trials[2].params not in (trials[0].params, trials[1].params)  # resumed, it samples anew


def spawned_children(pid: int) -> list[int]:
    """The multiprocessing workers that process ``pid`` spawned and that are still running (Linux's /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            command = (stat.parent / "cmdline").read_bytes()
        except OSError:  # gone meanwhile
            continue
        if int(fields[1]) == pid and fields[0] != "Z" and b"spawn_main" in command:
            found.append(int(stat.parent.name))
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the process table from /proc")
def test_a_sigterm_to_tune_stops_its_workers():
    """``tune --jobs N`` runs its workers through ``run_workers``: a plain ``kill PID`` of the parent used to leave
    them running."""
    script = "import time; from lscbench.tune import run_workers; run_workers(time.sleep, [(300,), (300,)])"
    parent, workers = subprocess.Popen([sys.executable, "-c", script]), []
    try:
        deadline = time.monotonic() + 120
        while len(workers) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
            workers = spawned_children(parent.pid)
        assert len(workers) == 2
        parent.send_signal(signal.SIGTERM)
        assert parent.wait(timeout=60) == 128 + signal.SIGTERM
        assert not [pid for pid in workers if Path(f"/proc/{pid}").exists()]
    finally:
        parent.kill()
        for pid in workers:  # left behind, they would sleep on beside the test run
            if Path(f"/proc/{pid}").exists():
                os.kill(pid, signal.SIGKILL)


def test_a_trial_scores_the_feasible_sum_rate_so_a_collision_earns_nothing():
    """harness §7: the score is the mean feasible sum-rate on val. Under a requirement every beam meets, an
    untrained agent's UAVs collide in some val episodes; those count 0, where the older score (rate where sensing
    is met) paid them."""
    from lscbench.agents import Agent

    s = Scenario.preset("default").replace(snr_min=-60.0)
    records = Agent(s, SCHEMES["deeplsc"], 0).evaluate(lscbench.make_episodes(s, 8, seed=0, split="val"))
    paid_before = [r for r in records if r["sensing_ok"] and not r["feasible"]]
    assert paid_before  # the case the score must not pay
    assert tune.val_score(records) == pytest.approx(sum(r["sum_rate"] for r in records if r["feasible"]) / 8)
    assert tune.val_score(records) < sum(r["sum_rate"] * r["sensing_ok"] for r in records) / 8


def test_deeplsc_tuned_without_a_file_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "x"
    assert compare.main(["--methods", "deeplsc-tuned", "--set", "n_uavs=6", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "lscbench/agents/tuned" in err and "python -m lscbench.tune" in err
    assert not out.exists()
    with pytest.raises(ConfigError, match="^deeplsc-tuned: no tuned configuration"):
        load_tuned(Scenario.preset("default").replace(n_uavs=6))


def test_a_retuned_file_makes_a_new_unit_so_resume_trains_deeplsc_tuned_again(tmp_path, monkeypatch):
    """A unit's key holds the tuned configuration it trained with (``Method.settings``): ``--resume`` keeps a
    ``deeplsc-tuned`` unit while its tuned file is unchanged and trains it again once the file is rewritten, and
    keeps the units of the methods that read no such file."""
    directory = tmp_path / "tuned"
    monkeypatch.setattr(tuned_files, "TUNED_DIR", directory)
    tiny = ["--set", "n_uavs=2", "--set", "n_slots=8", "--set", "uav_speed=50"]  # 8 slots: trains in seconds
    scenario = scenario_with_overrides("default", tiny[1::2])
    config = dataclasses.replace(SCHEMES["deeplsc"], hidden=16)
    write_tuned(directory / "small.toml", config, {"scenario_hash": scenario.content_hash()})
    out = tmp_path / "r"
    args = ["--methods", "random,deeplsc-tuned", "--profile", "smoke", "--episodes", "1", "--jobs", "1",
            "--out", str(out), *tiny]
    assert compare.main(args) == 0
    assert compare.main([*args, "--resume"]) == 0
    assert len(json.loads((out / "meta.json").read_text())["resumed_units"]) == 2
    write_tuned(directory / "small.toml", dataclasses.replace(config, lr_actor=2 * config.lr_actor),
                {"scenario_hash": scenario.content_hash()})
    assert compare.main([*args, "--resume"]) == 0
    resumed = json.loads((out / "meta.json").read_text())["resumed_units"]
    assert [key.split("-run")[0] for key in resumed] == ["random"]
    trained = sorted((out / "units").glob("deeplsc-tuned-*"))
    assert len(trained) == 2  # the first unit is left beside the new one, under its own key
    rates = {json.loads((unit / "unit.json").read_text())["unit"]["settings"]["tuned_agent"]["lr_actor"]
             for unit in trained}
    assert rates == {config.lr_actor, 2 * config.lr_actor}


@pytest.mark.parametrize("override", ["n_uavs=2", "n_uavs=3", "n_uavs=5", "n_slots=50", "n_slots=60", "n_slots=70"])
def test_the_grid_reuses_the_default_tuned_configuration_and_says_so(override):
    base = Scenario.preset("default")
    tuned, provenance = load_tuned(base)
    moved_scenario = base.replace(**parse_overrides([override]))
    moved, transferred = load_tuned(moved_scenario)
    assert moved == tuned and "transferred_to" not in provenance
    assert transferred["transferred_to"] == moved_scenario.content_hash()
    assert transferred["scenario_hash"] == base.content_hash()


def test_a_trial_of_an_older_space_is_rebuilt_with_the_defaults_it_ran_with():
    base = SCHEMES["deeplsc"]
    params = {"chi": 0.01, "action_space": "span", "sensing_attribution": "slot", "time_feature": True,
              "reward_scale": 0.02, "lr_actor": 1e-5, "lr_critic": 2e-4, "critic_history": "stored",
              "noise_var_init": 0.006, "noise_relative": False, "noise_decay_rate": 0.999, "updates_per_episode": 1,
              "batch_episodes": 32}  # no gamma, no hidden: the first committed study did not search them
    config = tune.suggest_config(tune.RecordedTrial(params, base), base)
    assert config.gamma == base.gamma and config.hidden == base.hidden and not config.augment
    assert (config.chi_actor, config.chi_critic, config.action_space) == (0.01, 0.01, "span")


def test_the_committed_default_file_is_the_one_deeplsc_tuned_trains_with():
    # The committed file, read here as TOML, not through load_tuned (which is what the method calls).
    data = tomllib.loads((Path(lscbench.__file__).parent / "agents" / "tuned" / "default.toml").read_text())
    fields, provenance = data["agent"], data["provenance"]
    s = Scenario.preset("default")
    assert provenance["scenario_hash"] == s.content_hash() and provenance["episodes_per_trial"] == 300
    assert provenance["trials_complete"] + provenance["trials_pruned"] >= 40  # a real search, not three trials
    assert fields["straight_rule"]
    assert fields["algorithm"] == "ddpg"  # what the checks below read: a DDPG agent's critic and replay
    method = methods.get("deeplsc-tuned")
    method.check(s)  # a committed file: not refused
    records = method.fit(s, FitContext(run=0, training_seed=0, training_episodes=2, fit_episodes=1))
    agent = method.agent
    assert len(records) == 2
    # The agent that was trained holds exactly the file's fields: none ignored, none taken from a default.
    trained_with = dataclasses.asdict(agent.config)
    assert trained_with.keys() == fields.keys()
    assert {name: (value, fields[name]) for name, value in trained_with.items() if value != fields[name]} == {}
    assert method.fitted_parameters() == {"tuned": provenance}
    # ... and was built and trained with them (read from the networks, optimisers, replay and records).
    assert agent.actor.gru.hidden_size == agent.critic.gru.hidden_size == fields["hidden"]
    assert agent.actor_optimiser.param_groups[0]["lr"] == fields["lr_actor"]
    assert agent.critic_optimiser.param_groups[0]["lr"] == fields["lr_critic"]
    assert agent.replay.capacity == fields["buffer_episodes"]
    observed = state_dim(s, fields["observe_mission"], fields["time_feature"])
    acted = span_action_dim(s) if fields["action_space"] == "span" else direct_action_dim(s)
    assert (agent.actor.gru.input_size, agent.actor.head.out_features) == (observed, acted)
    steps = {int(state["step"]) for state in agent.critic_optimiser.state.values()}
    assert steps == {fields["updates_per_episode"] * len(records)}
    assert [r["noise_var"] for r in records] == pytest.approx(
        [fields["noise_var_init"] * fields["noise_decay_rate"] ** k for k in range(len(records))], rel=1e-12)
    assert all(r["augment_copies"] == 0 for r in records) == (not fields["augment"])
    assert all(r["mission_ok"] for r in records)  # the straight-flight rule flew the noisy training episodes home
