"""``python -m lscbench.compare``: score methods on identical seeded eval episodes (harness §1–§4)."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections import deque
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm import tqdm

from lscbench import methods
from lscbench.evaluate import Unit
from lscbench.executors import Progress, run_local
from lscbench.profiles import PROFILES, get_profile
from lscbench.results import (
    check_identical_episodes,
    git_commit,
    machine,
    package_versions,
    write_json,
    write_parquet,
    write_text,
)
from lscbench.scenario import ConfigError, Scenario, db_to_linear, linear_to_db
from lscbench.stats import summary_table, to_markdown

DEFAULT_METHODS = "deeplsc,sca,ac2"  # harness §1
MOVING_AVERAGE = 200  # training episodes in the moving averages of the progress display (methods.md §6)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m lscbench.compare", description="Score methods on identical seeded eval episodes."
    )
    parser.add_argument("--methods", default=DEFAULT_METHODS, help="comma-separated method names, or 'all'")
    parser.add_argument("--scenario", default="default", help="preset name (default, paper) or a .toml file")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a field")
    parser.add_argument("--profile", default="quick", help=f"training budget: {', '.join(PROFILES)}")
    parser.add_argument("--episodes", type=int, default=16, help="number of eval episodes (>= 1)")
    parser.add_argument("--runs", type=int, default=None, help="runs per learning method (default: the profile's)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the eval episodes (>= 0)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (>= 1)")
    parser.add_argument("--device", default="cpu", help="torch device for learning methods: cpu or cuda")
    parser.add_argument("--out", default=None, help="results directory (default: results/<timestamp>)")
    parser.add_argument("--save-agents", action="store_true",
                        help="write each trained agent to OUT/agents/<method>-run<run>/ (weights.pt, config.json)")
    return parser


def _check_int(name: str, value: int | None, low: int) -> None:
    if value is not None and value < low:
        raise ConfigError(f"--{name}: must be an integer >= {low}, got {value}")


def plan_units(args: argparse.Namespace, out: Path) -> tuple[Scenario, list[Unit], dict]:
    """Validate every input before any work starts; returns the scenario, the units and the profile record."""
    names = methods.parse_method_list(args.methods)
    scenario = Scenario.from_name_or_path(args.scenario).with_overrides(args.set)
    profile = get_profile(args.profile)
    _check_int("episodes", args.episodes, 1)
    _check_int("runs", args.runs, 1)
    _check_int("seed", args.seed, 0)
    _check_int("jobs", args.jobs, 1)
    if args.device not in ("cpu", "cuda") and not args.device.startswith("cuda:"):
        raise ConfigError(f"--device: must be cpu, cuda or cuda:N, got {args.device!r}")
    if args.device != "cpu" and not torch.cuda.is_available():
        raise ConfigError(f"--device: {args.device} was asked for, but torch sees no CUDA device here; use cpu")
    runs = args.runs or profile.runs
    agents_dir = str(out / "agents") if args.save_agents else None
    units = [
        Unit(name, run, scenario, args.episodes, args.seed, profile, args.device, agents_dir)
        for name in names
        for run in range(runs if methods.get(name).learning else 1)  # runs differ only in training seeds
    ]
    return scenario, units, dict(dataclasses.asdict(profile), runs=runs)


def training_display(bar: tqdm) -> Callable[[Unit, dict], None]:
    """A training callback that advances ``bar`` and shows the episode and the moving averages of sum_rate and
    of the (linear) average SNR, in dB, of the unit that reported last."""
    windows: dict[tuple[str, int], tuple[deque, deque]] = {}

    def on_training(unit: Unit, record: dict) -> None:
        rates, snrs = windows.setdefault((unit.method, unit.run), (deque(maxlen=MOVING_AVERAGE),
                                                                    deque(maxlen=MOVING_AVERAGE)))
        rates.append(record["sum_rate"])
        snrs.append(db_to_linear(record["sensing_snr_db"]))
        bar.set_postfix_str(
            f"{unit.method}/run{unit.run} ep {record['episode'] + 1} sum_rate(ma) {np.mean(rates):.1f} "
            f"snr(ma) {linear_to_db(np.mean(snrs)):.2f} dB",
            refresh=False,
        )
        bar.update(1)

    return on_training


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    started = datetime.now(timezone.utc)
    out = Path(args.out or Path("results") / started.strftime("%Y%m%d-%H%M%S"))
    try:
        scenario, units, profile = plan_units(args, out)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    results = []
    n_training = sum(profile["training_episodes"] for u in units if methods.get(u.method).learning)
    with tqdm(total=n_training, desc="training", unit="ep", file=sys.stderr, disable=not n_training) as train_bar, \
            tqdm(total=len(units) * args.episodes, desc="episodes", unit="ep", file=sys.stderr) as bar:
        progress = Progress(on_episode=lambda: bar.update(1), on_training=training_display(train_bar))
        for result in run_local(units, args.jobs, progress):
            results.append(result)
    order = {(u.method, u.run): k for k, u in enumerate(units)}
    results.sort(key=lambda r: order[(r.unit.method, r.unit.run)])

    episodes = pd.DataFrame([row for r in results for row in r.episodes])
    slots = pd.DataFrame([row for r in results for row in r.slots])
    curves = [row for r in results for row in r.curves]
    errors = [e for r in results for e in r.errors]
    train_s: dict[str, float] = {}
    for r in results:
        train_s[r.unit.method] = train_s.get(r.unit.method, 0.0) + r.train_s
    check_identical_episodes(episodes)
    table = summary_table(episodes, train_s)
    summary = to_markdown(table)

    write_parquet(out / "episodes.parquet", episodes)
    write_parquet(out / "slots.parquet", slots)
    if curves:
        write_parquet(out / "curves.parquet", pd.DataFrame(curves))
    write_json(
        out / "meta.json",
        {
            "scenario": scenario.to_dict(),
            "scenario_hash": scenario.content_hash(),
            "profile": profile,
            "methods": list(dict.fromkeys(u.method for u in units)),
            "episodes": args.episodes,
            "seed": args.seed,
            "command": [sys.executable, "-m", "lscbench.compare", *(argv if argv is not None else sys.argv[1:])],
            "versions": package_versions(),
            "git_commit": git_commit(),
            "machine": machine(),
            "started": started.isoformat(),
            "finished": datetime.now(timezone.utc).isoformat(),
            "fitted": {f"{r.unit.method}/run{r.unit.run}": r.fitted for r in results if r.fitted},
            "errors": errors,
        },
    )
    write_text(out / "summary.md", summary)
    print(summary, end="")
    print(f"results: {out}")
    if errors:
        print(f"error: {len(errors)} failure(s); tracebacks in {out / 'meta.json'}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
