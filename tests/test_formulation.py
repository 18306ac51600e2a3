"""The formulation options of the environment (methods.md §9): span beams, per-slot sensing charge, time feature;
``BatchEnv`` options and Gymnasium wrappers held to each other, and augmentation of span actions."""

import dataclasses
import warnings

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from lscbench import Scenario, make_episodes
from lscbench.agents import Agent, AgentConfig
from lscbench.agents.augment import action_index, draw_permutations, state_feature_index
from lscbench.agents.replay import augmented
from lscbench.encoding import Formulation, direct_action_dim, span_action_dim, span_basis, span_to_direct, state_scale
from lscbench.env import BatchEnv, LSCEnv, RecordEpisodes, TimeFeature, with_options
from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.constraints import collided_moves
from lscbench.model.reward import RewardConfig
from lscbench.model.signal import received_gains, sensing_snr, sum_rate, total_power

from conftest import random_complex


def identity_coefficients(s: Scenario, batch: int) -> np.ndarray:
    """Span action with C = I: stream m on UAV m's matched beam, the sensing stream on the target's."""
    m = s.n_uavs
    y = np.zeros((batch, span_action_dim(s)))
    y[:, : (m + 1) ** 2] = np.eye(m + 1).ravel()
    return y


def test_identity_span_coefficients_give_matched_beams_at_full_power(rng):
    s = Scenario.preset("default")
    Hc, hs = random_complex(rng, (5, s.n_antennas, s.n_uavs)), random_complex(rng, (5, s.n_antennas))
    W, _ = Formulation(action_space="span").decode(identity_coefficients(s, 5), Hc, hs, s)
    np.testing.assert_allclose(total_power(W), s.p_max_w, rtol=1e-12)
    gains = received_gains(Hc, W)  # |h_m^T w_k|²
    norms2 = np.sum(np.abs(W) ** 2, axis=-2)
    for m in range(s.n_uavs):  # Cauchy–Schwarz holds with equality for a matched beam
        np.testing.assert_allclose(gains[:, m, m], np.sum(np.abs(Hc[..., m]) ** 2, -1) * norms2[:, m], rtol=1e-10)
    sensing = np.abs(np.einsum("bn,bn->b", hs, W[..., s.n_uavs])) ** 2
    np.testing.assert_allclose(sensing, np.sum(np.abs(hs) ** 2, -1) * norms2[:, s.n_uavs], rtol=1e-10)
    assert np.all(norms2[:, s.n_uavs + 1 :] == 0)  # the sensing stream is rank one


def test_span_beams_lie_in_the_channel_span_and_agree_on_torch(rng):
    s = Scenario.preset("default")
    Hc, hs = random_complex(rng, (4, s.n_antennas, s.n_uavs)), random_complex(rng, (4, s.n_antennas))
    y = rng.uniform(-1, 1, (4, span_action_dim(s)))
    W, headings = Formulation(action_space="span").decode(y, Hc, hs, s)
    basis = span_basis(Hc, hs)
    projector = basis @ np.linalg.pinv(basis)
    np.testing.assert_allclose(projector @ W, W, atol=1e-12 * np.abs(W).max())
    np.testing.assert_allclose(headings, np.pi * y[:, -s.n_uavs :], rtol=1e-12)
    direct = span_to_direct(y, Hc, hs, s)
    assert np.all(np.abs(direct) <= 1.0 + 1e-12)
    on_torch = span_to_direct(torch.tensor(y), torch.tensor(Hc), torch.tensor(hs), s)
    np.testing.assert_allclose(on_torch.numpy(), direct, rtol=1e-12, atol=1e-15)


def test_slot_attribution_charges_each_slot_its_own_shortfall(rng):
    s = Scenario.preset("default").replace(d_min=40.0)
    eps = make_episodes(s, 3, seed=2, split="train")
    for attribution in ("episode", "slot"):
        env = BatchEnv(s, eps, reward=RewardConfig(sensing_attribution=attribution))
        env.reset()
        paid = sum(env.step(rng.normal(0, 0.8, (3, direct_action_dim(s))))[1] for _ in range(s.n_slots))
        rate, snr, collided = env.rate, env.snr, env.collided
        base = np.where(collided, -20.0, rate).sum(-1)
        if attribution == "slot":
            expected = base - 10.0 * np.clip(s.snr_min_lin - snr, 0.0, None).sum(-1)
        else:
            expected = base - s.n_slots * 10.0 * np.clip(s.snr_min_lin - snr.mean(-1), 0.0, None)
        np.testing.assert_allclose(paid, expected, rtol=1e-12)


FORMULATIONS = [
    (Formulation(time_feature=True), "episode"),
    (Formulation(action_space="span"), "slot"),
    (Formulation(time_feature=True, action_space="span"), "slot"),
]


@pytest.mark.parametrize("formulation, attribution", FORMULATIONS)
def test_wrappers_agree_with_batch_env_options_step_for_step(formulation, attribution):
    s = Scenario.preset("default").replace(d_min=40.0)
    eps = make_episodes(s, 2, seed=4, split="train")
    reward = RewardConfig(sensing_attribution=attribution)
    batch = BatchEnv(s, eps, reward=reward, formulation=formulation)
    obs_b = batch.reset()
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (s.n_slots, 2, formulation.action_dim(s)))
    steps = [batch.step(actions[t]) for t in range(s.n_slots)]
    for row in range(2):
        env = with_options(LSCEnv(s), formulation, attribution)
        obs, _ = env.reset(options={"episode": (eps, row)})
        np.testing.assert_array_equal(obs, obs_b[row])
        for t in range(s.n_slots):
            obs, reward_t, done, _, info = env.step(actions[t, row].astype(np.float32).astype(float))
            np.testing.assert_allclose(obs, steps[t][0][row], rtol=1e-6, atol=1e-6)
            assert reward_t == pytest.approx(steps[t][1][row], rel=1e-6, abs=1e-6)
        assert done
        np.testing.assert_allclose(info["slot_rewards"], steps[-1][3]["slot_rewards"][row], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("formulation, attribution", FORMULATIONS)
def test_wrapped_envs_pass_the_gymnasium_checker(formulation, attribution):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value.*")
        warnings.filterwarnings("ignore", message=".*alternative render modes.*")
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version.*")  # on purpose
        check_env(with_options(LSCEnv("default"), formulation, attribution), skip_render_check=True)


def test_time_feature_is_refused_twice():
    with pytest.raises(Exception, match="^time_feature: already part of observe_mission"):
        TimeFeature(LSCEnv("default", observe_mission=True))


def test_record_episodes_scores_what_was_flown_and_cycles_the_given_episodes():
    s = Scenario.preset("default")
    eps = make_episodes(s, 2, seed=3, split="train")
    records = []
    env = RecordEpisodes(LSCEnv(s, episodes=eps), records.append)
    hashes = []
    for _ in range(3):
        _, info = env.reset()
        hashes.append(info["episode_hash"])
        done = False
        while not done:
            _, _, done, _, _ = env.step(np.zeros(direct_action_dim(s), dtype=np.float32))
    assert hashes == [eps.hash(0), eps.hash(1), eps.hash(0)]
    assert [r["episode_hash"] for r in records] == hashes
    core = env.unwrapped.core
    assert records[-1]["sum_rate"] == pytest.approx(float(core.rate[0].sum()), rel=1e-12)


def test_augmented_span_episodes_recompute_to_the_same_physics(rng):
    s = Scenario.preset("default").replace(n_antennas=3, n_uavs=3, n_slots=8, uav_speed=50.0)
    config = AgentConfig(action_space="span", time_feature=True, noise_var_init=1.0)
    agent = Agent(s, config, 0)
    episode = make_episodes(s, 1, seed=0, split="train")
    experience, _, env = agent.play_training_episode(episode)
    perms = draw_permutations(s.n_uavs, 4, 1, rng)
    f = agent.formulation
    batch = augmented(experience, perms, state_feature_index(perms, s.n_antennas, False, True),
                      action_index(perms, s.n_antennas, "span"))
    hs = channel_vector(episode.target[0], s)
    scale = state_scale(s)
    for k, perm in enumerate(perms[0], start=1):
        moved = env.positions[0][:, perm]
        Hc = uav_channels(moved, s)
        expected = f.observe(Hc, hs, moved, 0, None, s, scale)
        expected[:, -1] = (s.n_slots - np.arange(s.n_slots + 1)) / s.n_slots
        np.testing.assert_allclose(batch.states[k], expected, rtol=1e-6, atol=1e-7)
        W, _ = f.decode(batch.actions[k].astype(float), Hc[:-1], hs[:-1], s)
        np.testing.assert_allclose(sum_rate(Hc[:-1], W, s.noise_uav_w), env.rate[0], rtol=1e-5)
        np.testing.assert_allclose(sensing_snr(hs[:-1], W, s.noise_gbs_w, s.sensing_gain_lin), env.snr[0],
                                   rtol=1e-5)
        np.testing.assert_array_equal(collided_moves(moved, s.uav_altitude, episode.target[0], s.d_min),
                                      env.collided[0])
        np.testing.assert_array_equal(batch.rewards[k], experience.rewards[0])
    assert dataclasses.replace(config, action_space="direct").formulation().action_dim(s) == direct_action_dim(s)
