"""The safety layer (methods.md §9): it keeps D_min between the UAVs to the end, from the current positions alone."""

import itertools
import os

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import SMALL_SMOKE

from lscbench import Scenario, compare, make_episodes
from lscbench.agents import SCHEMES, Agent
from lscbench.agents.rollout import rollout
from lscbench.env import BatchEnv, LSCEnv, SafetyLayer
from lscbench.model.mobility import (
    move_uavs, must_fly_straight, next_positions, slots_needed, straight_flight_path, straight_heading,
)
from lscbench.episodes import Episodes
from lscbench.model.safety import safe_headings, search_plan, start_plan


def crowded() -> Scenario:
    """Four UAVs in boxes they can cross in a few slots: paths meet often."""
    return Scenario.preset("default").replace(n_uavs=4, n_slots=12, uav_speed=30.0)


def pair_distances(u: np.ndarray) -> np.ndarray:
    """Horizontal distances of the unordered pairs, by loops: (B, M, 2) → (B, M(M−1)/2)."""
    m = u.shape[-2]
    return np.stack([np.linalg.norm(u[:, i] - u[:, j], axis=-1) for i in range(m) for j in range(i + 1, m)], -1)


def straight_home_keeps_apart(u: np.ndarray, u_end: np.ndarray, moves: int, s: Scenario) -> np.ndarray:
    """Whether flying straight home from u (B, M, 2) for ``moves`` slots keeps every pair ≥ D_min: (B,)."""
    return pairs_apart_along(straight_flight_path(u, u_end, moves, s.uav_speed), s)


def pairs_apart_along(path: np.ndarray, s: Scenario) -> np.ndarray:
    """Whether every pair keeps D_min at every slot of path (B, K+1, M, 2), by loops: (B,)."""
    return np.all([pair_distances(path[:, k]) >= s.d_min for k in range(path.shape[1])], axis=(0, 2))


def play(s: Scenario, episodes, proposals, safety: bool) -> BatchEnv:
    """Fly the episodes with headings from ``proposals(t)`` (B, M) and the oracle's perfect beams of zero."""
    env = BatchEnv(s, episodes, safety=safety)
    env.reset()
    W = np.zeros((len(episodes), s.n_antennas, s.n_uavs + s.n_antennas), dtype=complex)
    for t in range(s.n_slots):
        env.step_decoded(W, proposals(t))
    return env


def test_from_a_safe_state_every_episode_ends_without_uav_collisions_and_with_its_mission():
    s = crowded()
    episodes = make_episodes(s, 64, seed=0, split="eval")
    safe_start = straight_home_keeps_apart(episodes.uav_start, episodes.uav_end, s.n_slots, s)
    assert 10 < safe_start.sum() < len(episodes)  # both kinds are in the sample
    rng = np.random.default_rng(0)
    draws = rng.uniform(-np.pi, np.pi, (s.n_slots, len(episodes), s.n_uavs))
    unguarded = play(s, episodes, lambda t: draws[t], safety=False)
    guarded = play(s, episodes, lambda t: draws[t], safety=True)
    # UAV pairs only: the layer cannot see where the target will be.
    uav_hits = lambda env: np.sum([pair_distances(env.positions[:, t]) < s.d_min  # noqa: E731
                                   for t in range(s.n_slots + 1)], axis=(0, 2))
    assert np.any(uav_hits(unguarded)[safe_start] > 0)  # random headings do collide
    assert np.all(uav_hits(guarded)[safe_start] == 0)
    assert uav_hits(guarded).sum() < uav_hits(unguarded).sum()
    np.testing.assert_allclose(guarded.positions[:, -1], episodes.uav_end, atol=1e-6)


def test_from_unsafe_starts_the_searched_plans_keep_every_pair_apart_to_the_end():
    # On the base scenario most straight flights from the start lose D_min (12 of the 16 quick eval episodes),
    # so the layer starts from the search's plan. Steering by the intrusion of straight completions alone (the
    # layer before it had plans) left 4 of these 128 flights with random headings colliding (3 with seed 1),
    # and 5 of the 32 quick eval episodes of the -safe learners; with a safe plan from the start none may.
    s = Scenario.preset("default")
    episodes = make_episodes(s, 16, seed=0, split="eval").select(np.tile(np.arange(16), 8))
    unsafe = ~straight_home_keeps_apart(episodes.uav_start, episodes.uav_end, s.n_slots, s)
    assert unsafe.sum() > len(episodes) / 2
    plans = start_plan(episodes.uav_start, episodes.uav_end, 0, s)
    assert plans.safe.all()
    np.testing.assert_array_equal(plans.safe, pairs_apart_along(plans.path, s))
    draws = np.random.default_rng(0).uniform(-np.pi, np.pi, (s.n_slots, len(episodes), s.n_uavs))
    env = BatchEnv(s, episodes, safety=True)
    env.reset()
    W = np.zeros((len(episodes), s.n_antennas, s.n_uavs + s.n_antennas), dtype=complex)
    for t in range(s.n_slots):
        info = env.step_decoded(W, draws[t])[3]
        assert info["safe"].all(), t
    closest = np.min([pair_distances(env.positions[:, t]).min(-1) for t in range(s.n_slots + 1)], axis=0)
    assert np.all(closest >= s.d_min)
    np.testing.assert_allclose(env.positions[:, -1], episodes.uav_end, atol=1e-6)


def test_a_plan_is_what_its_moves_fly_under_the_rule_and_it_meets_every_mission():
    s = Scenario.preset("default")
    episodes = make_episodes(s, 48, seed=3, split="val")
    drifted = play(s, episodes, lambda k: np.full((48, s.n_uavs), 0.5), safety=False).positions[:, 7]
    for t, u in ((0, episodes.uav_start), (7, drifted)):
        unsafe = ~straight_home_keeps_apart(u, episodes.uav_end, s.n_slots - t, s)
        u_end = episodes.uav_end[unsafe]
        plan = search_plan(u[unsafe], u_end, t, s)
        position = u[unsafe]
        for k in range(s.n_slots - t):
            np.testing.assert_array_equal(plan.path[:, k], position)
            rule = must_fly_straight(position, u_end, t + k, s.n_slots, s.uav_speed)
            assert np.all(plan.straight[:, k][rule])  # where the rule flies a UAV straight, so does the plan
            position, _ = move_uavs(position, u_end, plan.headings[:, k], plan.straight[:, k], s.uav_speed)
        np.testing.assert_array_equal(plan.path[:, -1], position)
        np.testing.assert_allclose(position, u_end, atol=1e-9)
        np.testing.assert_array_equal(plan.safe, pairs_apart_along(plan.path, s))
        assert plan.safe.mean() > 0.9


def test_a_uav_whose_home_lies_on_a_straight_path_waits_for_the_other_to_pass():
    """UAV 1 has no slack: the rule flies it straight along y = 0 from the start, over (0, 0) in slots 10 and 11.
    UAV 0's home is (0, 0), 5 slots away: flying home at once, or on any straight completion, it waits there for
    UAV 1. Only a plan that keeps it away until UAV 1 has passed keeps them apart."""
    s = Scenario.preset("default").replace(n_uavs=2, n_slots=22, uav_speed=10.0, uav_start_box=((-105.0, 0.0),
                                           (0.0, 50.0)), uav_end_box=((0.0, 105.0), (0.0, 0.0)))
    start, end = np.array([[[0.0, 50.0], [-105.0, 0.0]]]), np.array([[[0.0, 0.0], [105.0, 0.0]]])
    target = np.tile([[0.0, -300.0, 100.0]], (1, s.n_slots + 1, 1))
    episodes = Episodes(s, 0, "eval", np.array([0]), start, end, target)
    assert not straight_home_keeps_apart(start, end, s.n_slots, s).any()
    unguarded, guarded = (BatchEnv(s, episodes, safety=safety) for safety in (False, True))
    W = np.zeros((1, s.n_antennas, s.n_uavs + s.n_antennas), dtype=complex)
    for env in (unguarded, guarded):
        env.reset()
        for t in range(s.n_slots):  # both UAVs propose to fly straight home
            env.step_decoded(W, straight_heading(env.positions[:, t], end))
    closest = lambda env: min(pair_distances(env.positions[:, t]).min() for t in range(s.n_slots + 1))  # noqa: E731
    assert closest(unguarded) == pytest.approx(5.0)  # UAV 1 passes 5 m from UAV 0 at home
    assert closest(guarded) >= s.d_min
    np.testing.assert_allclose(guarded.positions[0, -1], end[0], atol=1e-9)
    np.testing.assert_array_equal(guarded.positions[:, :, 1], unguarded.positions[:, :, 1])  # UAV 1 flew straight


def witness_flights(s: Scenario, episodes, rng: np.random.Generator, samples: int = 4000, orders: int = 8):
    """For each episode, a flight under the rule that keeps every pair of UAVs apart, if random search finds one:
    UAV by UAV (in up to ``orders`` orders), the first of ``samples`` random flights that keeps clear of the UAVs
    already fixed, each slot either straight home or a heading scattered around a random one. → the episodes that
    have one, and its headings (E, T, M)."""
    found, headings = [], []
    for b in range(len(episodes)):
        start, end = episodes.uav_start[b], episodes.uav_end[b]
        for order in itertools.islice(itertools.permutations(range(s.n_uavs)), orders):
            fixed = {}
            for m in order:
                u, path, proposal = np.broadcast_to(start[m], (samples, 2)), [], []
                home_share = rng.uniform(0, 1, samples)
                course, wiggle = rng.uniform(-np.pi, np.pi, samples), rng.uniform(0, 1.5, samples)
                for t in range(s.n_slots):
                    home = rng.uniform(0, 1, samples) < home_share
                    heading = np.where(home, straight_heading(u, end[m]), course + wiggle * rng.normal(0, 1, samples))
                    proposal.append(heading)
                    u = next_positions(u, end[m], heading, must_fly_straight(u, end[m], t, s.n_slots, s.uav_speed),
                                       s.uav_speed)
                    path.append(u)
                path = np.stack([np.broadcast_to(start[m], (samples, 2))] + path, axis=1)  # (samples, T+1, 2)
                clear = np.ones(samples, dtype=bool)
                for other, _ in fixed.values():
                    clear &= np.all(np.sum((path - other) ** 2, axis=-1) >= s.d_min**2, axis=-1)
                if not clear.any():
                    break
                first = np.flatnonzero(clear)[0]
                fixed[m] = (path[first], np.stack(proposal, axis=1)[first])
            else:
                found.append(b)
                headings.append(np.stack([fixed[m][1] for m in range(s.n_uavs)], axis=-1))
                break
    return np.array(found), np.array(headings)


def test_a_flight_that_keeps_every_pair_apart_stays_apart_through_the_layer_where_its_search_failed():
    """The layer must never turn a collision-free flight into a colliding one. Five UAVs start in a 35 m box and
    end in one 80 m east; from the start of 4 of these 24 episodes the search finds no safe plan, and random search
    finds a collision-free flight for 3 of them. Holding no safe plan, the layer searched again only from the
    current positions each slot and, steering by intrusion, flew one of the 3 into a collision; a plan searched
    from where the proposal leads keeps it."""
    s = Scenario.preset("default").replace(n_uavs=5, n_slots=13, uav_speed=10.0, uav_start_box=((0.0, 35.0),
                                           (0.0, 35.0)), uav_end_box=((80.0, 115.0), (0.0, 35.0)))
    episodes = make_episodes(s, 24, seed=0, split="eval")
    hard = episodes.select(np.flatnonzero(~start_plan(episodes.uav_start, episodes.uav_end, 0, s).safe))
    found, witness = witness_flights(s, hard, np.random.default_rng(0), samples=2000)
    assert len(found) >= 3
    witnessed = hard.select(found)
    for safety in (False, True):
        env = play(s, witnessed, lambda t: witness[:, t], safety=safety)
        assert pairs_apart_along(env.positions, s).all()
        np.testing.assert_allclose(env.positions[:, -1], witnessed.uav_end, atol=1e-9)


def test_every_safe_variant_flies_under_the_straight_flight_rule():
    """The layer keeps missions reachable through the rule; guarding a method that flies without it (deeplsc-cne)
    missed the mission in every eval episode."""
    from lscbench import methods

    safe = [name for name in methods.names() if name.endswith("-safe")]
    assert "deeplsc-safe" in safe and "deeplsc-cne-safe" not in safe
    assert all(methods.get(name).straight_rule for name in safe)


def test_a_proposal_that_is_the_plans_own_move_is_kept_and_not_counted_as_replaced():
    """Proposing the layer's own plan, move by move, flies the plan and replaces nothing. The plan's next move is
    one of the layer's candidates; where it won as that candidate, the proposal it equals was flagged as replaced
    (and lost its gradient in the torch rollout)."""
    s = Scenario.preset("default")
    episodes = make_episodes(s, 16, seed=0, split="eval")
    u, u_end = episodes.uav_start.copy(), episodes.uav_end
    plan = start_plan(u, u_end, 0, s)
    heading_moves = 0
    for t in range(s.n_slots):
        rule = must_fly_straight(u, u_end, t, s.n_slots, s.uav_speed)
        proposal = np.where(plan.straight[:, 0], straight_heading(u, u_end), plan.headings[:, 0])
        move = safe_headings(u, u_end, proposal, rule, t, s, plan)
        own = ~plan.straight[:, 0] & ~rule  # the UAVs whose plan flies its proposed heading
        assert not move.changed[own].any()
        np.testing.assert_array_equal(move.headings[own], proposal[own])
        heading_moves += int(own.sum())
        u, _ = move_uavs(u, u_end, move.headings, move.straight, s.uav_speed)
        np.testing.assert_array_equal(u[own], plan.path[:, 1][own])  # where the plan turns, it is flown as made
        plan = move.plan
    assert heading_moves > 0 and plan.safe.all()


def test_a_proposal_a_little_off_the_plan_is_mostly_kept_and_every_pair_stays_apart():
    """Proposals 0.02 rad off the plan's moves: their straight completions often lose D_min, while the plan's
    later moves flown from where they lead seldom do, so the layer keeps most of them."""
    s = Scenario.preset("default")
    episodes = make_episodes(s, 16, seed=0, split="eval")
    u, u_end = episodes.uav_start.copy(), episodes.uav_end
    plan = start_plan(u, u_end, 0, s)
    path, free, replaced = [u], 0, 0
    for t in range(s.n_slots):
        rule = must_fly_straight(u, u_end, t, s.n_slots, s.uav_speed)
        proposal = np.where(plan.straight[:, 0], straight_heading(u, u_end), plan.headings[:, 0]) + 0.02
        move = safe_headings(u, u_end, proposal, rule, t, s, plan)
        free, replaced = free + int((~rule).sum()), replaced + int(move.changed.sum())
        u, _ = move_uavs(u, u_end, move.headings, move.straight, s.uav_speed)
        path.append(u)
        plan = move.plan
    assert pairs_apart_along(np.stack(path, axis=1), s).all()
    np.testing.assert_allclose(u, u_end, atol=1e-9)
    assert replaced <= 0.05 * free, (replaced, free)


def test_the_torch_rollout_and_the_gymnasium_wrapper_agree_with_batch_env_step_for_step():
    s = crowded()
    agent = Agent(s, SCHEMES["apg"], 0)
    episodes = make_episodes(s, 8, seed=2, split="eval")
    with torch.no_grad():
        played = rollout(agent.actor, s, episodes, formulation=SCHEMES["apg"].formulation(), safety=True)
    env = BatchEnv(s, episodes, formulation=SCHEMES["apg"].formulation(), safety=True)
    wrapped = SafetyLayer(LSCEnv(s))
    obs, hidden = env.reset(), None
    single = wrapped.reset(options={"episode": (episodes, 0)})[0]
    changed = 0
    for t in range(s.n_slots):
        np.testing.assert_array_equal(single, obs[0])
        y, hidden = agent.actor_step(obs, hidden)
        obs, _, _, info = env.step(y)
        single, _, _, _, single_info = wrapped.step(y[0])
        np.testing.assert_array_equal(single_info["safety_changed"], info["safety_changed"][0])
        np.testing.assert_allclose(played.positions[:, t + 1].numpy(), env.positions[:, t + 1], rtol=0, atol=1e-9)
        changed += info["safety_changed"].sum()
    assert changed > 0  # the layer did act
    np.testing.assert_array_equal(wrapped.unwrapped.core.positions[0], env.positions[0])


def test_a_replaced_heading_passes_no_gradient_and_a_kept_one_does():
    s = crowded()
    agent = Agent(s, SCHEMES["apg"], 0)
    episodes = make_episodes(s, 64, seed=2, split="eval")
    played = rollout(agent.actor, s, episodes, formulation=SCHEMES["apg"].formulation(), safety=True)
    env = BatchEnv(s, episodes, formulation=SCHEMES["apg"].formulation(), safety=True)
    y, _ = agent.actor_step(env.reset(), None)
    info = env.step(y)[3]
    replaced = info["safety_changed"]  # slot 0: u(1) depends on the slot's heading alone, u(0) is given
    assert replaced.any() and (~replaced & ~info["straight"]).any()
    params = list(agent.actor.parameters())

    def gradient(b, m):
        grads = torch.autograd.grad(played.positions[b, 1, m].sum(), params, allow_unused=True, retain_graph=True)
        return sum(float(g.abs().sum()) for g in grads if g is not None)

    assert all(gradient(b, m) == 0 for b, m in np.argwhere(replaced))
    assert all(gradient(b, m) > 0 for b, m in np.argwhere(~replaced & ~info["straight"])[:5])


def test_deeplsc_safe_trains_and_scores_alike_in_process_and_in_worker_processes(tmp_path, monkeypatch):
    """A learner through the layer is deterministic for a given seed and --jobs (each worker one torch thread):
    the small-smoke scenario's deeplsc-safe, in-process and in a pool of two, gives the same curves and records."""
    monkeypatch.setattr(os, "cpu_count", lambda: 2)  # --jobs 2 gives each worker cores // 2 threads: one, as here
    tables = {}
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}"
        argv = ["--methods", "deeplsc-safe,random-safe", "--profile", "smoke", "--episodes", "2", "--seed", "0",
                "--jobs", str(jobs), "--out", str(out), *[a for item in SMALL_SMOKE for a in ("--set", item)]]
        assert compare.main(argv) == 0
        tables[jobs] = [pd.read_parquet(out / f"{name}.parquet").drop(columns=varying, errors="ignore")
                        for name, varying in (("curves", ["train_wall_s"]), ("episodes", ["wall_s", "decide_ms"]))]
    for one, two in zip(tables[1], tables[2]):
        pd.testing.assert_frame_equal(one, two)
    episodes = tables[1][1]
    assert episodes["safety"].all() and (episodes["n_collisions"] == 0).all()
