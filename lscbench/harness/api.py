"""The Python API under the commands (harness §1–§4): ``lscbench.run`` plans a comparison, runs its units,
reads them back and computes the statistics; ``python -m lscbench.compare`` is a thin shell over it.

Every argument is checked before any work starts; a bad one raises ``ConfigError`` with harness §4's one-line
message naming the argument, and nothing is written.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.util
import itertools
import os
import sys
import tempfile
import textwrap
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from lscbench import methods
from lscbench.harness.evaluate import Unit, UnitResult
from lscbench.harness.executors import (Progress, longest_first, ray_session, run_local, run_ray,
                                        sigterm_as_exit)
from lscbench.harness.results import (
    TABLES,
    check_identical_episodes,
    finished,
    git_commit,
    machine,
    package_versions,
    read_unit,
    remove_partial_units,
    write_csv,
    write_json,
    write_parquet,
    write_text,
    write_unit,
)
from lscbench.harness.stats import (
    HEADLINE,
    MOVING_WINDOW,
    Bootstrap,
    probability_of_improvement,
    summary_table,
    terminal_table,
    to_markdown,
)
from lscbench.model.scenario import ConfigError, Scenario
from lscbench.model.units import db_to_linear, linear_to_db
from lscbench.profiles import get_profile

DEFAULT_METHODS = ("deeplsc", "sca", "ac2")  # harness §1
EXECUTORS = ("local", "ray")  # harness §3
SCORING_NOTE = ("Scores are feasible sum-rates (harness §1): an episode's sum_rate (bps/Hz over its slots) where it "
                "meets every constraint (mission, sensing, D_min, power, speed), 0 where it breaks one; 'raw' is the "
                "mean sum_rate whatever it broke.")


@dataclass(frozen=True)
class Results:
    """A finished comparison: the tables of harness §1 as DataFrames, and what ``meta.json`` holds.

    episodes: one row per method × run × eval episode; slots: one per slot of those; curves: one per training
    record of the learning methods; summary: one row per method (and sweep point), sorted by mean feasible
    sum-rate. Every row carries its scenario's fields as columns.
    """

    episodes: pd.DataFrame
    slots: pd.DataFrame
    curves: pd.DataFrame
    summary: pd.DataFrame
    meta: dict
    notes: str
    """What is printed under the table: how scores are counted, the bootstrap, the --vs lines, the wall time."""
    swept: list[str]
    """The scenario columns that tell the sweep points apart (empty without sweeps)."""
    out: Path | None
    """The results directory, or None where ``run`` was given none."""

    @property
    def errors(self) -> list[dict]:
        """The failed units, each with its traceback (harness §3)."""
        return self.meta["errors"]

    def table(self) -> str:
        """The summary as the command prints it, with its notes."""
        return terminal_table(self.summary, self.swept) + self.notes

    def __repr__(self) -> str:
        where = f" in {self.out}" if self.out is not None else ""
        return f"Results({len(self.episodes)} episode rows{where})\n{self.table()}"


@dataclass(frozen=True)
class Comparison:
    """A validated comparison: the scenarios (one per sweep point), the units, and what to report."""

    base: Scenario
    """The scenario before the sweeps are applied."""
    sweeps: dict[str, list]
    scenarios: list[Scenario]
    units: list[Unit]
    profile: dict
    swept: list[str]
    versus: list[tuple[str, str]]
    episodes: int
    seed: int
    simulated_episodes: int | None
    """Every learner's budget of simulated episodes, or None for each one's own."""


def run(
    methods: str | Sequence[str] = DEFAULT_METHODS,
    scenario: str | Path | Scenario = "default",
    overrides: Mapping[str, Any] | None = None,
    sweeps: Mapping[str, Sequence[Any]] | None = None,
    profile: str = "quick",
    episodes: int = 16,
    runs: int | None = None,
    simulated_episodes: int | None = None,
    seed: int = 0,
    jobs: int | None = None,
    executor: str = "local",
    ray_address: str | None = None,
    device: str = "cpu",
    out: str | Path | None = None,
    resume: bool = False,
    versus: Iterable[tuple[str, str]] = (),
    save_agents: bool = False,
    progress: bool = True,
    command: list[str] | None = None,
) -> Results:
    """Score ``methods`` on identical seeded eval episodes (harness §1) and return the results.

    methods: names (``"a,b"``, a list, or ``"all"``); scenario: a preset name, a TOML path or a ``Scenario``;
    overrides: field → value applied to it; sweeps: field → values, run as the cross product (the first varying
    slowest); profile: ``smoke``, ``quick`` or ``paper``; episodes: eval episodes (≥ 1) under base ``seed`` (≥ 0);
    runs: per learning method (None: the profile's); simulated_episodes: every learner's budget of simulated
    episodes over the profile's train episodes (None: each learner's own); jobs: local worker processes (None: the
    CPUs); executor: ``local`` or ``ray`` (at ``ray_address``, or a local instance); device: torch device of the
    learners.
    out: where the results directory is written (None: nowhere; the units go to a temporary folder); resume: keep
    the units already finished in ``out``. versus: pairs (A, B) whose P(A > B) in feasible sum-rate is reported.
    save_agents: write each trained agent under ``out/agents``. progress: show progress bars on stderr.
    command: the command line recorded in meta.json (the commands pass theirs).

    Raises ``ConfigError`` on a bad argument, before any work. A unit that fails is recorded in
    ``Results.errors`` and the others go on.
    """
    started = datetime.now(timezone.utc)
    if resume and out is None:
        raise ConfigError("resume: give the results directory to resume as out")
    if save_agents and out is None:
        raise ConfigError("save_agents: give a results directory (out) to save the agents in")
    jobs = (os.cpu_count() or 1) if jobs is None else jobs
    with contextlib.ExitStack() as stack:
        folder = Path(out) if out is not None else Path(stack.enter_context(
            tempfile.TemporaryDirectory(prefix="lscbench-run-"))) / "results"
        comparison = plan_comparison(methods, scenario, overrides, sweeps, profile, episodes, runs,
                                     simulated_episodes, seed, jobs, executor, ray_address, device, versus,
                                     folder / "agents" if save_agents else None)
        units = comparison.units
        todo = longest_first([u for u in units if not (resume and finished(folder, u))])
        if executor == "ray" and todo:
            stack.enter_context(ray_session(ray_address))
        if resume:
            remove_partial_units(folder)
            if progress:
                print(f"resume: {len(units) - len(todo)} of {len(units)} units already finished in {folder}",
                      file=sys.stderr)
        execute(todo, comparison, folder, executor, jobs, progress)
        results = collect(comparison, folder, todo, started, jobs, executor, command)
        if out is not None:
            write_results(results, folder)
        return dataclasses.replace(results, out=Path(out) if out is not None else None)


def plan_comparison(names, scenario, overrides, sweeps, profile, episodes, runs, simulated_episodes, seed, jobs,
                    executor, ray_address, device, versus, agents_dir: Path | None) -> Comparison:
    """Validate every argument of ``run`` before any work starts (harness §4); the units to run."""
    names = methods.parse_method_list(names if isinstance(names, str) else ",".join(names))
    base = scenario if isinstance(scenario, Scenario) else Scenario.from_name_or_path(str(scenario))
    base = base.replace(**dict(overrides or {}))
    sweeps = {name: list(values) for name, values in (sweeps or {}).items()}
    for field in sweeps:
        if field in (overrides or {}):
            raise ConfigError(f"sweeps: {field} is also given in overrides; give it in one place")
    scenarios = sweep_scenarios(base, sweeps)
    budget = get_profile(profile)
    checked = (("episodes", episodes, 1), ("runs", runs, 1), ("simulated_episodes", simulated_episodes, 1),
               ("seed", seed, 0), ("jobs", jobs, 1))
    for name, value, low in checked:
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low):
            raise ConfigError(f"{name}: must be an integer >= {low}, got {value!r}")
    check_device(device)
    if executor not in EXECUTORS:
        raise ConfigError(f"executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if executor == "ray" and importlib.util.find_spec("ray") is None:
        raise ConfigError("executor: ray is not installed; pip install 'lscbench[cluster]'")
    if ray_address is not None and executor != "ray":
        raise ConfigError("ray_address: only with executor ray")
    for point in scenarios:
        for name in names:
            methods.get(name).check(point)
    pairs = [check_pair(pair, names) for pair in versus]
    runs = runs or budget.runs
    units = [
        Unit(name, run, point, episodes, seed, budget, device, None if agents_dir is None else str(agents_dir), block,
             simulated_episodes if methods.get(name).learning else None)
        for point in scenarios
        for name in names
        for run in range(runs if methods.get(name).learning else 1)  # runs differ only in training seeds
        for block in episode_blocks(methods.get(name).episodes_per_unit, episodes)
    ]
    columns = [point.columns() for point in scenarios]
    swept = [name for name in columns[0] if len({c[name] for c in columns}) > 1]
    return Comparison(base, sweeps, scenarios, units, dict(dataclasses.asdict(budget), runs=runs), swept, pairs,
                      episodes, seed, simulated_episodes)


def sweep_scenarios(base: Scenario, sweeps: Mapping[str, Sequence[Any]]) -> list[Scenario]:
    """The cross product of the swept values applied to ``base``, the first sweep varying slowest."""
    names = list(sweeps)
    scenarios, seen = [], {}
    for combo in itertools.product(*sweeps.values()):
        point = dict(zip(names, combo))
        scenario = base.replace(**point)
        digest = scenario.content_hash()
        if digest in seen:  # e.g. 40 and 40.0: one scenario, which would run twice
            raise ConfigError(f"sweeps: {point} and {seen[digest]} are the same scenario")
        seen[digest] = point
        scenarios.append(scenario)
    return scenarios


def check_device(device: str) -> None:
    """Refuse a torch device that is not cpu, cuda or cuda:N with N below the number of CUDA devices torch sees,
    and CUDA where torch sees none."""
    index = device.removeprefix("cuda:")
    if device not in ("cpu", "cuda") and not (device.startswith("cuda:") and index.isdigit()):
        raise ConfigError(f"device: must be cpu, cuda or cuda:N (N an integer >= 0), got {device!r}")
    if device != "cpu":
        import torch  # only when a device other than the CPU is asked for

        if not torch.cuda.is_available():
            raise ConfigError(f"device: {device} was asked for, but torch sees no CUDA device here; use cpu")
        count = torch.cuda.device_count()
        if device != "cuda" and int(index) >= count:
            raise ConfigError(f"device: must be cpu, cuda or cuda:0 … cuda:{count - 1} here, got {device!r}")


def check_pair(pair: Sequence[str], names: list[str]) -> tuple[str, str]:
    """A ``versus`` pair: two different methods among those compared."""
    pair = [str(part).strip() for part in pair]
    if len(pair) != 2 or pair[0] == pair[1]:
        raise ConfigError(f"versus: expected two different methods A,B, got {','.join(pair)!r}")
    for name in pair:
        if name not in names:
            raise ConfigError(f"versus: {name!r} is not among the compared methods ({', '.join(names)})")
    return pair[0], pair[1]


def episode_blocks(size: int | None, n_episodes: int) -> list[tuple[int, int] | None]:
    """The eval-episode blocks of one (scenario, method, run): [None] (one unit) unless the method splits its
    episodes into units of ``size`` (harness §3). Blocks depend on the episode count alone, not on the jobs, so
    that a resumed run finds the units of an uninterrupted one."""
    if size is None or size >= n_episodes:
        return [None]
    return [(first, min(first + size, n_episodes)) for first in range(0, n_episodes, size)]


def training_display(bar: tqdm) -> Callable[[Unit, list[dict]], None]:
    """A training callback that advances ``bar`` by the records it is given and shows the last one's episode and
    the moving averages of sum_rate and of the (linear) average SNR, in dB, of the unit that reported last."""
    windows: dict[str, tuple[deque, deque]] = {}

    def on_training(unit: Unit, records: list[dict]) -> None:
        rates, snrs = windows.setdefault(unit.label, (deque(maxlen=MOVING_WINDOW), deque(maxlen=MOVING_WINDOW)))
        rates.extend(record["sum_rate"] for record in records)
        snrs.extend(db_to_linear(record["sensing_snr_db"]) for record in records)
        bar.set_postfix_str(
            f"{unit.method}/run{unit.run} ep {records[-1]['episode'] + 1} sum_rate(ma) {np.mean(rates):.1f} "
            f"snr(ma) {linear_to_db(np.mean(snrs)):.2f} dB",
            refresh=False,
        )
        bar.update(len(records))

    return on_training


def execute(todo: list[Unit], comparison: Comparison, out: Path, executor: str, jobs: int, progress: bool) -> None:
    """Run ``todo`` on ``executor``, writing each unit's results under ``out`` as soon as it finishes."""
    budget = comparison.profile["training_episodes"]
    n_training = sum(methods.get(u.method).training_records(budget, u.simulated_episodes) for u in todo
                     if methods.get(u.method).learning)
    with tqdm(total=n_training, desc="training", unit="ep", file=sys.stderr, disable=not (n_training and progress)
              ) as tbar, tqdm(total=sum(u.episode_range[1] - u.episode_range[0] for u in todo), desc="episodes",
                              unit="ep", file=sys.stderr, disable=not progress) as bar:
        events = Progress(on_episode=lambda: bar.update(1), on_training=training_display(tbar))
        results: Iterator[UnitResult] = (run_ray(todo, events) if executor == "ray" else run_local(todo, jobs, events))
        with sigterm_as_exit(), contextlib.closing(results):  # closed on the way out, it stops its workers
            for result in results if todo else ():
                write_unit(out, result)


def assemble(out: Path, units: list[Unit]) -> tuple[dict[str, pd.DataFrame], dict[tuple[str, str], float], dict,
                                                     list[dict]]:
    """Read every unit back from ``out`` in plan order: the tables, each with its scenario's columns, training
    seconds per (scenario_hash, method), fitted parameters and errors."""
    frames: dict[str, list[pd.DataFrame]] = {name: [] for name in TABLES}
    train_s: dict[tuple[str, str], float] = {}
    fitted, errors = {}, []
    for unit in units:
        tables, record = read_unit(out, unit)
        scenario_hash = unit.scenario.content_hash()
        columns = dict(unit.scenario.columns(), scenario_hash=scenario_hash)
        for name, frame in tables.items():
            if len(frame):
                frames[name].append(frame.assign(**columns))
        key = (scenario_hash, unit.method)
        train_s[key] = train_s.get(key, 0.0) + record["train_s"]
        if record["fitted"]:
            fitted[unit.label] = record["fitted"]
        errors.extend(dict(e, scenario_hash=scenario_hash) for e in record["errors"])
    tables = {name: pd.concat(parts, ignore_index=True) if parts else pd.DataFrame() for name, parts in frames.items()}
    return tables, train_s, fitted, errors


def versus_lines(episodes: pd.DataFrame, comparison: Comparison, boot: Bootstrap) -> list[str]:
    """One line per versus pair and scenario: P(A > B) in feasible sum-rate with its interval."""
    lines = []
    for point in comparison.scenarios:
        rows = episodes[episodes["scenario_hash"] == point.content_hash()]
        where = ", ".join(f"{name}={rows[name].iloc[0]}" for name in comparison.swept) if len(rows) else ""
        for a, b in comparison.versus:
            p = probability_of_improvement(rows, a, b, boot=boot)
            lines.append(f"P({a} > {b}) in {HEADLINE} = {p.probability:.3f}  [{p.low:.3f}, {p.high:.3f}] over "
                         f"{p.episodes} eval episodes" + (f"  ({where})" if where else ""))
    return lines


def collect(comparison: Comparison, out: Path, todo: list[Unit], started: datetime, jobs: int, executor: str,
            command: list[str] | None) -> Results:
    """The comparison's units read back from ``out``, with the summary, its notes and the meta data."""
    units = comparison.units
    tables, train_s, fitted, errors = assemble(out, units)
    episodes = tables["episodes"]
    check_identical_episodes(episodes)
    boot = Bootstrap()
    summary = summary_table(episodes, train_s, comparison.swept, boot)
    notes = "\n" + textwrap.fill(SCORING_NOTE, 120) + "\n" + textwrap.fill(boot.describe() + ".", 120) + "\n"
    lines = versus_lines(episodes, comparison, boot)
    if lines:
        notes += "\n" + "\n".join(lines) + "\n"
    wall_s = (datetime.now(timezone.utc) - started).total_seconds()
    notes += f"\nwall time: {wall_s / 60:.1f} min ({wall_s:.0f} s) on {os.cpu_count()} CPUs, --jobs {jobs}"
    notes += f", {len(todo)} of {len(units)} units run here.\n"
    meta = {
        "scenario": comparison.base.to_dict(),
        "sweep": comparison.sweeps,
        "scenarios": [dict(s.to_dict(), scenario_hash=s.content_hash()) for s in comparison.scenarios],
        "profile": comparison.profile,
        "simulated_episodes": comparison.simulated_episodes,
        "methods": list(dict.fromkeys(u.method for u in units)),
        "episodes": comparison.episodes,
        "seed": comparison.seed,
        "executor": executor,
        "statistics": dataclasses.asdict(boot),
        "command": command,
        "versions": package_versions(),
        "git_commit": git_commit(),
        "machine": machine(),
        "started": started.isoformat(),
        "finished": datetime.now(timezone.utc).isoformat(),
        "wall_s": wall_s,
        "resumed_units": [u.key for u in units if u not in todo],
        "fitted": fitted,
        "errors": errors,
    }
    return Results(tables["episodes"], tables["slots"], tables["curves"], summary, meta, notes, comparison.swept,
                   None)


def write_results(results: Results, out: Path) -> None:
    """The results directory of harness §1 beside the units in ``out``, each file written atomically."""
    for name in TABLES:
        frame = getattr(results, name)
        if len(frame):
            write_parquet(out / f"{name}.parquet", frame)
    write_json(out / "meta.json", results.meta)
    write_text(out / "summary.md", to_markdown(results.summary) + results.notes)
    write_csv(out / "summary.csv", results.summary)
