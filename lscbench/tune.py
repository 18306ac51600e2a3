"""``python -m lscbench.tune``: an Optuna study of a learning scheme's options, scored on the val split (harness §7,
methods.md §9). The eval split is never touched.

Each trial trains the scheme, with the trial's options, on ``--episodes`` train episodes (training seed
``--seed``) and scores the noise-free policy on ``--val-episodes`` val episodes every quarter of its budget: the
score is the mean feasible sum-rate over val episodes, the sum-rate counted only where every constraint holds
(D_min, missions, sensing), so a policy that buys rate by a collision or by dropping sensing scores nothing for
that episode. TPE samples; the median pruner stops trials whose intermediate score falls below the median of
earlier trials at the same point. The study lives in an SQLite file, so the same command resumes it after a kill;
``--trials`` is the study's total.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import multiprocessing
import sys
import time
from datetime import datetime, timezone
from typing import Any

import numpy as np

from lscbench.agents.config import SCHEMES, AgentConfig
from lscbench.agents.tuned import transferred_scenarios, tuned_path, write_tuned
from lscbench.cli import OneLineParser, report_error, scenario_with_overrides
from lscbench.episodes import make_episodes
from lscbench.harness.executors import sigterm_as_exit
from lscbench.harness.results import git_commit
from lscbench.model.scenario import ConfigError, Scenario

CHECKPOINTS = 4  # val evaluations per trial, the last at the end of its budget
# deeplsc-tuned is evaluated under the straight-flight rule, so only schemes that keep it can be tuned for it.
TUNABLE = tuple(name for name, config in SCHEMES.items()
                if config.algorithm in ("ddpg", "ac2") and config.straight_rule)


def suggest_config(trial, base: AgentConfig) -> AgentConfig:
    """The trial's configuration: ``base`` with the formulation options of the environment, the algorithm's
    options and the learning rates drawn by ``trial``.

    Augmentation is held off: its Λ(ω) copies multiply an update's cost by up to M! (24 at M = 4), which this
    study's budget cannot pay for every trial; ``deeplsc-w`` and ``deeplsc`` differ by it in the paper.
    """
    options: dict[str, Any] = {
        "action_space": trial.suggest_categorical("action_space", ["direct", "span"]),
        "sensing_attribution": trial.suggest_categorical("sensing_attribution", ["episode", "slot"]),
        "time_feature": trial.suggest_categorical("time_feature", [False, True]),
        "reward_scale": trial.suggest_float("reward_scale", 1e-3, 1.0, log=True),
        "lr_actor": trial.suggest_float("lr_actor", 1e-5, 3e-3, log=True),
        "lr_critic": trial.suggest_float("lr_critic", 1e-4, 3e-3, log=True),
        "hidden": trial.suggest_categorical("hidden", [64, 128, 256]),
        "augment": False,
    }
    if base.algorithm == "ddpg":
        chi = trial.suggest_float("chi", 1e-4, 5e-2, log=True)
        options.update(
            # γ < 1 trades the heading's long-run value for an easier, nearly per-slot critic (beams are bandits).
            gamma=trial.suggest_categorical("gamma", [0.0, 0.5, 0.9, 0.99, 1.0]),
            critic_history=trial.suggest_categorical("critic_history", ["policy", "stored", "none"]),
            noise_var_init=trial.suggest_float("noise_var_init", 1e-3, 0.9, log=True),
            noise_relative=trial.suggest_categorical("noise_relative", [False, True]),
            noise_decay_rate=trial.suggest_categorical("noise_decay_rate", [0.99, 0.995, 0.999]),
            updates_per_episode=trial.suggest_categorical("updates_per_episode", [1, 2, 4, 8, 16]),
            batch_episodes=trial.suggest_categorical("batch_episodes", [16, 32, 64]),
            chi_actor=chi,
            chi_critic=chi,
        )
    return dataclasses.replace(base, **options)


class RecordedTrial:
    """Answers ``suggest_config`` with a finished trial's values, and with ``base``'s own for an option the trial's
    study did not search (a study made before the option joined the space ran with the default)."""

    def __init__(self, params: dict[str, Any], base: AgentConfig) -> None:
        self.params, self.base = params, base

    def _value(self, name: str, *args, **kwargs) -> Any:
        return self.params[name] if name in self.params else getattr(self.base, name)

    suggest_float = suggest_categorical = _value


SCORE = "feasible"
"""The name of what a trial scores, part of the study's name: a study scored before the mean feasible sum-rate
(harness §7), on sum_rate · [sensing met], stays in its file under its own name and is never resumed."""


def val_score(records: list[dict[str, Any]]) -> float:
    """Mean over episodes of the feasible sum-rate (harness §1: sum_rate where every constraint holds, else 0),
    bps/Hz: a trial whose UAVs collide or miss a mission earns nothing on that episode."""
    return float(np.mean([r["feasible_sum_rate"] for r in records]))


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="python -m lscbench.tune", description=__doc__.splitlines()[0])
    parser.add_argument("--scheme", default="deeplsc", help=f"learning scheme to tune: {', '.join(TUNABLE)}")
    parser.add_argument("--scenario", default="default", help="preset name (default, paper) or a .toml file")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a field")
    parser.add_argument("--trials", type=int, required=True, help="trials in the study, earlier ones included (>= 1)")
    parser.add_argument("--episodes", type=int, required=True, help="train episodes per trial (>= 4)")
    parser.add_argument("--val-episodes", type=int, default=16, help="val episodes each score averages (>= 1)")
    parser.add_argument("--timeout", type=float, default=None, help="stop starting trials after S seconds (> 0)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes sharing the study (>= 1)")
    parser.add_argument("--seed", type=int, default=0, help="training seed, episode seed and sampler seed (>= 0)")
    parser.add_argument("--study", required=True, metavar="FILE.sqlite", help="the study's SQLite file (resumable)")
    parser.add_argument("--write", action="store_true",
                        help="write the best configuration to lscbench/agents/tuned/<scenario>.toml")
    return parser


@dataclasses.dataclass(frozen=True)
class StudyPlan:
    """A validated tuning command."""

    scheme: str
    scenario: Scenario
    scenario_name: str
    episodes: int
    val_episodes: int
    trials: int
    timeout: float | None
    jobs: int
    seed: int
    storage: str
    study_name: str


def plan_study(args: argparse.Namespace) -> StudyPlan:
    """Validate every input before any work (harness §4)."""
    if args.scheme not in TUNABLE:
        raise ConfigError(f"--scheme: must be one of {', '.join(TUNABLE)}, got {args.scheme!r}")
    scenario = scenario_with_overrides(args.scenario, args.set)
    for name, value, low in (("trials", args.trials, 1), ("episodes", args.episodes, CHECKPOINTS),
                             ("val-episodes", args.val_episodes, 1), ("jobs", args.jobs, 1), ("seed", args.seed, 0)):
        if value < low:
            raise ConfigError(f"--{name}: must be an integer >= {low}, got {value}")
    if args.timeout is not None and not args.timeout > 0:
        raise ConfigError(f"--timeout: must be a number of seconds > 0, got {args.timeout}")
    if not args.study.endswith((".sqlite", ".db")):
        raise ConfigError(f"--study: must be an SQLite file ending in .sqlite or .db, got {args.study!r}")
    stem = args.scenario.rsplit("/", 1)[-1].removesuffix(".toml")
    name = stem if not args.set else f"{stem}-{scenario.content_hash()[:8]}"
    study_name = (f"{args.scheme}-{scenario.content_hash()}-e{args.episodes}-v{args.val_episodes}-s{args.seed}"
                  f"-{SCORE}")
    return StudyPlan(args.scheme, scenario, name, args.episodes, args.val_episodes, args.trials, args.timeout,
                     args.jobs, args.seed, f"sqlite:///{args.study}", study_name)


def open_study(plan: StudyPlan, worker: int = 0):
    """The study in ``plan.storage``, created on first use; trials of a killed worker fail after its heartbeat
    stops and are retried once. The sampler's seed is ``plan.seed`` for the first worker of a new study, and is
    drawn from (seed, trials already in the study, worker) otherwise: with ``plan.seed`` alone, a resumed study
    or a second worker would sample the first worker's trials again."""
    import warnings

    import optuna

    with warnings.catch_warnings():  # the heartbeat is marked experimental; it is what makes a kill resumable
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        storage = optuna.storages.RDBStorage(
            plan.storage, heartbeat_interval=30, grace_period=90,
            heartbeat_stale_trial_callback=optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=1))
    study = optuna.create_study(
        study_name=plan.study_name, storage=storage, direction="maximize", load_if_exists=True,
        sampler=optuna.samplers.TPESampler(seed=plan.seed, n_startup_trials=8),
        pruner=optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=1))
    if study.trials or worker:
        key = np.random.SeedSequence((plan.seed, len(study.trials), worker)).generate_state(1)[0]
        study.sampler = optuna.samplers.TPESampler(seed=int(key), n_startup_trials=8)
    if "commit" not in study.user_attrs:  # the code its trials run, for the provenance of --write
        study.set_user_attr("commit", git_commit() or "unknown")
    return study


def objective(plan: StudyPlan):
    """The function a trial evaluates: train, scoring on val at each checkpoint, and report for pruning."""
    import optuna
    import torch

    from lscbench.agents import train_agent

    torch.set_num_threads(1)
    train = make_episodes(plan.scenario, plan.episodes, seed=plan.seed, split="train")
    val = make_episodes(plan.scenario, plan.val_episodes, seed=plan.seed, split="val")
    every = plan.episodes // CHECKPOINTS

    def run(trial) -> float:
        config = suggest_config(trial, SCHEMES[plan.scheme])
        started, scores = time.perf_counter(), {}

        def checkpoint(agent, finished: int) -> None:
            records = agent.evaluate(val)
            scores[finished] = val_score(records)
            trial.set_user_attr(f"sensing_ok_share@{finished}", float(np.mean([r["sensing_ok"] for r in records])))
            trial.set_user_attr(f"sum_rate@{finished}", float(np.mean([r["sum_rate"] for r in records])))
            trial.set_user_attr(f"feasible_share@{finished}", float(np.mean([r["feasible"] for r in records])))
            trial.report(scores[finished], finished)
            if finished < plan.episodes and trial.should_prune():
                trial.set_user_attr("wall_s", time.perf_counter() - started)
                raise optuna.TrialPruned()

        agent, _ = train_agent(plan.scenario, config, train, plan.seed, checkpoint_every=every,
                               on_checkpoint=checkpoint)
        if plan.episodes not in scores:  # the budget is not a multiple of the checkpoint interval
            checkpoint(agent, plan.episodes)
        trial.set_user_attr("wall_s", time.perf_counter() - started)
        return scores[plan.episodes]

    return run


def work(plan: StudyPlan, deadline: float | None, worker: int = 0) -> None:
    """One worker (numbered from 0): run trials until the study holds ``plan.trials`` finished ones or the
    deadline passes."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = open_study(plan, worker)
    stop = optuna.study.MaxTrialsCallback(
        plan.trials, states=(optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED))
    timeout = None if deadline is None else max(deadline - time.time(), 0.0)
    remaining = plan.trials - len(finished(study))
    if remaining > 0 and timeout != 0.0:  # the callback then stops the workers together at the study's total
        # A trial that raises is recorded as failed and the study goes on (harness §4).
        study.optimize(objective(plan), n_trials=remaining, timeout=timeout, callbacks=[stop, report],
                       catch=(Exception,))


def run_workers(target, arguments: list[tuple]) -> None:
    """Run ``target(*args)`` in one spawned process per entry of ``arguments`` and wait for all of them.

    A SIGTERM to this process (``kill PID``), or Ctrl-C, stops the workers too: by default it ends the parent
    alone, and the workers went on writing the study until killed one by one.
    """
    context = multiprocessing.get_context("spawn")
    workers = [context.Process(target=target, args=args) for args in arguments]
    with sigterm_as_exit():
        try:
            for w in workers:
                w.start()
            for w in workers:
                w.join()
        finally:
            for w in workers:
                if w.is_alive():
                    w.terminate()
                    w.join()


def report(study, trial) -> None:
    """One line per finished trial (a pruned trial shows its last intermediate score)."""
    best = f"{study.best_value:.2f}" if complete(study) else "-"
    value = "failed" if trial.value is None else f"{trial.value:.2f}"
    print(f"trial {trial.number}: {trial.state.name.lower()} {value} (best {best}, "
          f"{trial.user_attrs.get('wall_s', float('nan')):.0f} s)", flush=True)


def finished(study) -> list:
    """The trials that count towards ``--trials``: completed and pruned ones."""
    import optuna

    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return [t for t in study.trials if t.state in states]


def complete(study) -> list:
    import optuna

    return [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        plan = plan_study(args)
    except ConfigError as exc:
        return report_error(exc)
    if importlib.util.find_spec("optuna") is None or importlib.util.find_spec("tomli_w") is None:
        print("error: tuning needs the optional extra 'tune' (optuna, tomli-w); pip install 'lscbench[tune]'",
              file=sys.stderr)
        return 2
    started = time.time()
    deadline = None if plan.timeout is None else started + plan.timeout
    if plan.jobs == 1:
        work(plan, deadline)
    else:
        run_workers(work, [(plan, deadline, k) for k in range(plan.jobs)])
    study = open_study(plan)
    done, full = finished(study), complete(study)
    print(f"study {plan.study_name}: {len(full)} complete, {len(done) - len(full)} pruned, "
          f"{time.time() - started:.0f} s in this call")
    if not full:
        if args.write:
            print("error: --write: no trial of the study has completed; nothing to write", file=sys.stderr)
            return 1
        return 0
    best = study.best_trial
    print(f"best: trial {best.number}, val score {best.value:.2f} bps/Hz, {best.params}")
    if args.write:
        config = suggest_config(RecordedTrial(best.params, SCHEMES[plan.scheme]), SCHEMES[plan.scheme])
        wall = sum(t.user_attrs.get("wall_s", 0.0) for t in done)
        provenance = {
            "scheme": plan.scheme, "scenario": plan.scenario_name, "scenario_hash": plan.scenario.content_hash(),
            "study": plan.study_name, "trials_complete": len(full), "trials_pruned": len(done) - len(full),
            "episodes_per_trial": plan.episodes, "val_episodes": plan.val_episodes, "val_score": best.value,
            "val_score_is": "mean feasible sum-rate",
            "best_trial": best.number, "searched": sorted(best.params), "seed": plan.seed,
            "trials_wall_s": round(wall, 1),
            "commit": study.user_attrs["commit"], "written": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        }
        path = tuned_path(plan.scenario_name)
        reused = transferred_scenarios(path)  # the grid's points keep reusing the file's configuration
        if reused:
            provenance["transfer_to"] = reused
        path = write_tuned(path, config, provenance)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
