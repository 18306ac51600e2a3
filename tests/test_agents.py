"""The learning core: decoding, eq. 16, augmentation, replay, targets, missions, determinism, learning."""

import dataclasses
import json
import math
import os
import shutil
from fractions import Fraction

import numpy as np
import pandas as pd
import pytest
import torch
from scipy import stats

from lscbench import Scenario, make_episodes, methods, regress
from lscbench.agents import SCHEMES, Agent, AgentConfig, load, train_agent
from lscbench.agents.augment import (
    action_index,
    draw_permutations,
    n_permutations,
    non_identity_permutations,
    state_feature_index,
)
from lscbench.agents.networks import SequenceNet, applied_action, soft_update
from lscbench.agents.replay import EpisodeReplay, SequenceBatch, TransitionReplay, augmented
from lscbench.agents.updates import DDPGNets, DDPGSettings, returns_to_go, td_targets
from lscbench.cli import scenario_with_overrides
from lscbench.encoding import decode_action, direct_action_dim, encode_applied_action, encode_state
from lscbench.env import BatchEnv
from lscbench.episodes import Episodes
from lscbench.harness.evaluate import Unit, method_rng, rollout_causal, run_unit
from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.constraints import collided_moves, mission_met
from lscbench.model.reward import RewardConfig, episode_rewards
from lscbench.model.scenario import ConfigError
from lscbench.model.signal import scale_to_power, sensing_snr, sum_rate
from lscbench.profiles import Profile
from solvers.beams import matched_sensing_beam

from conftest import SHARES_SMALL_SMOKE, SMALL_SMOKE, SMALL_SMOKE_REFERENCE, assert_same_rows


def small_scenario() -> Scenario:
    """N = 3, M = 3, T = 8: short episodes, fast updates; the speed keeps the boxes reachable."""
    return Scenario.preset("default").replace(n_antennas=3, n_uavs=3, n_slots=8, uav_speed=50.0)


def played_experience(config: AgentConfig, scenario: Scenario, seed: int = 0):
    agent = Agent(scenario, config, seed)
    episode = make_episodes(scenario, 1, seed=seed, split="train")
    experience, draws, env = agent.play_training_episode(episode)
    return agent, episode, experience, env


def test_applied_action_agrees_with_numpy_decoding_and_blocks_overridden_headings(rng):
    s = small_scenario()
    n_beam = direct_action_dim(s) - s.n_uavs
    y = torch.tensor(rng.uniform(-1, 1, (5, direct_action_dim(s))), requires_grad=True)
    straight = torch.tensor(rng.random((5, s.n_uavs)) < 0.5)
    straight_heading = torch.tensor(rng.uniform(-1, 1, (5, s.n_uavs)))
    out = applied_action(y, straight, straight_heading, n_beam)
    W, headings = decode_action(y.detach().numpy(), s)
    headings = np.where(straight.numpy(), np.pi * straight_heading.numpy(), headings)
    np.testing.assert_allclose(out.detach().numpy(), encode_applied_action(W, headings, s), atol=1e-12)
    out[:, n_beam:].sum().backward()
    np.testing.assert_array_equal(y.grad[:, n_beam:].numpy(), (~straight).numpy().astype(float))


# rate, collided, average SNR (linear), expected reward: the four branches of eq. 16 (δ1 = 20, δ2 = 10).
GAMMA = 10 ** 0.1
EQ16_CASES = [
    (3.5, False, 2.0, 3.5),
    (3.5, True, 2.0, -20.0),
    (3.5, False, 0.5, 3.5 - 10 * (GAMMA - 0.5)),
    (3.5, True, 0.5, -20.0 - 10 * (GAMMA - 0.5)),
]


@pytest.mark.parametrize("rate, collided, snr, expected", EQ16_CASES)
def test_eq16_reward_branches(rate, collided, snr, expected):
    s = Scenario.preset("default")
    T = 4
    rates = np.full(T, rate)
    collisions = np.zeros(T, dtype=bool)
    collisions[2] = collided
    rewards = episode_rewards(rates, collisions, np.full(T, snr), s, RewardConfig())
    assert rewards[2] == pytest.approx(expected, rel=1e-12)
    untouched = 3.5 - max(0.0, 10 * (GAMMA - snr))
    np.testing.assert_allclose(rewards[[0, 1, 3]], untouched, rtol=1e-12)
    db = episode_rewards(rates, collisions, np.full(T, snr), s, RewardConfig(penalty_units="db"))
    assert db[0] == pytest.approx(3.5 - 10 * max(0.0, 1.0 - 10 * np.log10(snr)), rel=1e-12)


def head_on_episode(s: Scenario) -> Episodes:
    """Two UAVs 15 m apart flying at each other in slot 0, and a target 74 m from the GBS, high above it."""
    T = s.n_slots
    target = np.tile([-20.0, 10.0, 70.0], (1, T + 1, 1))
    return Episodes(s, 0, "eval", np.array([0]), np.array([[[0.0, 100.0], [15.0, 100.0]]]),
                    np.array([[[300.0, 100.0], [-285.0, 100.0]]]), target)


@pytest.mark.parametrize("sensing", [True, False])
def test_collision_penalty_goes_to_the_move_that_caused_it(sensing):
    s = Scenario.preset("default").replace(n_uavs=2)
    episode = head_on_episode(s)
    env = BatchEnv(s, episode)
    env.reset()
    for t in range(s.n_slots):
        Hc, hs, _ = env.current_state()
        Wc = np.conj(Hc)
        if sensing:
            Ws = matched_sensing_beam(hs, s.p_max_w)
        else:  # beams with h_s^T w = 0 put no power on the target: SNR = 0
            g = np.conj(hs)[..., :, None]
            Wc = Wc - g * (hs[..., None, :] @ Wc) / np.sum(np.abs(hs) ** 2)
            Ws = np.zeros((1, s.n_antennas, s.n_antennas))
        W = scale_to_power(np.concatenate([Wc, Ws], axis=-1), s.p_max_w)
        headings = np.array([[0.0, np.pi]]) if t == 0 else None
        _, _, _, info = env.step_decoded(W, headings)
    assert env.collided[0].tolist() == [True] + [False] * (s.n_slots - 1)
    np.testing.assert_array_equal(env.collided, collided_moves(env.positions, s.uav_altitude, episode.target,
                                                               s.d_min))
    avg = env.snr[0].mean()
    assert (avg >= s.snr_min_lin) == sensing
    penalty = 10.0 * max(0.0, s.snr_min_lin - avg)
    expected = np.concatenate([[-20.0], env.rate[0, 1:]]) - penalty
    np.testing.assert_allclose(info["slot_rewards"][0], expected, rtol=1e-12)


def test_augmented_episodes_recompute_to_the_same_physics(rng):
    s = small_scenario()
    config = dataclasses.replace(SCHEMES["deeplsc-mission"], noise_var_init=4.0)
    agent, episode, experience, env = played_experience(config, s)
    perms = draw_permutations(s.n_uavs, 3, 1, rng)
    batch = augmented(experience, perms, state_feature_index(perms, s.n_antennas, True),
                      action_index(perms, s.n_antennas))
    assert batch.states.shape[0] == 4
    np.testing.assert_array_equal(batch.states[0], experience.states[0])
    positions, uav_end = env.positions[0], episode.uav_end[0]
    hs = channel_vector(episode.target[0], s)
    for k, perm in enumerate(perms[0], start=1):
        moved = positions[:, perm]
        for t in range(s.n_slots + 1):
            expected = encode_state(uav_channels(moved[t], s), hs[t], moved[t], s, agent.scale, (uav_end[perm], t))
            np.testing.assert_allclose(batch.states[k, t], expected, rtol=1e-6, atol=1e-7)
        W, headings = decode_action(batch.actions[k].astype(float), s)
        np.testing.assert_allclose(W, env.W[0][:, :, np.r_[perm, s.n_uavs:s.n_uavs + s.n_antennas]], atol=1e-6)
        rate = sum_rate(uav_channels(moved[:-1], s), W, s.noise_uav_w)
        snr = sensing_snr(hs[:-1], W, s.noise_gbs_w, s.sensing_gain_lin)
        collided = collided_moves(moved, s.uav_altitude, episode.target[0], s.d_min)
        np.testing.assert_allclose(rate, env.rate[0], rtol=1e-5)
        np.testing.assert_allclose(snr, env.snr[0], rtol=1e-5)
        np.testing.assert_array_equal(collided, env.collided[0])
        rewards = episode_rewards(rate, collided, snr, s, config.reward())
        np.testing.assert_allclose(rewards, batch.rewards[k], rtol=1e-5)
        np.testing.assert_array_equal(batch.straight[k], experience.straight[0][:, perm])
        np.testing.assert_allclose(headings, np.pi * experience.actions[0][:, -s.n_uavs:][:, perm], rtol=1e-6)


def test_lambda_schedule():
    # ⌊(M! − 1) ζ^ω⌋ with ζ = 0.999: 23·0.999 = 22.98, 23·0.999^3000 = 1.14, 23·0.999^3200 = 0.94.
    assert [n_permutations(w, 4, 0.999) for w in (0, 1, 3000, 3200)] == [23, 22, 1, 0]
    assert [n_permutations(w, 2, 0.999) for w in (0, 1)] == [1, 0]
    assert n_permutations(0, 1, 0.999) == 0
    assert n_permutations(500, 5, 0.999) == math.floor(119 * 0.999**500)


def test_permutations_are_distinct_non_identity_and_uniform(rng):
    for m, count in ((3, 5), (4, 23), (4, 7), (5, 40)):
        perms = draw_permutations(m, count, 20, rng)
        assert perms.shape == (20, count, m)
        assert np.all(np.sort(perms, axis=-1) == np.arange(m))
        assert not np.any(np.all(perms == np.arange(m), axis=-1))
        assert all(len({tuple(p) for p in episode}) == count for episode in perms)
    assert len(non_identity_permutations(4)) == 23
    draws = draw_permutations(3, 1, 5000, rng)[:, 0]
    codes = draws[:, 0] * 9 + draws[:, 1] * 3 + draws[:, 2]
    counts = np.unique(codes, return_counts=True)[1]
    assert len(counts) == 5 and stats.chisquare(counts).pvalue > 1e-3


def marked_episode(s: Scenario, mark: int, state_dim: int) -> SequenceBatch:
    """An episode whose every entry encodes (mark, slot), so replayed rows can be traced to their origin."""
    T, A = s.n_slots, direct_action_dim(s)
    slots = np.arange(T + 1, dtype=np.float32)
    last = np.zeros((1, T), dtype=bool)
    last[0, -1] = True
    return SequenceBatch(
        states=np.broadcast_to(1000 * mark + slots[:, None], (1, T + 1, state_dim)).astype(np.float32),
        actions=np.broadcast_to(1000 * mark + slots[:T, None], (1, T, A)).astype(np.float32),
        rewards=(1000 * mark + slots[None, :T]).astype(np.float32),
        last=last,
        straight=np.zeros((1, T + 1, s.n_uavs), dtype=bool),
        straight_heading=np.zeros((1, T + 1, s.n_uavs), dtype=np.float32),
    )


def test_hierarchical_replay_returns_whole_episodes_without_replacement(rng):
    s = small_scenario()
    buffer = EpisodeReplay(5, s.n_slots, 4, direct_action_dim(s), s.n_uavs)
    episodes = [marked_episode(s, k, 4) for k in range(7)]
    for episode in episodes:
        buffer.add(episode)
    everything = buffer.sample(64, rng)
    marks = everything.rewards[:, 0] // 1000
    assert sorted(marks) == [2, 3, 4, 5, 6]  # FIFO: the two oldest are gone, and all five come back once
    for row, mark in enumerate(marks.astype(int)):
        for name, value in episodes[mark]._asdict().items():
            np.testing.assert_array_equal(getattr(everything, name)[row], value[0])
    assert len(set(buffer.sample(3, rng).rewards[:, 0])) == 3


def test_transition_replay_returns_single_transitions(rng):
    s = small_scenario()
    T = s.n_slots
    buffer = TransitionReplay(100, 4, direct_action_dim(s), s.n_uavs)
    for k in range(3):
        buffer.add(marked_episode(s, k, 4))
    assert len(buffer) == 3 * T
    sample = buffer.sample(2 * T, rng)
    assert sample.states.shape == (2 * T, 2, 4) and sample.actions.shape == (2 * T, 1, direct_action_dim(s))
    mark, t = np.divmod(sample.rewards[:, 0], 1000)
    assert len(set(zip(mark, t))) == 2 * T
    np.testing.assert_array_equal(sample.states[:, 0, 0], 1000 * mark + t)
    np.testing.assert_array_equal(sample.states[:, 1, 0], 1000 * mark + t + 1)
    np.testing.assert_array_equal(sample.last[:, 0], t == T - 1)


def test_soft_update_is_a_convex_step():
    generator = torch.Generator().manual_seed(0)
    target, source = SequenceNet(5, 2, 8), SequenceNet(5, 2, 8)
    for net in (target, source):
        for p in net.parameters():
            torch.nn.init.normal_(p, generator=generator)
    before = [p.detach().clone() for p in target.parameters()]
    soft_update(target, source, 0.3)
    for new, old, src in zip(target.parameters(), before, source.parameters()):
        torch.testing.assert_close(new, 0.3 * src + 0.7 * old)


@pytest.mark.parametrize("scheme", ["deeplsc", "deeplsc-cer"])
def test_targets_bootstrap_stepwise_and_end_with_the_last_reward(scheme):
    s = small_scenario()
    agent, _, experience, _ = played_experience(SCHEMES[scheme], s)
    torch.manual_seed(1)
    for p in agent.target_critic.parameters():  # a non-trivial target critic
        p.data.normal_(0.0, 0.3)
    nets = DDPGNets(agent.actor, agent.critic, agent.target_actor, agent.target_critic, None, None)
    episodic = scheme == "deeplsc"
    if not episodic:
        agent.replay.add(experience)
        experience = agent.replay.sample(s.n_slots, np.random.default_rng(0))
    batch = agent.to_tensors(experience)
    z = td_targets(nets, batch, agent.n_beam, DDPGSettings(1.0, 1e-4, 1e-4, "policy", 1.0), episodic)
    last = batch.last.numpy()
    np.testing.assert_array_equal(z.numpy()[last], batch.rewards.numpy()[last])
    # Independent path: the target networks stepped one slot at a time, their hidden state carried along.
    with torch.no_grad():
        for b in range(len(z)):
            h_actor = h_critic = None
            context = range(s.n_slots) if episodic else [1]
            q_at = {}
            for t in context:
                state = batch.states[b : b + 1, t : t + 1]
                y, h_actor = agent.target_actor(state, h_actor)
                a = applied_action(y, batch.straight[b : b + 1, t : t + 1],
                                   batch.straight_heading[b : b + 1, t : t + 1], agent.n_beam)
                q, h_critic = agent.target_critic(torch.cat([state, a], dim=-1), h_critic)
                q_at[t] = float(q)
            for ell in range(batch.actions.shape[1]):
                if not last[b, ell]:
                    expected = float(batch.rewards[b, ell]) + q_at[ell + 1 if episodic else 1]
                    assert float(z[b, ell]) == pytest.approx(expected, rel=1e-5, abs=1e-5)


def test_returns_to_go():
    rewards = torch.tensor([[1.0, -2.0, 3.0, 0.5]])
    torch.testing.assert_close(returns_to_go(rewards), torch.tensor([[2.5, 1.5, 3.5, 0.5]]))


EXPLORING = [name for name, config in SCHEMES.items() if config.algorithm != "apg"]  # APG explores by gradients


@pytest.mark.parametrize("scheme", [name for name in EXPLORING if SCHEMES[name].straight_rule])
def test_missions_hold_under_maximal_exploration_noise(scheme):
    s = Scenario.preset("default")
    wild = dataclasses.replace(SCHEMES[scheme], noise_var_init=1e4, batch_episodes=2)
    agent, records = train_agent(s, wild, make_episodes(s, 3, seed=5, split="train"), seed=5)
    assert all(r["mission_ok"] for r in records)
    method = methods.get(scheme)
    method.agent = agent
    evals = make_episodes(s, 2, seed=5, split="eval")
    for row in range(2):
        positions = rollout_causal(method, s, evals, row, method_rng(5, 0, row)).positions
        assert mission_met(positions, evals.uav_end[row])


def test_conventional_noise_exploration_misses_missions():
    s = Scenario.preset("default")
    wild = dataclasses.replace(SCHEMES["deeplsc-cne"], noise_var_init=1e4, batch_episodes=2)
    _, records = train_agent(s, wild, make_episodes(s, 3, seed=5, split="train"), seed=5)
    assert not any(r["mission_ok"] for r in records)


@SHARES_SMALL_SMOKE
def test_smoke_training_curves_are_deterministic(tmp_path, small_smoke, monkeypatch):
    """The session's small-smoke comparison ran in-process; the same learners in two worker processes (one torch
    thread each) must train and score exactly alike."""
    monkeypatch.setattr(os, "cpu_count", lambda: 2)  # --jobs 2 gives each worker cores // 2 threads: one, as here
    learners = ["deeplsc", "deeplsc-cer", "ac2"]
    comparison = dict(json.loads(SMALL_SMOKE_REFERENCE.read_text())["comparison"], methods=learners)
    out = tmp_path / "jobs2"
    assert not regress.run_comparison(comparison, jobs=2, out=out, progress=False).errors
    # Everything but the wall-clock columns, which time the machine, not the training.
    assert_same_rows(pd.read_parquet(out / "curves.parquet").drop(columns="train_wall_s"),
                     small_smoke.rows_of("curves", learners).drop(columns="train_wall_s"))
    assert_same_rows(pd.read_parquet(out / "episodes.parquet").drop(columns=["wall_s", "decide_ms"]),
                     small_smoke.rows_of("episodes", learners).drop(columns=["wall_s", "decide_ms"]))
    curves = small_smoke.rows_of("curves", learners)
    assert curves["val_sum_rate"].notna().sum() == 60  # 20 checkpoints of each of the 3 smoke runs
    assert curves.groupby("method")["episode"].apply(list).to_dict() == {
        name: list(range(20)) for name in ("ac2", "deeplsc", "deeplsc-cer")
    }
    train = make_episodes(scenario_with_overrides("default", SMALL_SMOKE), 20, seed=0, split="train")
    assert list(curves[curves["method"] == "deeplsc"]["episode_hash"]) == [train.hash(i) for i in range(20)]
    assert curves["mission_ok"].all()


def test_deeplsc_beats_random_on_a_small_scenario():
    """After 300 train episodes, run 0's policy beats random headings. That is a sanity check of one run, not a
    property of every run: on this scenario runs 1, 2 and 3 give 5.93, 1.37 and 4.71 bps/Hz against random's 4.13,
    3.97 and 4.94 (run 0: 5.43 against 3.86), and on the 20-slot scenario it used before (2.2 times the cost)
    run 1 lost too, 5.17 against 7.47."""
    s = Scenario.preset("default").replace(n_uavs=2, n_slots=10, uav_speed=40.0)
    profile = Profile("sanity", training_episodes=300, runs=1, fit_episodes=1)
    learned = run_unit(Unit("deeplsc", 0, s, 8, 0, profile))
    baseline = run_unit(Unit("random", 0, s, 8, 0, profile))
    assert not learned.errors and not baseline.errors
    assert [r["episode_hash"] for r in learned.episodes] == [r["episode_hash"] for r in baseline.episodes]
    learned_rate = np.mean([r["sum_rate"] for r in learned.episodes])
    assert learned_rate > np.mean([r["sum_rate"] for r in baseline.episodes])
    assert all(r["mission_ok"] for r in learned.episodes)


@pytest.mark.parametrize("scheme", ["deeplsc-mission", "ac2"])
def test_saved_agents_load_and_act_identically(tmp_path, scheme):
    s = small_scenario()
    agent, _ = train_agent(s, SCHEMES[scheme], make_episodes(s, 3, seed=2, split="train"), seed=2)
    agent.save(tmp_path / "a", scheme)
    restored = load(tmp_path / "a")
    assert restored.config == agent.config and restored.scenario == s
    assert restored.finished_episodes == 3
    for name, tensor in agent.state_dict().items():
        other = restored.state_dict()[name]
        if isinstance(tensor, dict):
            for key in tensor:
                torch.testing.assert_close(other[key], tensor[key], rtol=0, atol=0)
        else:
            torch.testing.assert_close(other, tensor, rtol=0, atol=0)
    episode = make_episodes(s, 1, seed=3, split="eval")
    hs = channel_vector(episode.target[0], s)
    policies = [a.policy(episode.uav_end[0]) for a in (agent, restored)]
    u = episode.uav_start[0]
    for t in range(s.n_slots):
        (W0, h0), (W1, h1) = (p.act(t, uav_channels(u, s), hs[t], u) for p in policies)
        np.testing.assert_array_equal(W0, W1)
        np.testing.assert_array_equal(h0, h1)
    with pytest.raises(ConfigError, match="agent"):
        load(tmp_path / "missing")
    # A damaged save is refused in one line naming the folder: a field missing from config.json, and weights that
    # hold an object weights_only refuses (torch explains that over many lines).
    broken = tmp_path / "broken"
    shutil.copytree(tmp_path / "a", broken)
    meta = json.loads((broken / "config.json").read_text())
    (broken / "config.json").write_text(json.dumps({k: v for k, v in meta.items() if k != "seed"}))
    with pytest.raises(ConfigError, match=f"^agent: cannot read a saved agent at {broken}: missing 'seed'$"):
        load(broken)
    (broken / "config.json").write_text(json.dumps(meta))
    torch.save({"actor": Fraction(1, 2)}, broken / "weights.pt")
    with pytest.raises(ConfigError, match=f"^agent: cannot read a saved agent at {broken}: ") as refused:
        load(broken)
    assert "\n" not in str(refused.value)


def test_agent_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="^replay: must be one of episode, transition"):
        AgentConfig(replay="prioritised")
    with pytest.raises(ConfigError, match="^batch_episodes: must be an integer >= 1"):
        AgentConfig(batch_episodes=0)
    with pytest.raises(ConfigError, match="^chi_actor: must be in"):
        AgentConfig(chi_actor=2.0)
    with pytest.raises(ConfigError, match="^critic_history: must be one of policy, stored, none"):
        AgentConfig(critic_history="all")
    with pytest.raises(ConfigError, match="^action_space: must be one of direct, span"):
        AgentConfig(action_space="polar")
    with pytest.raises(ConfigError, match="^sensing_attribution: must be one of episode, slot"):
        AgentConfig(sensing_attribution="terminal")
    with pytest.raises(ConfigError, match=r"^reward_scale: must be a number in \(0, inf\)"):
        AgentConfig(reward_scale=0.0)
