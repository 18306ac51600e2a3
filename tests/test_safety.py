"""The safety layer (methods.md §9): it keeps D_min between the UAVs to the end, from the current positions alone."""

import numpy as np
import pandas as pd
import torch
from conftest import SMALL_SMOKE

from lscbench import Scenario, compare, make_episodes
from lscbench.agents import SCHEMES, Agent
from lscbench.agents.rollout import rollout
from lscbench.env import BatchEnv, LSCEnv, SafetyLayer
from lscbench.model.mobility import move_uavs, must_fly_straight, slots_needed, straight_flight_path
from lscbench.model.safety import safe_headings


def crowded() -> Scenario:
    """Four UAVs in boxes they can cross in a few slots: paths meet often."""
    return Scenario.preset("default").replace(n_uavs=4, n_slots=12, uav_speed=30.0)


def pair_distances(u: np.ndarray) -> np.ndarray:
    """Horizontal distances of the unordered pairs, by loops: (B, M, 2) → (B, M(M−1)/2)."""
    m = u.shape[-2]
    return np.stack([np.linalg.norm(u[:, i] - u[:, j], axis=-1) for i in range(m) for j in range(i + 1, m)], -1)


def straight_home_keeps_apart(u: np.ndarray, u_end: np.ndarray, moves: int, s: Scenario) -> np.ndarray:
    """Whether flying straight home from u (B, M, 2) for ``moves`` slots keeps every pair ≥ D_min: (B,)."""
    path = straight_flight_path(u, u_end, moves, s.uav_speed)
    return np.all(np.stack([pair_distances(path[:, k]) for k in range(moves + 1)]) >= s.d_min, axis=(0, 2))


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


def test_from_unsafe_starts_it_steers_the_uavs_back_to_safe_states_while_they_can_turn():
    # On the base scenario most straight flights from the start lose D_min, so no move is safe at first and the
    # layer's fallback decides whether the UAVs get apart before the straight-flight rule takes them over. Breaking
    # ties by the count of lost separations left 5 of these 86 episodes colliding; the intrusion leaves none.
    s = Scenario.preset("default")
    episodes = make_episodes(s, 128, seed=2, split="val")
    unsafe = ~straight_home_keeps_apart(episodes.uav_start, episodes.uav_end, s.n_slots, s)
    assert unsafe.sum() > len(episodes) / 2
    draws = np.random.default_rng(0).uniform(-np.pi, np.pi, (s.n_slots, len(episodes), s.n_uavs))
    guarded = play(s, episodes, lambda t: draws[t], safety=True)
    closest = np.min([pair_distances(guarded.positions[:, t]).min(-1) for t in range(s.n_slots + 1)], axis=0)
    assert np.mean(closest[unsafe] < s.d_min) <= 0.02
    np.testing.assert_allclose(guarded.positions[:, -1], episodes.uav_end, atol=1e-6)


def test_it_keeps_every_proposal_that_leads_to_a_safe_state_and_moves_only_to_safe_ones():
    s = crowded()
    rng = np.random.default_rng(1)
    episodes = make_episodes(s, 200, seed=1, split="train")
    draws = rng.uniform(-np.pi, np.pi, (s.n_slots, len(episodes), s.n_uavs))
    flown = play(s, episodes, lambda t: draws[t], safety=False).positions  # states the rule keeps reachable
    for t in (0, 5, 9):
        u = flown[:, t]
        proposal = rng.uniform(-np.pi, np.pi, (len(episodes), s.n_uavs))
        rule = must_fly_straight(u, episodes.uav_end, t, s.n_slots, s.uav_speed)
        move = safe_headings(u, episodes.uav_end, proposal, rule, t, s)
        proposed, _ = move_uavs(u, episodes.uav_end, proposal, rule, s.uav_speed)
        kept = straight_home_keeps_apart(proposed, episodes.uav_end, s.n_slots - t - 1, s)
        assert kept.any() and not kept.all()
        assert not move.changed[kept].any()
        np.testing.assert_array_equal(move.headings[kept], proposal[kept])
        np.testing.assert_array_equal(move.straight[kept], rule[kept])
        assert move.changed[~kept & move.safe].any(axis=-1).all()  # a safe move it found is another move
        assert not move.changed[rule].any() and move.straight[rule].all()  # the rule's UAVs are left to it
        moved, _ = move_uavs(u, episodes.uav_end, move.headings, move.straight, s.uav_speed)
        np.testing.assert_array_equal(move.safe, straight_home_keeps_apart(moved, episodes.uav_end,
                                                                           s.n_slots - t - 1, s))
        now_safe = straight_home_keeps_apart(u, episodes.uav_end, s.n_slots - t, s)
        assert now_safe.any() and move.safe[now_safe].all()  # from a safe state a safe move exists, and is found
        # Missions stay reachable: every UAV can still reach home in the slots left.
        assert np.all(slots_needed(moved, episodes.uav_end, s.uav_speed) <= s.n_slots - t - 1)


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


def test_deeplsc_safe_trains_and_scores_alike_in_process_and_in_worker_processes(tmp_path):
    """A learner through the layer is deterministic for a given seed and --jobs (each worker one torch thread):
    the small-smoke scenario's deeplsc-safe, in-process and in a pool of two, gives the same curves and records."""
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
