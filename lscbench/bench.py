"""``python -m lscbench.bench env|solvers|engine|train|jobs|oracle``: speed benchmarks, the engine's certification
and the oracle's standing over the committed results.

They print their figures and the machine they ran on.

Timings are best-of-``repeats`` wall times; compare ratios measured in one run, since machines are noisy.
"""

from __future__ import annotations

import importlib.util
import json
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from lscbench.cli import OneLineParser, report_error, scenario_with_overrides
from lscbench.encoding import direct_action_dim
from lscbench.env import BatchEnv, LSCEnv
from lscbench.episodes import Episodes, make_episodes
from lscbench.harness.results import UNITS, machine
from lscbench.model.scenario import ConfigError, Scenario
from lscbench.profiles import PROFILES, get_profile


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
    actions = rng.uniform(-1, 1, (n_episodes, T, direct_action_dim(scenario))).astype(np.float32)

    def loop_single():
        for i in range(n_episodes):
            env.reset(seed=i)
            for t in range(T):
                env.step(actions[i, t])

    results["LSCEnv loop"] = n_episodes * T / _best_time(loop_single, repeats)
    for batch in (1, 64, 1024):
        episodes = make_episodes(scenario, batch, seed=0, split="train")
        y = rng.uniform(-1, 1, (T, batch, direct_action_dim(scenario)))
        benv = BatchEnv(scenario, episodes)

        def run_batch():
            benv.reset()
            for t in range(T):
                benv.step(y[t])

        results[f"BatchEnv batch {batch}"] = batch * T / _best_time(run_batch, repeats)
    return results


SWEEP_TOP_BUDGET = 300_000
"""The experience sweep's largest budget of simulated episodes (methods.md §9), at which ``bench env`` times
``sb3-ppo-shaped``."""


def bench_sb3_ppo(scenario: Scenario, rollouts: int = 10) -> list[str]:
    """Slot-steps per second of ``sb3-ppo-shaped``'s training, env and learner together, with its own settings
    through ``BatchVecEnv``: at the sweep's top budget (many episodes at once) and at the profile ``quick``'s (one
    at a time, as one Gymnasium env plays), with the minutes its budget takes at that rate, val checkpoints
    aside; and the vectorised env alone at the top budget's batch. ``rollouts`` PPO rollouts of each are timed
    after an untimed one, on ``quick``'s 300 train episodes: the steady rate a long run trains at."""
    import torch

    from lscbench import methods
    from lscbench.methods.sb3 import parallel_episodes, train_model

    s, T = scenario, scenario.n_slots
    learner = methods.get("sb3-ppo-shaped")
    train = make_episodes(s, 300, seed=0, split="train")
    lines = [f"torch {torch.__version__}, {torch.get_num_threads()} threads; {rollouts} PPO rollouts each, after one"]
    for budget in (SWEEP_TOP_BUDGET, len(train)):
        envs = parallel_episodes(budget, 1)
        model = learner.build_model(s, learner.make_env(s, train, lambda record: None, envs), budget, envs, seed=0)
        rollout = model.n_steps * envs
        train_model(model, rollout)  # untimed: a process's first rollout loads and allocates
        tic = time.perf_counter()
        train_model(model, rollouts * rollout, reset_num_timesteps=False)
        rate = rollouts * rollout / (time.perf_counter() - tic)
        label = (f"sb3-ppo-shaped at {budget} episodes ({envs} at once, mini-batch {model.batch_size}, "
                 f"{model.n_epochs} epochs)")
        lines.append(f"{label:<76} {rate:>9,.0f} slot-steps/s; {budget} episodes in "
                     f"{budget * T / rate / 60:.1f} min")
    envs = parallel_episodes(SWEEP_TOP_BUDGET, 1)
    venv = learner.make_env(s, train, lambda record: None, envs)
    actions = np.random.default_rng(0).uniform(-1, 1, (T, envs, venv.action_space.shape[0]))

    def play() -> None:
        venv.reset()
        for t in range(T):
            venv.step(actions[t])

    label = f"BatchVecEnv alone ({envs} episodes, random actions)"
    lines.append(f"{label:<76} {envs * T / _best_time(play, rollouts):>9,.0f} slot-steps/s")
    return lines


SCORED_EPISODES = 16


def scoring_line(scenario: Scenario) -> str:
    """The median seconds of the harness's scoring of one eval episode (its record and the per-slot DPC bound),
    over ``SCORED_EPISODES`` eval episodes flown straight under RZF beams, after one unscored call that loads the
    solvers."""
    from lscbench.harness.evaluate import score_trajectory
    from lscbench.model.channel import uav_channels
    from lscbench.model.mobility import straight_flight_path
    from solvers.beams import rzf_beams

    s = scenario
    episodes = make_episodes(s, SCORED_EPISODES, seed=0, split="eval")
    paths = straight_flight_path(episodes.uav_start, episodes.uav_end, s.n_slots, s.uav_speed)
    sensing = np.zeros((s.n_slots, s.n_antennas, s.n_antennas))

    def beams(row: int) -> np.ndarray:
        return np.concatenate([rzf_beams(uav_channels(paths[row, :-1], s), s.noise_uav_w, s.p_max_w), sensing],
                              axis=-1)

    score_trajectory(s, episodes, 0, paths[0], beams(0))  # loads the solvers
    seconds = []
    for row in range(SCORED_EPISODES):
        W = beams(row)
        tic = time.perf_counter()
        score_trajectory(s, episodes, row, paths[row], W)
        seconds.append(time.perf_counter() - tic)
    return (f"scoring one eval episode, DPC bound included (median of {SCORED_EPISODES}): "
            f"{1e3 * np.median(seconds):.1f} ms   (target <= 100 ms)")


def bench_solvers(scenario: Scenario, n_slots: int, n_episodes: int) -> list[str]:
    """The time of the harness's scoring of one episode, and median times of one SCA iteration (CVXPY and
    Clarabel apart), one slot, one ``sca`` episode, and the parts of an ``sca`` episode that run once whatever its
    search costs."""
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
        scoring_line(s),
        f"SCA iteration (median of {n_slots} slots): {1e3 * np.median(np.add(per_iter_cvxpy, per_iter_solver)):.1f} ms"
        f" = CVXPY {1e3 * np.median(per_iter_cvxpy):.1f} ms + Clarabel {1e3 * np.median(per_iter_solver):.1f} ms"
        "   (target <= 30 ms, CVXPY < solver)",
        f"SCA slot (median): {1e3 * np.median(per_slot):.0f} ms",
    ]
    import torch

    torch.optim.Adam([torch.zeros(1, requires_grad=True)])  # a process's first optimiser imports torch._dynamo
    oracle, walls = SCAOracle(), []
    for i in range(n_episodes):
        tic = time.perf_counter()
        oracle.plan(s, episodes.select([i]), np.random.default_rng(i))
        walls.append(time.perf_counter() - tic)
    if walls:
        lines.append(f"sca episode (median of {n_episodes}, T={s.n_slots}): {np.median(walls):.1f} s"
                     "   (target <= 5 s)")
        lines.append(oracle_floor_line(s, episodes, Hc, hs, n_episodes))
    return lines


def oracle_floor_line(scenario: Scenario, episodes: Episodes, Hc: np.ndarray, hs: np.ndarray,
                      n_episodes: int) -> str:
    """Median seconds of the parts that every ``sca`` episode runs once whatever its search over flights costs
    (methods.md §3): the least-slack λ search on one flight, the trajectory NLP's build and one solve, and the
    SDR/SCA polish of its T slots, each on the straight flight of the first ``n_episodes`` eval episodes, whose
    channels are Hc (E, T, N, M) and hs (E, T, N)."""
    from lscbench.methods.model_based import fit_episode_beams
    from lscbench.model.mobility import straight_flight_path
    from solvers.sca import polish
    from solvers.trajectory import trajectory_nlp

    s, parts = scenario, []
    for i in range(n_episodes):
        positions = straight_flight_path(episodes.uav_start[i], episodes.uav_end[i], s.n_slots, s.uav_speed)
        tic = time.perf_counter()
        W = fit_episode_beams(Hc[i][None], hs[i][None], s).W[0]
        searched = time.perf_counter()
        trajectory_nlp(s).solve(W, episodes.target[i], positions)
        solved = time.perf_counter()
        polish(Hc[i], hs[i], W, s)
        parts.append((searched - tic, solved - searched, time.perf_counter() - solved))
    lam_s, nlp_s, polish_s = np.median(parts, axis=0)
    return (f"sca's parts run once an episode (median of {n_episodes}): λ search {lam_s:.2f} s + NLP build and "
            f"solve {nlp_s:.2f} s + polish {polish_s:.2f} s = {lam_s + nlp_s + polish_s:.2f} s before any search "
            "over flights")


ENGINE_LAMBDAS = (0.0, 0.5, 1.0, 2.0)
ENGINE_MOVED_M = 40.0
"""The engine is also certified on slots whose UAVs are moved off the straight flights by up to this, m."""


def engine_sample(scenario: Scenario, n_slots: int, seed: int = 0, moved_m: float = 0.0):
    """A fixed sample of ``n_slots`` slots from straight flights of train episodes: Hc (n, N, M), hs (n, N), and
    per-slot SNR targets (n,) drawn uniformly in [5 %, 80 %] of each slot's largest SNR. With ``moved_m`` every
    UAV of a picked slot is moved off its straight flight by a uniform draw in a disc of that radius (m), where
    learners fly."""
    from lscbench.model.channel import channel_vector, uav_channels
    from lscbench.model.mobility import straight_flight_path
    from lscbench.model.signal import max_sensing_snr

    s = scenario
    rng = np.random.default_rng(seed)
    episodes = make_episodes(s, max(1, -(-n_slots // 4)), seed=seed, split="train")
    positions = straight_flight_path(episodes.uav_start, episodes.uav_end, s.n_slots, s.uav_speed)
    picks = [(i, t) for i in range(len(episodes)) for t in rng.choice(s.n_slots, 4, replace=False)][:n_slots]
    u = np.array([positions[i, t] for i, t in picks])
    if moved_m:
        radius = moved_m * np.sqrt(rng.uniform(size=u.shape[:-1]))
        angle = rng.uniform(-np.pi, np.pi, size=u.shape[:-1])
        u = u + radius[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    Hc = uav_channels(u, s)
    hs = channel_vector(np.array([episodes.target[i, t] for i, t in picks]), s)
    targets = rng.uniform(0.05, 0.8, len(picks)) * max_sensing_snr(hs, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin)
    return Hc, hs, targets


GRADIENT_STARTS = 16
GRADIENT_STEPS = 1500
GRADIENT_LR = 0.03


def gradient_check(Hc: np.ndarray, hs: np.ndarray, scenario: Scenario, lam: float, starts: int = GRADIENT_STARTS,
                   steps: int = GRADIENT_STEPS, seed: int = 0) -> np.ndarray:
    """The best objective R(W) + λ·SNR(W)/Γ_min (B,) that ``starts`` projected Adam ascents per slot reach on B
    slots (Hc (B, N, M), hs (B, N)): W (N, M+N), every sensing column free, kept at full power by its
    parametrisation W = √P_max V/‖V‖_F (full power is optimal), from complex Gaussian V drawn from ``seed``.
    The objective is the model's torch functions, independent of the engine's normalised iteration."""
    import torch

    from lscbench.model.signal import sensing_snr, sum_rate

    s = scenario
    generator = torch.Generator().manual_seed(seed)
    b, n, m = Hc.shape
    shape = (starts, b, n, m + n)
    V = torch.complex(torch.randn(shape, generator=generator, dtype=torch.float64),
                      torch.randn(shape, generator=generator, dtype=torch.float64)).requires_grad_(True)
    H, h = torch.as_tensor(Hc), torch.as_tensor(hs)
    optimiser = torch.optim.Adam([V], lr=GRADIENT_LR)

    def objective(V: torch.Tensor) -> torch.Tensor:
        W = np.sqrt(s.p_max_w) * V / torch.linalg.vector_norm(V, dim=(-2, -1), keepdim=True)
        return (sum_rate(H, W, s.noise_uav_w)
                + lam / s.snr_min_lin * sensing_snr(h, W, s.noise_gbs_w, s.sensing_gain_lin))

    best = torch.full((b,), -torch.inf, dtype=torch.float64)
    for _ in range(steps):
        value = objective(V)
        best = torch.maximum(best, value.detach().max(dim=0).values)
        optimiser.zero_grad()
        (-value.sum()).backward()
        optimiser.step()
    with torch.no_grad():
        return torch.maximum(best, objective(V).max(dim=0).values).numpy()


def bench_gradient_check(scenario: Scenario, n_slots: int, starts: int = GRADIENT_STARTS,
                         steps: int = GRADIENT_STEPS) -> list[str]:
    """Per λ of ``ENGINE_LAMBDAS``, on the straight-flight sample and on one moved by ``ENGINE_MOVED_M``, the share of
    slots where ``gradient_check`` beats the engine by more than 0.1 %, and the worst engine/check ratio."""
    from solvers.engine import solve_slots

    s = scenario
    lines = [f"gradient check ({starts} starts x {steps} projected Adam steps per slot) against the engine:"]
    for label, moved in (("straight", 0.0), (f"moved <= {ENGINE_MOVED_M:g} m", ENGINE_MOVED_M)):
        Hc, hs, _ = engine_sample(s, n_slots, moved_m=moved)
        for lam in ENGINE_LAMBDAS:
            engine = solve_slots(Hc, hs, s, lam=lam).objective
            check = gradient_check(Hc, hs, s, lam, starts, steps)
            ratio = engine / check
            lines.append(f"  {label:<14} lambda {lam:<4}: check beats the engine by > 0.1 % on "
                         f"{np.mean(ratio < 1 / 1.001):6.1%} of {len(Hc)} slots (target <= 1 %); worst "
                         f"engine/check {ratio.min():.4f}")
    return lines


def bench_engine(scenario: Scenario, n_slots: int, moved_m: float = 0.0) -> list[str]:
    """Certify the fast engine against SDR/SCA (methods.md §3) on ``n_slots`` train slots (moved off the straight
    flights by up to ``moved_m``) at each λ of ``ENGINE_LAMBDAS`` and with per-slot SNR targets at λ = 0: the
    ratio engine/SCA of the per-slot objective, who wins by more than 0.1 %, the time per slot of each, and, where
    SCA loses, whether more SCA iterations or an SCA start at the engine's point close the gap."""
    from solvers.engine import solve_slots
    from solvers.sca import solve_slot

    s = scenario
    Hc, hs, targets = engine_sample(s, n_slots, moved_m=moved_m)
    cases = [(lam, None) for lam in ENGINE_LAMBDAS] + [(0.0, targets)]
    solve_slot(Hc[0], hs[0], s)  # compile
    ratios, losses, failed = [], [], []
    engine_s, sca_s = {"lambda": 0.0, "target": 0.0}, {"lambda": 0.0, "target": 0.0}
    for lam, target in cases:
        kind = "lambda" if target is None else "target"
        tic = time.perf_counter()
        fast = solve_slots(Hc, hs, s, lam=lam, snr_target=target)
        engine_s[kind] += time.perf_counter() - tic
        for b in range(len(Hc)):
            goal = None if target is None else float(target[b])
            tic = time.perf_counter()
            ref = solve_slot(Hc[b], hs[b], s, lam=lam, snr_target=goal)
            sca_s[kind] += time.perf_counter() - tic
            if goal is not None and fast.snr[b] < goal * (1 - 1e-9):
                raise AssertionError(f"the engine missed the SNR target of slot {b}")
            if not ref.objective > 0:  # SDR/SCA failed here (its W is then a fallback): no ratio to take
                failed.append(ref.status)
                continue
            ratios.append(fast.objective[b] / ref.objective)
            if fast.objective[b] > ref.objective * 1.001:
                losses.append((b, lam, goal, ref.objective, fast))
    ratios = np.array(ratios)
    n = len(ratios) + len(failed)
    q = np.quantile(ratios, [0.0, 0.01, 0.5, 0.99, 1.0])
    where = f"moved by up to {moved_m:g} m off the straight flights" if moved_m else "on the straight flights"
    lines = [
        f"slots: {len(Hc)} train slots {where} x ({len(ENGINE_LAMBDAS)} lambdas {list(ENGINE_LAMBDAS)} + per-slot "
        f"targets) = {n} problems",
        "engine/SCA objective: min {:.4f}, 1 % {:.4f}, median {:.6f}, 99 % {:.4f}, max {:.4f}".format(*q),
        f"engine wins by > 0.1 %: {np.mean(ratios > 1.001):.1%} of problems; SCA wins by > 0.1 %: "
        f"{np.mean(ratios < 1 / 1.001):.1%}; within 0.1 % or better: {np.mean(ratios >= 1 / 1.001):.1%}"
        "   (target >= 99 %)",
    ]
    if failed:
        lines.append(f"SDR/SCA failed on {len(failed)} problems (status {', '.join(sorted(set(failed)))}), left out "
                     "of the ratios")
    counts = {"lambda": len(ENGINE_LAMBDAS) * len(Hc), "target": len(Hc)}
    for kind, label in (("lambda", "lambda problems"), ("target", "target problems")):
        lines.append(f"per slot, {label}: engine {1e3 * engine_s[kind] / counts[kind]:.2f} ms (batched), SCA "
                     f"{1e3 * sca_s[kind] / counts[kind]:.0f} ms; speed-up {sca_s[kind] / engine_s[kind]:.0f}x")
    total_engine, total_sca = sum(engine_s.values()), sum(sca_s.values())
    lines.append(f"per slot, all: engine {1e3 * total_engine / n:.2f} ms, SCA {1e3 * total_sca / n:.0f} ms; speed-up "
                 f"{total_sca / total_engine:.0f}x   (target >= 50x)")
    longer = from_engine = 0
    for b, lam, goal, ref_objective, fast in losses:
        more = solve_slot(Hc[b], hs[b], s, lam=lam, snr_target=goal, max_iter=300, tol=1e-9)
        longer += more.objective >= fast.objective[b] / 1.001
        polished = solve_slot(Hc[b], hs[b], s, lam=lam, snr_target=goal, start=fast.W[b], max_iter=300, tol=1e-9)
        from_engine += polished.objective >= fast.objective[b] * (1 - 1e-9)
    if losses:
        lines.append(
            f"where SCA loses ({len(losses)} problems): 300 iterations at tol 1e-9 from its RZF start reach the "
            f"engine in {longer}; SCA started at the engine's point keeps or beats it in {from_engine}"
        )
    return lines


def update_flops_per_slot(state_dim: int, action_dim: int, hidden: int) -> float:
    """Estimated FLOPs of one DDPG update per replayed slot, from the layer sizes (matmuls only).

    A forward pass costs 2·3H(I+H) in the GRU and 2·in·out per linear layer; a backward pass with weight
    gradients twice that, one with input gradients only once. Per slot the update runs the target actor and
    target critic forward, the critic forward and backward, the actor forward and backward, and the critic
    again, backward to its input: 4 actor and 6 critic forward-equivalents.
    """
    def net(n_in: int, n_out: int) -> float:
        return 2 * 3 * hidden * (n_in + hidden) + 2 * hidden * hidden + 2 * hidden * n_out

    return 4 * net(state_dim, action_dim) + 6 * net(state_dim + action_dim, 1)


def matmul_gflops(rows: int, inner: int, cols: int, repeats: int) -> float:
    """GFLOP/s of a plain float32 torch matmul (rows × inner) @ (inner × cols), best of ``repeats``."""
    import torch

    a, b = torch.randn(rows, inner), torch.randn(inner, cols)
    best = _best_time(lambda: [a @ b for _ in range(20)], repeats) / 20
    return 2 * rows * inner * cols / best / 1e9


def bench_train(scenario: Scenario, omegas: tuple[int, ...], episodes_timed: int, total: int) -> list[str]:
    """Seconds per ``deeplsc`` training episode (rollout + update) at the given ω, the update's GFLOP/s against
    a plain matmul of the critic GRU's gate size, and the projection of a ``total``-episode run."""
    import torch

    from lscbench.agents import SCHEMES, Agent
    from lscbench.agents.augment import n_permutations

    s, config = scenario, SCHEMES["deeplsc"]
    agent = Agent(s, config, seed=0)
    train = make_episodes(s, config.batch_episodes + episodes_timed, seed=0, split="train")
    for row in range(config.batch_episodes):  # fill the buffer so that every sample is a full mini-batch
        agent.replay.add(agent.play_training_episode(train.select([row]))[0])
    flops = update_flops_per_slot(agent.state_dim, agent.action_dim, config.hidden)
    lines, measured = [f"torch {torch.__version__}, {torch.get_num_threads()} threads"], {}
    for omega in omegas:
        rollouts, updates = [], []
        for k in range(episodes_timed):
            agent.finished_episodes = omega
            tic = time.perf_counter()
            experience, draws, _ = agent.play_training_episode(train.select([config.batch_episodes + k]))
            rollouts.append(time.perf_counter() - tic)
            tic = time.perf_counter()
            stats = agent.update(experience, draws)
            updates.append(time.perf_counter() - tic)
        sequences = stats["batch_sequences"]
        rollout, update = float(np.median(rollouts)), float(np.median(updates))
        measured[sequences] = (rollout, update)
        achieved = flops * sequences * s.n_slots / update / 1e9
        reference = matmul_gflops(sequences, agent.state_dim + agent.action_dim + config.hidden, 3 * config.hidden, 3)
        lines.append(
            f"omega={omega:<5} Lambda={stats['augment_copies']:<3} batch={sequences:>5} sequences: "
            f"{rollout + update:6.3f} s/episode (rollout {rollout:.3f} s, update {update:.3f} s); "
            f"update {achieved:6.1f} GFLOP/s vs matmul {reference:6.1f} GFLOP/s = {achieved / reference:5.1%}"
        )
    (b0, (r0, u0)), (b1, (r1, u1)) = min(measured.items()), max(measured.items())
    slope = (u1 - u0) / (b1 - b0) if b1 != b0 else 0.0
    rollout = 0.5 * (r0 + r1)
    projected = 0.0
    for omega in range(total):
        stored = min(omega + 1, config.batch_episodes)
        batch = stored * (1 + n_permutations(omega, s.n_uavs, config.augment_decay_rate))
        projected += rollout + max(u0 + slope * (batch - b0), 0.0)
    lines.append(
        f"projection: {total} episodes (update time linear in batch through the two points) = "
        f"{projected / 60:.1f} min   (target <= 45 min)"
    )
    return lines


def bench_train_apg(scenario: Scenario, method: str, profile: str) -> list[str]:
    """Wall time of one whole ``fit`` of an APG method at ``profile``'s budget on one thread, as the harness runs
    it (training seed 0), against the 10-minute target of methods.md §9."""
    import torch

    from lscbench import methods
    from lscbench.methods.base import FitContext

    torch.set_num_threads(1)
    p, learner = get_profile(profile), methods.get(method)
    config = learner.config()
    tic = time.perf_counter()
    records = learner.fit(scenario, FitContext(0, 0, p.training_episodes, p.fit_episodes))
    seconds = time.perf_counter() - tic
    last = records[-20:]
    return [
        f"torch {torch.__version__}, 1 thread; {method} at {profile}: {p.training_episodes} train episodes, "
        f"{config.gradient_steps} steps x {config.batch_episodes} episodes",
        f"training: {seconds:.1f} s = {seconds / 60:.2f} min ({seconds / config.gradient_steps:.3f} s/step)   "
        f"(target <= 10 min)",
        f"last 20 steps: train sum_rate {np.mean([r['sum_rate'] for r in last]):.1f} bps/Hz, "
        f"sensing met in {np.mean([r['sensing_ok_share'] for r in last]):.1%} of train episodes",
    ]


DETERMINISTIC = "random,zf-direct,sca-direct,sca"


def bench_jobs(scenario: Scenario, episodes: int, jobs: tuple[int, ...] = (1, 2)) -> list[str]:
    """Wall time of one smoke comparison of the deterministic methods at each ``--jobs``, back to back, and the
    ratio to the first; the comparisons' episodes (timings aside) must agree."""
    from lscbench.harness.api import run

    lines, times, frames = [], [], []
    with tempfile.TemporaryDirectory(prefix="lscbench-bench-") as tmp:
        for n in jobs:
            out = Path(tmp) / f"jobs{n}"
            tic = time.perf_counter()
            results = run(methods=DETERMINISTIC, scenario=scenario, profile="smoke", episodes=episodes, jobs=n,
                          out=out, progress=False)
            times.append(time.perf_counter() - tic)
            if results.errors:
                raise RuntimeError(f"the comparison with --jobs {n} failed in {len(results.errors)} place(s)")
            rows = results.episodes
            frames.append(rows.drop(columns=["wall_s", "decide_ms"]))
            unit_s = unit_seconds(out, rows)
            lines.append(f"--jobs {n}: {times[-1]:8.1f} s   ({times[-1] / times[0]:.3f} x --jobs {jobs[0]}); units: "
                         + ", ".join(f"{k} {v:.1f} s" for k, v in unit_s.items()))
            if n == jobs[0]:
                serial_unit_s = unit_s
    same = all(f.equals(frames[0]) for f in frames[1:])
    lines.append(f"episodes.parquet identical across --jobs (timings aside): {same}")
    workers = jobs[-1]
    floor = best_makespan(list(serial_unit_s.values()), workers)
    lines.append(f"best schedule of the --jobs {jobs[0]} unit times on {workers} workers: {floor:.1f} s = "
                 f"{floor / times[0]:.3f} of the --jobs {jobs[0]} time, a floor on the ratio that no schedule of whole "
                 "units beats (beyond it: each worker's start-up, its imports and first compiles, and the cores' "
                 "contention)")
    lines.append(f"ratio --jobs {jobs[-1]} / --jobs {jobs[0]} = {times[-1] / times[0]:.3f}   (target <= 0.6)")
    return lines


def best_makespan(seconds: list[float], workers: int) -> float:
    """The least wall time (s) in which ``workers`` can run units of these ``seconds`` each, whole and without
    overheads: every assignment is tried (the first unit's worker fixed, by symmetry), or, past a million of them,
    the lower bound max(longest unit, total / workers)."""
    import itertools

    if workers == 1 or len(seconds) <= 1:
        return sum(seconds) if workers == 1 else max(seconds, default=0.0)
    if workers ** (len(seconds) - 1) > 1_000_000:
        return max(max(seconds), sum(seconds) / workers)
    best = float("inf")
    for rest in itertools.product(range(workers), repeat=len(seconds) - 1):
        loads = [0.0] * workers
        for worker, duration in zip((0, *rest), seconds):
            loads[worker] += duration
        best = min(best, max(loads))
    return best


def unit_seconds(out: Path, episodes: pd.DataFrame) -> dict[str, float]:
    """Seconds per unit of one comparison (a method, or a method's block ``method[e]`` of episode e): fit time
    plus the eval episodes' wall time."""
    seconds = {}
    for record in (out / UNITS).glob("*/unit.json"):
        unit = json.loads(record.read_text())
        identity = unit["unit"]
        first, stop = identity.get("block", (0, identity["n_episodes"]))
        rows = episodes[(episodes["method"] == identity["method"]) & episodes["episode"].between(first, stop - 1)]
        name = identity["method"] + (f"[{first}]" if "block" in identity else "")
        seconds[name] = unit["train_s"] + float(rows["wall_s"].sum())
    return dict(sorted(seconds.items()))


ORACLE = "sca"
# methods.md §3: no method beats the oracle by more than 0.1 % on an episode where both are feasible.
LEAD_ALLOWED = 1e-3


def stored_episodes(root: Path) -> pd.DataFrame:
    """The episode rows of every unit stored under ``root`` (``<folder>/units/<unit>/episodes.parquet`` at any
    depth), with ``folder`` (the results folder, relative to ``root``) and the scenario's M
    and T (``n_uavs``, ``n_slots``, read from the unit's slots)."""
    frames = []
    for path in sorted(root.rglob(f"{UNITS}/*/episodes.parquet")):
        rows = pd.read_parquet(path)
        if not len(rows):
            continue
        slots = path.with_name("slots.parquet")
        columns = pq.read_schema(slots).names
        n_uavs = sum(1 for column in columns if column.startswith("u") and column.endswith("_x"))
        frames.append(rows.assign(folder=str(path.parents[2].relative_to(root)), n_uavs=n_uavs,
                                  n_slots=int(pd.read_parquet(slots, columns=["slot"])["slot"].max())))
    if not frames:
        raise ConfigError(f"--results: {root} holds no stored units ({UNITS}/*/episodes.parquet)")
    return pd.concat(frames, ignore_index=True)


def oracle_leads(episodes: pd.DataFrame, oracle: str = ORACLE) -> pd.DataFrame:
    """Every feasible record of another method beside the oracle's feasible record of the same episode in the
    same results folder (folder, scenario and episode hash), with ``oracle_sum_rate`` and ``lead`` =
    R / R_oracle − 1: one row per paired record. Records are paired within a folder because a folder's rows carry
    no profile: the same scenario's learners at two profiles live in two folders, each beside its own oracle."""
    feasible = episodes[episodes["feasible"]]
    keys = ["folder", "scenario_hash", "episode_hash"]
    reference = (feasible[feasible["method"] == oracle].drop_duplicates(keys)
                 [[*keys, "sum_rate"]].rename(columns={"sum_rate": "oracle_sum_rate"}))
    paired = feasible[feasible["method"] != oracle].merge(reference, on=keys)
    return paired.assign(lead=paired["sum_rate"] / paired["oracle_sum_rate"] - 1.0)


def bench_oracle(root: Path, oracle: str = ORACLE) -> list[str]:
    """The oracle's time per episode in each results folder, then, over the episodes where a method and the
    oracle are both feasible, each method's largest lead over the oracle, and the largest of all."""
    episodes = stored_episodes(root)
    lines = [f"results under {root}: {episodes['folder'].nunique()} folders, {len(episodes)} episode records"]
    planned = episodes[episodes["method"] == oracle]
    if not len(planned):
        raise ConfigError(f"--results: {root} holds no records of the oracle {oracle}")
    lines.append(f"{oracle} wall_s per episode (planning and scoring):")
    for (folder, m, t), rows in planned.groupby(["folder", "n_uavs", "n_slots"]):
        seconds = rows["wall_s"]
        lines.append(f"  {folder:<22} M={m} T={t}: median {seconds.median():6.1f} s, max {seconds.max():6.1f} s "
                     f"over {len(rows)} episodes, feasible in {rows['feasible'].mean():.0%}")
    leads = oracle_leads(episodes, oracle)
    lines.append(f"leads over {oracle} on episodes where both are feasible (allowed: {LEAD_ALLOWED:.1%}):")
    for method, rows in leads.groupby("method"):
        top = rows.loc[rows["lead"].idxmax()]
        lines.append(f"  {method:<24} {len(rows):4d} paired, {int((rows['lead'] > LEAD_ALLOWED).sum()):3d} above, "
                     f"mean {rows['lead'].mean():+7.2%}, largest {top['lead']:+7.2%} ({top['folder']} "
                     f"M={top['n_uavs']} T={top['n_slots']}, eval episode {top['episode']}, run {top['run']})")
    if len(leads):
        top = leads.loc[leads["lead"].idxmax()]
        lines.append(f"largest lead over {oracle}: {top['lead']:+.2%} by {top['method']} on {top['folder']} "
                     f"(scenario {top['scenario_hash']}, M={top['n_uavs']}, T={top['n_slots']}), eval episode "
                     f"{top['episode']} run {top['run']}: {top['sum_rate']:.2f} against {top['oracle_sum_rate']:.2f}")
    else:
        lines.append(f"no episode where another method and {oracle} are both feasible")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m lscbench.bench", description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=["env", "solvers", "engine", "train", "jobs", "oracle"],
                        help="which benchmark")
    parser.add_argument("--scenario", default="default")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a field")
    parser.add_argument("--repeats", type=int, default=3, help="env: best of this many timings")
    parser.add_argument("--slots", type=int, default=40, help="solvers: slots timed")
    parser.add_argument("--engine-slots", type=int, default=60,
                        help="engine: train slots sampled (each solved at 4 lambdas and with a target)")
    parser.add_argument("--sca-episodes", type=int, default=2, help="solvers: sca episodes timed")
    parser.add_argument("--train-episodes", type=int, default=3, help="train: deeplsc episodes timed at each omega")
    parser.add_argument("--method", default="deeplsc", choices=["deeplsc", "apg", "apg-hybrid"],
                        help="train: deeplsc (per-episode timings) or an APG method (one whole fit)")
    parser.add_argument("--profile", default="quick", help="train: the budget of an APG method's fit")
    parser.add_argument("--eval-episodes", type=int, default=2, help="jobs: eval episodes of the comparison")
    parser.add_argument("--results", type=Path, default=Path("benchmarks/results"),
                        help="oracle: the folder whose stored units are read, at any depth")
    args = parser.parse_args(argv)
    try:
        check_options(args)
        scenario = scenario_with_overrides(args.scenario, args.set)
        return run_benchmark(args, scenario)
    except ConfigError as exc:
        return report_error(exc)


# The counts a benchmark takes, each at least 1: without a repeat or a slot there is nothing to time.
COUNTED_OPTIONS = ("repeats", "slots", "engine_slots", "sca_episodes", "train_episodes", "eval_episodes")


def check_options(args) -> None:
    """A one-line ``ConfigError`` naming the first option out of its range (harness §4), before any work."""
    for name in COUNTED_OPTIONS:
        if getattr(args, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')}: must be an integer >= 1, got {getattr(args, name)}")
    if args.profile not in PROFILES:
        raise ConfigError(f"--profile: must be one of {', '.join(PROFILES)}, got {args.profile!r}")


def run_benchmark(args, scenario: Scenario) -> int:
    """Print the benchmark ``args.what`` names on ``scenario``; its exit status."""
    m = machine()
    print(f"machine: {m['cpu']}, {m['cpus']} CPUs, {m['platform']}, Python {m['python']}")
    print(f"scenario: {args.scenario} (N={scenario.n_antennas}, M={scenario.n_uavs}, T={scenario.n_slots})")
    if args.what == "solvers":
        lines = bench_solvers(scenario, args.slots, args.sca_episodes)
    elif args.what == "engine":
        lines = engine_lines(scenario, args.engine_slots)
    elif args.what == "jobs":
        lines = bench_jobs(scenario, args.eval_episodes)
    elif args.what == "oracle":
        lines = bench_oracle(args.results)
    elif args.what == "train":
        lines = (bench_train(scenario, (0, 3000), args.train_episodes, total=5000) if args.method == "deeplsc"
                 else bench_train_apg(scenario, args.method, args.profile))
    else:
        lines = env_lines(scenario, args.repeats)
    for line in lines:
        print(line, flush=True)
    return 0


def engine_lines(scenario: Scenario, n_slots: int) -> Iterator[str]:
    """``bench engine``'s lines, each part printed as it finishes: the engine against SDR/SCA on straight-flight
    slots and on slots moved off them, then the multi-start gradient check."""
    for moved_m in (0.0, ENGINE_MOVED_M):
        yield from bench_engine(scenario, n_slots, moved_m)
    yield from bench_gradient_check(scenario, n_slots)


def env_lines(scenario: Scenario, repeats: int) -> Iterator[str]:
    """``bench env``'s lines: each environment's slot-steps/s against the Gymnasium loop's, then SB3 PPO's
    training through the vectorised env where the extra ``rl`` is installed."""
    results = bench_env(scenario, repeats)
    base = results["LSCEnv loop"]
    for name, rate in results.items():
        yield f"{name:<22} {rate:>12,.0f} slot-steps/s   {rate / base:8.1f}x LSCEnv"
    if importlib.util.find_spec("stable_baselines3") is None:
        yield "SB3 PPO: not timed, it needs the optional extra 'rl' (pip install 'lscbench[rl]')"
        return
    yield from bench_sb3_ppo(scenario)


if __name__ == "__main__":
    sys.exit(main())
