import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lscbench  # noqa: F401  (registers lscbench/LSC-v0)
from lscbench import Scenario, make_episodes
from lscbench.encoding import decode_action, encode_applied_action, state_dim
from lscbench.env import BatchEnv, LSCEnv
from lscbench.model.reward import RewardConfig, episode_rewards
from lscbench.model.signal import total_power


@pytest.mark.parametrize("preset", ["default", "paper"])
def test_check_env_passes(preset):
    with warnings.catch_warnings():
        # The observation Box is unbounded on purpose: channel entries grow without bound near the GBS.
        warnings.filterwarnings("ignore", message=".*Box observation space (minimum|maximum) value.*")
        warnings.filterwarnings("ignore", message=".*alternative render modes.*")  # the env renders nothing
        check_env(LSCEnv(preset))
        check_env(gym.make("lscbench/LSC-v0", scenario=preset).unwrapped)


def test_observation_is_scaled_float32():
    env = LSCEnv("default")
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (state_dim(env.scenario),)
    assert 0.05 < np.max(np.abs(obs)) < 20.0


def test_reset_seed_is_deterministic_and_replay_option_works():
    env = LSCEnv("default", split="eval")
    a, info_a = env.reset(seed=11)
    b, info_b = env.reset(seed=11)
    np.testing.assert_array_equal(a, b)
    assert info_a["episode_hash"] == info_b["episode_hash"]
    eps = make_episodes(env.scenario, 3, split="eval")
    _, info = env.reset(options={"episode": (eps, 2)})
    assert info["episode_hash"] == eps.hash(2)


def random_actions(rng, batch, scenario):
    # Beyond [−1, 1] too: exploration noise is added before decoding.
    return rng.normal(0.0, 0.8, (scenario.n_slots, batch, scenario.action_dim))


@pytest.mark.parametrize("straight_rule", [True, False])
def test_batch_env_matches_lsc_env_exactly(straight_rule):
    s = Scenario.preset("default").replace(n_slots=36, d_min=40.0)  # d_min large enough to see collisions
    eps = make_episodes(s, 6, seed=5, split="train")
    actions = random_actions(np.random.default_rng(0), len(eps), s)
    batch = BatchEnv(s, eps, straight_rule=straight_rule)
    obs_b = [batch.reset()]
    rewards_b = []
    for t in range(s.n_slots):
        obs, reward, done, info = batch.step(actions[t])
        obs_b.append(obs)
        rewards_b.append(reward)
    assert done
    single = LSCEnv(s, straight_rule=straight_rule)
    collisions = 0
    for i in range(len(eps)):
        obs, _ = single.reset(options={"episode": (eps, i)})
        np.testing.assert_array_equal(obs, obs_b[0][i])
        for t in range(s.n_slots):
            obs, reward, terminated, truncated, step_info = single.step(actions[t, i])
            np.testing.assert_array_equal(obs, obs_b[t + 1][i])
            assert reward == rewards_b[t][i]
            assert terminated == (t == s.n_slots - 1) and not truncated
        core = single._core
        np.testing.assert_array_equal(core.positions[0], batch.positions[i])
        np.testing.assert_array_equal(core.rate[0], batch.rate[i])
        np.testing.assert_array_equal(core.snr[0], batch.snr[i])
        np.testing.assert_array_equal(step_info["slot_rewards"], info["slot_rewards"][i])
        collisions += core.collided.sum()
    assert collisions > 0


def test_returns_equal_the_sum_of_eq16_rewards():
    s = Scenario.preset("default").replace(d_min=40.0)
    eps = make_episodes(s, 8, seed=1)
    env = BatchEnv(s, eps, reward=RewardConfig(delta1=20.0, delta2=10.0))
    env.reset()
    total = np.zeros(len(eps))
    actions = random_actions(np.random.default_rng(3), len(eps), s)
    for t in range(s.n_slots):
        _, reward, done, info = env.step(actions[t])
        total += reward
    expected = episode_rewards(env.rate, env.collided, env.snr, s, env.reward_config)
    np.testing.assert_array_equal(info["slot_rewards"], expected)
    np.testing.assert_allclose(total, expected.sum(axis=1), rtol=1e-12)
    # Random beams miss the 1 dB requirement of preset default, so every slot carries the sensing penalty.
    assert np.all(info["slot_rewards"] < env.rate)


def test_constrained_env_completes_missions_with_wild_actions():
    s = Scenario.preset("default")
    eps = make_episodes(s, 16, seed=2)
    env = BatchEnv(s, eps)
    env.reset()
    rng = np.random.default_rng(4)
    for t in range(s.n_slots):
        env.step(rng.normal(0, 3.0, (len(eps), s.action_dim)))
    np.testing.assert_array_equal(env.positions[:, -1], eps.uav_end)


def test_decoding_layout_and_power():
    s = Scenario.preset("default").replace(n_antennas=3, n_uavs=2)
    n, m = 3, 2
    y = np.arange(s.action_dim, dtype=float) / s.action_dim - 0.5
    W, headings = decode_action(y, s)
    np.testing.assert_allclose(total_power(W), s.p_max_w, rtol=1e-12)
    Ac = y[: n * m].reshape(n, m) + 1j * y[n * m : 2 * n * m].reshape(n, m)
    As = y[2 * n * m : 2 * n * m + n * n].reshape(n, n) + 1j * y[2 * n * m + n * n : 2 * n * m + 2 * n * n].reshape(n, n)
    factor = np.sqrt(s.p_max_w / (np.sum(np.abs(Ac) ** 2) + np.sum(np.abs(As) ** 2)))
    np.testing.assert_allclose(W[:, :m], factor * Ac, rtol=1e-12)
    np.testing.assert_allclose(W[:, m:], factor * As, rtol=1e-12)
    np.testing.assert_allclose(headings, np.pi * y[-m:], rtol=1e-12)
    # The stored action undoes the decoding of a power-normalised y.
    y_unit = y.copy()
    y_unit[: -m] *= factor / np.sqrt(s.p_max_w)
    np.testing.assert_allclose(encode_applied_action(W, headings, s), y_unit, atol=1e-12)
