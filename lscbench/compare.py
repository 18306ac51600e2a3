"""``python -m lscbench.compare``: score methods on identical seeded eval episodes (harness §1–§4); a thin shell
over ``lscbench.run``."""

from __future__ import annotations

import argparse
import os
import sys
from datetime import datetime, timezone
from pathlib import Path

from lscbench import methods
from lscbench.cli import OneLineParser, parse_overrides, parse_sweeps, report_error
from lscbench.harness.api import DEFAULT_METHODS, run
from lscbench.model.scenario import ConfigError
from lscbench.profiles import PROFILES


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="python -m lscbench.compare", description="Score methods on identical seeded eval episodes.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--methods", default=",".join(DEFAULT_METHODS), help="comma-separated method names, or 'all'")
    parser.add_argument("--list", action="store_true", help="print every registered method, one line each, and exit")
    parser.add_argument("--scenario", default="default", help="preset name (default, paper) or a .toml file")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a field")
    parser.add_argument("--sweep", action="append", default=[], metavar="FIELD=V1,V2,...",
                        help="run every value of a field (repeatable: the cross product of all sweeps)")
    parser.add_argument("--profile", default="quick", help=f"training budget: {', '.join(PROFILES)}")
    parser.add_argument("--episodes", type=int, default=16, help="number of eval episodes (>= 1)")
    parser.add_argument("--runs", type=int, default=None, help="runs per learning method (None: the profile's)")
    parser.add_argument("--simulated-episodes", type=int, default=None, metavar="N",
                        help="every learner simulates N episodes over the profile's train episodes (None: its own)")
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


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.list:
        print("\n".join(methods.describe(name) for name in methods.names()))
        return 0
    out = Path(args.out or Path("results") / datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S"))
    try:
        if args.resume and args.out is None:
            raise ConfigError("--resume: give the results directory to resume with --out")
        results = run(
            methods=args.methods, scenario=args.scenario, overrides=parse_overrides(args.set),
            sweeps=parse_sweeps(args.sweep), profile=args.profile, episodes=args.episodes, runs=args.runs,
            simulated_episodes=args.simulated_episodes, seed=args.seed, jobs=args.jobs, executor=args.executor,
            ray_address=args.ray_address, device=args.device, out=out, resume=args.resume,
            versus=[text.split(",") for text in args.vs], save_agents=args.save_agents,
            command=["python", "-m", "lscbench.compare", *(argv if argv is not None else sys.argv[1:])],
        )
    except ConfigError as exc:
        return report_error(exc)
    print(results.table(), end="")
    print(f"results: {out}")
    if results.errors:
        print(f"error: {len(results.errors)} failure(s); tracebacks in {out / 'meta.json'}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
