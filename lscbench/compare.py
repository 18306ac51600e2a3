"""``python -m lscbench.compare``: score methods on identical seeded eval episodes (harness §1–§4)."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib.util
import os
import sys
import textwrap
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from lscbench import methods
from lscbench.harness.evaluate import Unit, UnitResult
from lscbench.harness.executors import Progress, longest_first, ray_session, run_local, run_ray
from lscbench.profiles import PROFILES, get_profile
from lscbench.harness.results import (
    TABLES,
    check_identical_episodes,
    finished,
    git_commit,
    machine,
    package_versions,
    read_unit,
    remove_partial_units,
    write_json,
    write_csv,
    write_parquet,
    write_text,
    write_unit,
)
from lscbench.model.scenario import (
    ConfigError,
    Scenario,
    db_to_linear,
    linear_to_db,
    parse_assignment,
    parse_sweep,
    sweep_scenarios,
)
from lscbench.harness.stats import (
    HEADLINE,
    Bootstrap,
    probability_of_improvement,
    summary_table,
    terminal_table,
    to_markdown,
)

DEFAULT_METHODS = "deeplsc,sca,ac2"  # harness §1
SCORING_NOTE = ("Scores are feasible sum-rates (harness §1): an episode's sum_rate (bps/Hz over its slots) where it "
                "meets every constraint (mission, sensing, D_min, power, speed), 0 where it breaks one; 'raw' is the "
                "mean sum_rate whatever it broke.")
EXECUTORS = ("local", "ray")  # harness §3
MOVING_AVERAGE = 200  # training episodes in the moving averages of the progress display (methods.md §6)


class OneLineParser(argparse.ArgumentParser):
    """argparse whose usage errors are one ``error: ...`` line, like every other bad input (harness §4)."""

    def error(self, message: str):
        print(f"error: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="python -m lscbench.compare", description="Score methods on identical seeded eval episodes.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--methods", default=DEFAULT_METHODS, help="comma-separated method names, or 'all'")
    parser.add_argument("--scenario", default="default", help="preset name (default, paper) or a .toml file")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a field")
    parser.add_argument("--sweep", action="append", default=[], metavar="FIELD=V1,V2,...",
                        help="run every value of a field (repeatable: the cross product of all sweeps)")
    parser.add_argument("--profile", default="quick", help=f"training budget: {', '.join(PROFILES)}")
    parser.add_argument("--episodes", type=int, default=16, help="number of eval episodes (>= 1)")
    parser.add_argument("--runs", type=int, default=None, help="runs per learning method (None: the profile's)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the eval episodes (>= 0)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="local worker processes (>= 1)")
    parser.add_argument("--executor", default="local", help="local (process pool) or ray")
    parser.add_argument("--ray-address", default=None,
                        help="address of a running Ray cluster (e.g. auto, ray://head:10001); needs --executor ray")
    parser.add_argument("--device", default="cpu", help="torch device for learning methods: cpu or cuda")
    parser.add_argument("--out", default=None, help="results directory (default: results/<timestamp>)")
    parser.add_argument("--resume", action="store_true", help="skip the units already finished in --out")
    parser.add_argument("--vs", action="append", default=[], metavar="A,B",
                        help="print the probability of improvement P(A > B) in feasible sum-rate (repeatable)")
    parser.add_argument("--save-agents", action="store_true",
                        help="write each trained agent to OUT/agents/<method>-run<run>-<scenario_hash>/")
    return parser


def _cuda_available() -> bool:
    import torch  # only when a device other than the CPU is asked for

    return torch.cuda.is_available()


def _check_int(name: str, value: int | None, low: int) -> None:
    if value is not None and value < low:
        raise ConfigError(f"--{name}: must be an integer >= {low}, got {value}")


@dataclass(frozen=True)
class Comparison:
    """A validated command: the scenarios (one per sweep point), the units, and what to report."""

    base: Scenario
    """The scenario before the sweeps are applied."""
    sweep: dict[str, list]
    scenarios: list[Scenario]
    units: list[Unit]
    profile: dict
    swept: list[str]
    """Columns that tell the swept scenarios apart (empty without --sweep)."""
    versus: list[tuple[str, str]]


def plan_comparison(args: argparse.Namespace, out: Path) -> Comparison:
    """Validate every input before any work starts (harness §4)."""
    names = methods.parse_method_list(args.methods)
    base = Scenario.from_name_or_path(args.scenario).with_overrides(args.set)
    sweeps = [parse_sweep(text) for text in args.sweep]
    overridden = {parse_assignment(text)[0] for text in args.set}
    for field, _ in sweeps:
        if field in overridden:
            raise ConfigError(f"--sweep {field}: the field is also given with --set; give it in one place")
    scenarios = sweep_scenarios(base, sweeps)
    profile = get_profile(args.profile)
    _check_int("episodes", args.episodes, 1)
    _check_int("runs", args.runs, 1)
    _check_int("seed", args.seed, 0)
    _check_int("jobs", args.jobs, 1)
    if args.device not in ("cpu", "cuda") and not args.device.startswith("cuda:"):
        raise ConfigError(f"--device: must be cpu, cuda or cuda:N, got {args.device!r}")
    if args.device != "cpu" and not _cuda_available():
        raise ConfigError(f"--device: {args.device} was asked for, but torch sees no CUDA device here; use cpu")
    if args.executor not in EXECUTORS:
        raise ConfigError(f"--executor: must be one of {', '.join(EXECUTORS)}, got {args.executor!r}")
    if args.executor == "ray" and importlib.util.find_spec("ray") is None:
        raise ConfigError("--executor: ray is not installed; pip install 'lscbench[cluster]'")
    if args.ray_address is not None and args.executor != "ray":
        raise ConfigError("--ray-address: only with --executor ray")
    if args.resume and args.out is None:
        raise ConfigError("--resume: give the results directory to resume with --out")
    for scenario in scenarios:
        for name in names:
            methods.get(name).check(scenario)
    versus = [_parse_versus(text, names) for text in args.vs]
    runs = args.runs or profile.runs
    agents_dir = str(out / "agents") if args.save_agents else None
    units = [
        Unit(name, run, scenario, args.episodes, args.seed, profile, args.device, agents_dir, block)
        for scenario in scenarios
        for name in names
        for run in range(runs if methods.get(name).learning else 1)  # runs differ only in training seeds
        for block in episode_blocks(methods.get(name).episodes_per_unit, args.episodes)
    ]
    columns = [scenario.columns() for scenario in scenarios]
    swept = [name for name in columns[0] if len({c[name] for c in columns}) > 1]
    return Comparison(base, dict(sweeps), scenarios, units, dict(dataclasses.asdict(profile), runs=runs), swept,
                      versus)


def episode_blocks(size: int | None, n_episodes: int) -> list[tuple[int, int] | None]:
    """The eval-episode blocks of one (scenario, method, run): [None] (one unit) unless the method splits its
    episodes into units of ``size`` (harness §3). Blocks depend on the episode count alone, not on --jobs, so
    that a resumed run finds the units of an uninterrupted one."""
    if size is None or size >= n_episodes:
        return [None]
    return [(first, min(first + size, n_episodes)) for first in range(0, n_episodes, size)]


def _parse_versus(text: str, names: list[str]) -> tuple[str, str]:
    pair = [part.strip() for part in text.split(",")]
    if len(pair) != 2 or pair[0] == pair[1]:
        raise ConfigError(f"--vs: expected two different methods A,B, got {text!r}")
    for name in pair:
        if name not in names:
            raise ConfigError(f"--vs: {name!r} is not among the compared methods ({', '.join(names)})")
    return pair[0], pair[1]


def training_display(bar: tqdm) -> Callable[[Unit, dict], None]:
    """A training callback that advances ``bar`` and shows the episode and the moving averages of sum_rate and
    of the (linear) average SNR, in dB, of the unit that reported last."""
    windows: dict[str, tuple[deque, deque]] = {}

    def on_training(unit: Unit, record: dict) -> None:
        rates, snrs = windows.setdefault(unit.label, (deque(maxlen=MOVING_AVERAGE), deque(maxlen=MOVING_AVERAGE)))
        rates.append(record["sum_rate"])
        snrs.append(db_to_linear(record["sensing_snr_db"]))
        bar.set_postfix_str(
            f"{unit.method}/run{unit.run} ep {record['episode'] + 1} sum_rate(ma) {np.mean(rates):.1f} "
            f"snr(ma) {linear_to_db(np.mean(snrs)):.2f} dB",
            refresh=False,
        )
        bar.update(1)

    return on_training


def execute(units: list[Unit], args: argparse.Namespace, progress: Progress) -> Iterator[UnitResult]:
    """The chosen executor over ``units``."""
    if args.executor == "ray":
        return run_ray(units, progress)
    return run_local(units, args.jobs, progress)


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
    """One line per --vs pair and scenario: P(A > B) in feasible sum-rate with its interval."""
    lines = []
    for scenario in comparison.scenarios:
        rows = episodes[episodes["scenario_hash"] == scenario.content_hash()]
        where = ", ".join(f"{name}={rows[name].iloc[0]}" for name in comparison.swept) if len(rows) else ""
        for a, b in comparison.versus:
            p = probability_of_improvement(rows, a, b, boot=boot)
            lines.append(f"P({a} > {b}) in {HEADLINE} = {p.probability:.3f}  [{p.low:.3f}, {p.high:.3f}] over "
                         f"{p.episodes} eval episodes" + (f"  ({where})" if where else ""))
    return lines


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    started = datetime.now(timezone.utc)
    out = Path(args.out or Path("results") / started.strftime("%Y%m%d-%H%M%S"))
    try:
        comparison = plan_comparison(args, out)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    units = comparison.units
    todo = longest_first([u for u in units if not (args.resume and finished(out, u))])

    with contextlib.ExitStack() as stack:
        if args.executor == "ray" and todo:
            try:
                stack.enter_context(ray_session(args.ray_address))
            except ConfigError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
        if args.resume:
            remove_partial_units(out)
            print(f"resume: {len(units) - len(todo)} of {len(units)} units already finished in {out}",
                  file=sys.stderr)
        budget = comparison.profile["training_episodes"]
        n_training = sum(methods.get(u.method).training_records(budget) for u in todo if methods.get(u.method).learning)
        with tqdm(total=n_training, desc="training", unit="ep", file=sys.stderr, disable=not n_training) as tbar, \
                tqdm(total=sum(u.episode_range[1] - u.episode_range[0] for u in todo), desc="episodes", unit="ep",
                     file=sys.stderr) as bar:
            progress = Progress(on_episode=lambda: bar.update(1), on_training=training_display(tbar))
            for result in execute(todo, args, progress) if todo else ():
                write_unit(out, result)

    tables, train_s, fitted, errors = assemble(out, units)
    episodes = tables["episodes"]
    check_identical_episodes(episodes)
    boot = Bootstrap()
    table = summary_table(episodes, train_s, comparison.swept, boot)
    notes = "\n" + textwrap.fill(SCORING_NOTE, 120) + "\n" + textwrap.fill(boot.describe() + ".", 120) + "\n"
    lines = versus_lines(episodes, comparison, boot)
    if lines:
        notes += "\n" + "\n".join(lines) + "\n"
    wall_s = (datetime.now(timezone.utc) - started).total_seconds()
    notes += f"\nwall time: {wall_s / 60:.1f} min ({wall_s:.0f} s) on {os.cpu_count()} CPUs, --jobs {args.jobs}"
    notes += f", {len(todo)} of {len(units)} units run here.\n"

    for name, frame in tables.items():
        if len(frame):
            write_parquet(out / f"{name}.parquet", frame)
    write_json(
        out / "meta.json",
        {
            "scenario": comparison.base.to_dict(),
            "sweep": comparison.sweep,
            "scenarios": [dict(s.to_dict(), scenario_hash=s.content_hash()) for s in comparison.scenarios],
            "profile": comparison.profile,
            "methods": list(dict.fromkeys(u.method for u in units)),
            "episodes": args.episodes,
            "seed": args.seed,
            "executor": args.executor,
            "statistics": dataclasses.asdict(boot),
            "command": ["python", "-m", "lscbench.compare", *(argv if argv is not None else sys.argv[1:])],
            "versions": package_versions(),
            "git_commit": git_commit(),
            "machine": machine(),
            "started": started.isoformat(),
            "finished": datetime.now(timezone.utc).isoformat(),
            "wall_s": wall_s,
            "resumed_units": [u.key for u in units if u not in todo],
            "fitted": fitted,
            "errors": errors,
        },
    )
    write_text(out / "summary.md", to_markdown(table) + notes)
    write_csv(out / "summary.csv", table)
    print(terminal_table(table, comparison.swept) + notes, end="")
    print(f"results: {out}")
    if errors:
        print(f"error: {len(errors)} failure(s); tracebacks in {out / 'meta.json'}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
