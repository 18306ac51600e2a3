"""The DDPG/AC2 core on problems with known answers (issue: DRL given a fair shot): the critic fits Monte-Carlo
returns, the actor climbs a known Q, DDPG and AC2 solve a beamforming bandit whose optimum is the matched beam;
and the pieces that had no test: the noise schedule, Λ(ω) copies in a replayed batch, and the observation that
training and evaluation feed the actor."""

import numpy as np
import pytest
import torch
from torch import nn

from lscbench import Scenario, make_episodes
from lscbench.agents import Agent, AgentConfig, train_agent
from lscbench.agents.augment import n_permutations
from lscbench.agents.networks import applied_action, soft_update
from lscbench.agents.updates import DDPGNets, DDPGSettings, actor_update, critic_update, returns_to_go
from lscbench.encoding import direct_action_dim
from lscbench.model.channel import uav_channels


def small_scenario() -> Scenario:
    return Scenario.preset("default").replace(n_antennas=3, n_uavs=3, n_slots=8, uav_speed=50.0)


def test_critic_fits_monte_carlo_returns():
    """Fitted Q iteration (χ_c = 1) on one episode played by the target actor converges to Σ_{τ≥t} r_τ: a target
    built from the wrong slot (S_t for S_{t+1}, or a bootstrap past the end) would converge elsewhere.

    The critic is the memoryless one with the time feature: the paper's GRU critic without it fails this on some
    seeds (it settles at a constant, the least-squares fixed point of a critic blind to t).
    """
    s = small_scenario()
    scale = 0.05
    config = AgentConfig(augment=False, hidden=32, lr_critic=1e-3, noise_var_init=1e-14, reward_scale=scale,
                         time_feature=True, critic_history="none")
    settings = DDPGSettings(gamma=1.0, chi_actor=0.0, chi_critic=1.0, critic_history="none", reward_scale=scale)
    for seed in (0, 1):
        agent = Agent(s, config, seed)
        experience, _, _ = agent.play_training_episode(make_episodes(s, 1, seed=seed, split="train"))
        batch = agent.to_tensors(experience)
        nets = DDPGNets(agent.actor, agent.critic, agent.target_actor, agent.target_critic, agent.actor_optimiser,
                        agent.critic_optimiser)
        for _ in range(2000):  # ddpg_update's critic half: its actor step changes neither critic nor targets
            critic_update(nets, batch, agent.n_beam, settings, episodic=True)
            soft_update(nets.target_critic, nets.critic, settings.chi_critic)
        with torch.no_grad():
            q = agent.critic.value_each_slot(batch.states[:, : s.n_slots], batch.actions)[0].numpy()
        returns = np.cumsum(scale * experience.rewards[0][::-1])[::-1]  # by hand, not by returns_to_go
        np.testing.assert_allclose(returns_to_go(batch.rewards)[0].numpy() * scale, returns, rtol=1e-5)
        np.testing.assert_allclose(q, returns, atol=0.05 * np.ptp(returns))


class KnownQ(nn.Module):
    """Q(S, A) = ⟨A_beams, u⟩ − ‖A_headings − c‖²: maximised by the unit beam part u and headings c."""

    def __init__(self, u: torch.Tensor, c: float, n_beam: int) -> None:
        super().__init__()
        self.u, self.c, self.n_beam = u, c, n_beam

    def value(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        beams, headings = actions[..., : self.n_beam], actions[..., self.n_beam :]
        return beams @ self.u - (headings - self.c).square().sum(-1)


def test_actor_climbs_a_known_q(rng):
    s = small_scenario()
    agent = Agent(s, AgentConfig(augment=False, hidden=32, noise_var_init=1e-14), 0)
    experience, _, _ = agent.play_training_episode(make_episodes(s, 1, seed=1, split="train"))
    batch = agent.to_tensors(experience)
    batch = batch._replace(straight=torch.zeros_like(batch.straight))  # every heading free
    u = torch.tensor(rng.standard_normal(agent.n_beam), dtype=torch.float32)
    u = u / u.norm()
    critic = KnownQ(u, 0.3, agent.n_beam)
    optimiser = torch.optim.Adam(agent.actor.parameters(), lr=3e-3)
    for _ in range(400):
        actor_update(agent.actor, critic, optimiser, batch, agent.n_beam, "policy")
    with torch.no_grad():
        y = agent.actor(batch.states[:, : s.n_slots])[0]
        applied = applied_action(y, batch.straight[:, : s.n_slots], batch.straight_heading[:, : s.n_slots],
                                 agent.n_beam)
    assert torch.all(applied[..., : agent.n_beam] @ u > 0.98)
    torch.testing.assert_close(applied[..., agent.n_beam :], torch.full_like(applied[..., agent.n_beam :], 0.3),
                               atol=0.03, rtol=0)


def bandit_scenario() -> Scenario:
    """One UAV, N = 3, and no sensing charge (δ2 = 0 in the config): the matched beam at full power is optimal,
    W_s = 0, and with γ = 0 every slot is a one-slot bandit (the beams do not change what comes next)."""
    return Scenario.preset("default").replace(n_uavs=1, n_antennas=3, n_slots=2, uav_speed=200.0)


def share_of_capacity(agent: Agent, s: Scenario) -> tuple[float, float]:
    """Sum-rate over capacity, log2(1 + P_max ‖h‖²/σ²) at the flown positions, on 64 eval episodes: the mean, and
    the 5th percentile of the 128 slots' shares.

    The percentile, not the worst slot, keeps a bandit solved on average only from passing: the worst slot is a
    tail that moves with the CPU's floating-point path (DDPG's, at seeds 0, 1, 2: 0.73, 0.78, 0.83 on an AMD EPYC
    with AVX2, whose 5th percentiles were 0.94, 0.94, 0.95, with 1200 episodes of 4 updates; with the 1000 of 3
    that the test trains, seeds 0 and 1 give means 0.961 and 0.958 and 5th percentiles 0.942 and 0.942 on an Intel
    Xeon)."""
    episodes = make_episodes(s, 64, seed=0, split="eval")
    env = agent.make_env(episodes)
    obs, hidden = env.reset(), None
    for _ in range(s.n_slots):
        y, hidden = agent.actor_step(obs, hidden)
        obs, _, _, _ = env.step(y)
    h = uav_channels(env.positions[:, :-1], s)[..., 0]
    capacity = np.log2(1.0 + s.p_max_w * np.sum(np.abs(h) ** 2, axis=-1) / s.noise_uav_w)
    return float(env.rate.sum() / capacity.sum()), float(np.quantile(env.rate / capacity, 0.05))


BANDIT_DDPG = AgentConfig(augment=False, delta2=0.0, gamma=0.0, critic_history="none", hidden=64, lr_actor=1e-3,
                          lr_critic=3e-3, noise_var_init=0.1, noise_decay_rate=0.995, updates_per_episode=3,
                          chi_actor=0.05, chi_critic=0.05, reward_scale=0.1)


def test_ddpg_solves_the_beamforming_bandit():
    s = bandit_scenario()
    untrained = Agent(s, BANDIT_DDPG, 0)
    assert share_of_capacity(untrained, s)[0] < 0.75  # the bar is not met by chance
    agent, _ = train_agent(s, BANDIT_DDPG, make_episodes(s, 1000, seed=0, split="train"), 0)
    mean, low = share_of_capacity(agent, s)
    assert mean >= 0.95 and low >= 0.9


def test_ac2_solves_the_beamforming_bandit():
    """On-policy REINFORCE with a baseline needs more episodes, and the span parametrisation: with W's 24 entries
    it stalls near 83 % of capacity at 5000 episodes (18 of them are W_s, which must go to zero).

    Under a constant step the policy keeps moving around the optimum, so the shares wander by a few percent from
    one checkpoint to the next. At seed 0 (Intel Xeon, one thread), every 500 episodes from 500: means 0.864,
    0.927, 0.986, 0.982, 0.976, 0.942, 0.949, 0.974, 0.986, 0.978 with 5th percentiles 0.706, 0.836, 0.967,
    0.970, 0.957, 0.894, 0.875, 0.948, 0.971, 0.949; the test trains 2000 (it trained 5000: the same bars, met
    by a smaller margin there)."""
    s = bandit_scenario()
    config = AgentConfig(algorithm="ac2", augment=False, delta2=0.0, hidden=32, lr_actor=1e-3, lr_critic=3e-3,
                         noise_var_init=0.01, reward_scale=0.1, action_space="span")
    agent, _ = train_agent(s, config, make_episodes(s, 2000, seed=0, split="train"), 0)
    mean, low = share_of_capacity(agent, s)
    assert mean >= 0.95 and low >= 0.9


def test_noise_schedule_follows_the_config(rng):
    s = small_scenario()
    zeros = np.zeros((4000, direct_action_dim(s)))
    for decay in ("episode", "slot"):
        agent = Agent(s, AgentConfig(noise_var_init=0.5, noise_decay_rate=0.9, noise_decay=decay), 0)
        for k in (0, 3, 10):
            agent.finished_episodes, agent.finished_slots = (k, 7) if decay == "episode" else (7, k)
            draws = agent.explore(zeros)
            assert np.var(draws) == pytest.approx(0.5 * 0.9**k, rel=0.03)
    relative = Agent(s, AgentConfig(noise_var_init=0.04, noise_relative=True), 0)
    y = np.zeros((4000, direct_action_dim(s)))
    y[:, : relative.n_beam] = 0.05 * rng.choice([-1.0, 1.0], size=(4000, relative.n_beam))  # rms 0.05
    d = relative.explore(y) - y
    assert np.std(d[:, : relative.n_beam]) == pytest.approx(0.2 * 0.05, rel=0.03)
    assert np.std(d[:, relative.n_beam :]) == pytest.approx(0.2, rel=0.03)
    agent = Agent(s, AgentConfig(noise_var_init=0.9, batch_episodes=2), 0)
    records = [agent.train_episode(e) for e in (make_episodes(s, 3, seed=0, split="train").select([i])
                                                 for i in range(3))]
    assert [r["noise_var"] for r in records] == pytest.approx([0.9, 0.9 * 0.999, 0.9 * 0.999**2], rel=1e-12)


@pytest.mark.parametrize("omega", [0, 300, 3000])
def test_replayed_batches_hold_lambda_permuted_copies(omega):
    s = small_scenario()
    agent = Agent(s, AgentConfig(batch_episodes=4), 0)
    for row in range(6):
        agent.replay.add(agent.play_training_episode(make_episodes(s, 6, seed=0, split="train").select([row]))[0])
    agent.finished_episodes = omega
    batch, copies = agent.replay_batch()
    assert copies == n_permutations(omega, 3, 0.999) == {0: 5, 300: 3, 3000: 0}[omega]
    assert len(batch.rewards) == 4 * (1 + copies)
    positions = slice(2 * 3 * 3 + 2 * 9, 2 * 3 * 3 + 2 * 9 + 6)  # the U(t) block of the state
    for b in range(4):
        original = batch.states[b, :, positions].reshape(-1, 3, 2)
        seen = {original.tobytes()}
        for j in range(copies):
            k = 4 + b * copies + j
            np.testing.assert_array_equal(batch.rewards[k], batch.rewards[b])
            copy = batch.states[k, :, positions].reshape(-1, 3, 2)
            perm = [int(np.flatnonzero(np.all(original[0] == row, axis=-1))[0]) for row in copy[0]]
            np.testing.assert_array_equal(copy, original[:, perm])
            seen.add(copy.tobytes())
        assert len(seen) == 1 + copies  # distinct, and none is the original


@pytest.mark.parametrize("options", [{}, {"observe_mission": True}, {"time_feature": True},
                                     {"action_space": "span", "time_feature": True}])
def test_training_and_evaluation_feed_the_actor_the_same_observations(options, monkeypatch):
    s = small_scenario()
    agent = Agent(s, AgentConfig(noise_var_init=0.3, **options), 0)
    episode = make_episodes(s, 1, seed=2, split="train")
    experience, draws, env = agent.play_training_episode(episode)
    seen = []

    def replay_draw(obs, hidden):
        seen.append(obs)
        return draws[:, len(seen) - 1], hidden

    monkeypatch.setattr(agent, "actor_step", replay_draw)
    policy = agent.policy(episode.uav_end[0])
    for t in range(s.n_slots):
        u = env.positions[0, t]
        Hc = uav_channels(u, s)
        W, headings = policy.act(t, Hc, env._hs[0, t], u)
        np.testing.assert_array_equal(seen[t][0], experience.states[0, t])
        np.testing.assert_allclose(W, env.W[0, t], rtol=1e-12, atol=1e-15)
        free = ~experience.straight[0, t]
        np.testing.assert_allclose(np.angle(np.exp(1j * headings[free])), env.headings[0, t][free], atol=1e-12)


@pytest.mark.parametrize("name", ["deeplsc-w", "apg"])
def test_val_checkpoints_score_the_policy_without_changing_its_training(name, monkeypatch):
    from lscbench import methods
    from lscbench.harness.evaluate import method_rng, rollout_causal, score_trajectory
    from lscbench.methods import learning
    from lscbench.methods.base import FitContext

    s = small_scenario()
    if name == "apg":  # 8 gradient steps of 4 episodes each
        monkeypatch.setattr(methods.get(name).__class__, "config",
                            classmethod(lambda cls: AgentConfig(algorithm="apg", gradient_steps=8, batch_episodes=4)))
    context = FitContext(run=1, training_seed=3, training_episodes=8)  # base seed 2
    scored = methods.get(name)
    records = scored.fit(s, context)
    monkeypatch.setattr(learning.ValCurve, "__call__", lambda self, agent, finished: None)  # no scoring
    plain = methods.get(name).fit(s, context)
    for a, b in zip(records, plain, strict=True):  # scoring on val must leave the training records unchanged
        assert a["sum_rate"] == b["sum_rate"] and a["sensing_snr_db"] == b["sensing_snr_db"]
    assert not any("val_sum_rate" in r for r in plain)
    points = [r for r in records if "val_sum_rate" in r]
    steps = max(1, len(records) // learning.VAL_CHECKPOINTS)
    index = "gradient_step" if name == "apg" else "episode"  # a record is a step of APG's, an episode of DDPG's
    assert [r[index] + 1 for r in points] == list(range(steps, len(records) + 1, steps))
    per_record = 4 if name == "apg" else 1
    assert [r["val_after_episodes"] for r in points] == [(r[index] + 1) * per_record for r in points]
    assert [r["episode"] + 1 for r in points] == [r["val_after_episodes"] for r in points]  # episodes simulated
    walls = [r["train_wall_s"] for r in points]
    assert all(w > 0 for w in walls) and walls == sorted(walls)
    # The last checkpoint scored the trained policy: the harness's slot-by-slot causal rollout of the fitted
    # method on the same val episodes (base seed) must give the same mean sum-rate and sensing share.
    val = make_episodes(s, learning.VAL_EPISODES, seed=2, split="val")
    rates, sensed = [], []
    for row in range(len(val)):
        done = rollout_causal(scored, s, val, row, method_rng(2, 1, row))
        positions, W = done.positions, done.W
        record, _ = score_trajectory(s, val, row, positions, W)
        rates.append(record["sum_rate"])
        sensed.append(record["sensing_ok"])
    assert points[-1]["val_sum_rate"] == pytest.approx(np.mean(rates), rel=1e-5)
    assert points[-1]["val_sensing_ok"] == pytest.approx(np.mean(sensed))
