"""``python -m lscbench.bench env|solvers``: speed benchmarks. They print their figures and the machine they ran on.

Timings are best-of-``repeats`` wall times; compare ratios measured in one run, since machines are noisy.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from lscbench.env import BatchEnv, LSCEnv
from lscbench.episodes import make_episodes
from lscbench.results import machine
from lscbench.scenario import Scenario


def _best_time(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        tic = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - tic)
    return best


def bench_env(scenario: Scenario, repeats: int) -> dict[str, float]:
    """Slot-steps per second of LSCEnv in a loop and of BatchEnv at batch 1, 64 and 1024."""
    rng = np.random.default_rng(0)
    T = scenario.n_slots
    results = {}

    env = LSCEnv(scenario)
    n_episodes = 20
    actions = rng.uniform(-1, 1, (n_episodes, T, scenario.action_dim)).astype(np.float32)

    def loop_single():
        for i in range(n_episodes):
            env.reset(seed=i)
            for t in range(T):
                env.step(actions[i, t])

    results["LSCEnv loop"] = n_episodes * T / _best_time(loop_single, repeats)
    for batch in (1, 64, 1024):
        episodes = make_episodes(scenario, batch, seed=0, split="train")
        y = rng.uniform(-1, 1, (T, batch, scenario.action_dim))
        benv = BatchEnv(scenario, episodes)

        def run_batch():
            benv.reset()
            for t in range(T):
                benv.step(y[t])

        results[f"BatchEnv batch {batch}"] = batch * T / _best_time(run_batch, repeats)
    return results


def bench_solvers(scenario: Scenario, n_slots: int, n_episodes: int) -> list[str]:
    """Median times of one SCA iteration (CVXPY and Clarabel apart), one slot, and one ``sca`` episode."""
    from lscbench.episodes import straight_flight_channels
    from lscbench.methods.model_based import SCAOracle
    from solvers.sca import solve_slot

    s = scenario
    episodes = make_episodes(s, max(n_episodes, 1), seed=0, split="eval")
    Hc, hs = straight_flight_channels(s, episodes)
    solve_slot(Hc[0, 0], hs[0, 0], s, lam=1.0)  # the first call compiles the problem
    per_iter_cvxpy, per_iter_solver, per_slot = [], [], []
    for k in range(n_slots):
        i, t = divmod(k, s.n_slots)
        result = solve_slot(Hc[i % len(Hc), t], hs[i % len(Hc), t], s, lam=1.0)
        per_iter_cvxpy.append(result.cvxpy_s / result.iterations)
        per_iter_solver.append(result.solver_s / result.iterations)
        per_slot.append(result.wall_s)
    lines = [
        f"SCA iteration (median of {n_slots} slots): {1e3 * np.median(np.add(per_iter_cvxpy, per_iter_solver)):.1f} ms"
        f" = CVXPY {1e3 * np.median(per_iter_cvxpy):.1f} ms + Clarabel {1e3 * np.median(per_iter_solver):.1f} ms"
        "   (target <= 30 ms, CVXPY < solver)",
        f"SCA slot (median): {1e3 * np.median(per_slot):.0f} ms",
    ]
    oracle, walls = SCAOracle(), []
    for i in range(n_episodes):
        tic = time.perf_counter()
        oracle.plan(s, episodes.select([i]), np.random.default_rng(i))
        walls.append(time.perf_counter() - tic)
    if walls:
        lines.append(f"sca episode (median of {n_episodes}, T={s.n_slots}): {np.median(walls):.1f} s   (target <= 60 s)")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lscbench.bench", description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["env", "solvers"], help="which benchmark")
    parser.add_argument("--scenario", default="default")
    parser.add_argument("--repeats", type=int, default=3, help="env: best of this many timings")
    parser.add_argument("--slots", type=int, default=40, help="solvers: slots timed")
    parser.add_argument("--sca-episodes", type=int, default=2, help="solvers: sca episodes timed")
    args = parser.parse_args(argv)
    scenario = Scenario.from_name_or_path(args.scenario)
    m = machine()
    print(f"machine: {m['platform']}, {m['processor']}, {m['cpus']} CPUs, Python {m['python']}")
    print(f"scenario: {args.scenario} (N={scenario.n_antennas}, M={scenario.n_uavs}, T={scenario.n_slots})")
    if args.what == "solvers":
        for line in bench_solvers(scenario, args.slots, args.sca_episodes):
            print(line, flush=True)
        return 0
    results = bench_env(scenario, args.repeats)
    base = results["LSCEnv loop"]
    for name, rate in results.items():
        print(f"{name:<22} {rate:>12,.0f} slot-steps/s   {rate / base:8.1f}x LSCEnv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
