import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lscbench  # noqa: F401  (registers lscbench/LSC-v0)
from lscbench import Scenario, make_episodes
from lscbench.encoding import decode_action, direct_action_dim, encode_applied_action, state_dim
from lscbench.env import BatchEnv, LSCEnv
from lscbench.model.reward import RewardConfig, episode_rewards
from lscbench.model.signal import total_power

from spec_physics import channels, uav_xyz, watts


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
    return rng.normal(0.0, 0.8, (scenario.n_slots, batch, direct_action_dim(scenario)))


def collision_scenario() -> Scenario:
    return Scenario.preset("default").replace(n_slots=36, d_min=40.0)  # d_min large enough to see collisions


def play(env: BatchEnv, actions):
    """Step ``env`` through actions (T, B, action_dim): the observations S(0 … T), the step rewards (T, B), the
    straight-flight flags (B, T, M) and the last info."""
    observations, rewards, straight = [env.reset()], [], []
    for t in range(len(actions)):
        obs, reward, done, info = env.step(actions[t])
        observations.append(obs)
        rewards.append(reward)
        straight.append(info["straight"])
        assert done == (t == len(actions) - 1)
    return np.stack(observations), np.stack(rewards), np.stack(straight, axis=1), info


def spec_episode(s, start, end, target, y, straight_rule):
    """One episode replayed from its actions y (T, action_dim) by the spec alone: decoding (methods.md §4, eq. 19),
    the constrained mobility rule (system-model §3), rates and SNR (§5–§6), collisions of each move and the
    rewards of eq. 16 with Table I's δ1 = 20, δ2 = 10 in linear units (methods.md §4, §8.3)."""
    N, M, T, v = s.n_antennas, s.n_uavs, s.n_slots, s.uav_speed
    nm, nn = N * M, N * N
    u = np.array(start, dtype=float)
    out = {"positions": [u], "W": [], "headings": [], "straight": [], "rate": [], "snr": [], "collided": []}
    for t in range(T):
        re_c, im_c, re_s, im_s = np.split(y[t, : 2 * nm + 2 * nn], np.cumsum([nm, nm, nn]))  # the layout, in order
        A = np.hstack([(re_c + 1j * im_c).reshape(N, M), (re_s + 1j * im_s).reshape(N, N)])  # [A_c, A_s], row-major
        W = np.sqrt(watts(s.p_max) / np.sum(np.abs(A) ** 2)) * A
        policy = np.pi * y[t, -M:]
        new, flown, straight = np.empty_like(u), np.empty(M), np.zeros(M, dtype=bool)
        for m in range(M):
            offset = end[m] - u[m]
            dist = np.linalg.norm(offset)
            k = np.ceil(dist / v - 1e-9)  # the fewest slots to reach u^F
            if straight_rule and not k < T - t - 1:  # the policy's heading only while k(t) < T − t − 1
                straight[m] = True
                new[m] = end[m] if dist <= v else u[m] + v * offset / dist
                flown[m] = np.arctan2(offset[1], offset[0])
            else:
                new[m] = u[m] + v * np.array([np.cos(policy[m]), np.sin(policy[m])])
                flown[m] = np.angle(np.exp(1j * policy[m]))  # wrapped to (−π, π]
        gains = np.abs(channels(uav_xyz(u, s), s) @ W) ** 2  # (M, M+N): |h_m^T w_k|²
        sinr = np.diag(gains) / (gains.sum(axis=1) - np.diag(gains) + watts(s.noise_uav))
        hs = channels(target[t], s)
        snr = 10.0 ** (s.sensing_gain_db / 10.0) * np.linalg.norm(np.outer(hs, hs) @ W) ** 2 / watts(s.noise_gbs)
        xyz = np.column_stack([new, np.full(M, s.uav_altitude)])
        close = [np.linalg.norm(xyz[m] - xyz[k]) < s.d_min for m in range(M) for k in range(m + 1, M)]
        close += [np.linalg.norm(xyz[m] - target[t + 1]) < s.d_min for m in range(M)]  # against q(t+1)
        for key, value in zip(("W", "headings", "straight", "rate", "snr", "collided"),
                              (W, flown, straight, np.log2(1.0 + sinr).sum(), snr, any(close))):
            out[key].append(value)
        u = new
        out["positions"].append(u)
    out = {key: np.array(value) for key, value in out.items()}
    out["immediate"] = np.where(out["collided"], -20.0, out["rate"])
    out["sensing_penalty"] = 10.0 * max(0.0, 10.0 ** (s.snr_min / 10.0) - out["snr"].mean())
    out["slot_rewards"] = out["immediate"] - out["sensing_penalty"]
    return out


@pytest.mark.parametrize("straight_rule", [True, False])
def test_batch_env_replays_the_spec_dynamics_and_rewards_from_the_actions(straight_rule):
    s = collision_scenario()
    eps = make_episodes(s, 6, seed=5, split="train")
    actions = random_actions(np.random.default_rng(0), len(eps), s)
    env = BatchEnv(s, eps, straight_rule=straight_rule)
    _, rewards, flown_straight, info = play(env, actions)
    straight, collided = [], []
    for i in range(len(eps)):
        spec = spec_episode(s, eps.uav_start[i], eps.uav_end[i], eps.target[i], actions[:, i], straight_rule)
        np.testing.assert_allclose(env.positions[i], spec["positions"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(env.W[i], spec["W"], rtol=1e-12, atol=1e-12 * np.abs(spec["W"]).max())
        np.testing.assert_allclose(env.headings[i], spec["headings"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(env.rate[i], spec["rate"], rtol=1e-10)
        np.testing.assert_allclose(env.snr[i], spec["snr"], rtol=1e-10)
        np.testing.assert_array_equal(env.collided[i], spec["collided"])
        np.testing.assert_allclose(info["slot_rewards"][i], spec["slot_rewards"], rtol=1e-10)
        np.testing.assert_array_equal(flown_straight[i], spec["straight"])
        # The step rewards pay R(t) or −δ1 as they go, and the last step the T slots' sensing charge of eq. 16.
        np.testing.assert_allclose(rewards[:-1, i], spec["immediate"][:-1], rtol=1e-10)
        assert rewards[-1, i] == pytest.approx(spec["immediate"][-1] - s.n_slots * spec["sensing_penalty"], rel=1e-10)
        assert rewards[:, i].sum() == pytest.approx(spec["slot_rewards"].sum(), rel=1e-10)
        straight.append(spec["straight"])
        collided.append(spec["collided"])
    assert np.any(collided)
    if straight_rule:  # both branches of the rule were taken, and every mission is met
        assert 0 < np.mean(straight) < 1
        np.testing.assert_allclose(env.positions[:, -1], eps.uav_end, rtol=0, atol=1e-9)
    else:
        assert not np.any(straight)


@pytest.mark.parametrize("straight_rule", [True, False])
def test_batch_env_rows_do_not_depend_on_the_batch_nor_its_order(straight_rule):
    """BatchEnv over the same episodes and actions in a permuted order, and each episode alone through the
    Gymnasium env, give the same trajectories, rewards and observations, bit for bit."""
    s = collision_scenario()
    eps = make_episodes(s, 6, seed=5, split="train")
    actions = random_actions(np.random.default_rng(0), len(eps), s)
    batch = BatchEnv(s, eps, straight_rule=straight_rule)
    obs_b, rewards_b, straight_b, info = play(batch, actions)
    perm = np.random.default_rng(1).permutation(len(eps))
    assert not np.array_equal(perm, np.arange(len(eps)))
    permuted = BatchEnv(s, eps.select(perm), straight_rule=straight_rule)
    obs_p, rewards_p, straight_p, info_p = play(permuted, actions[:, perm])
    np.testing.assert_array_equal(obs_p, obs_b[:, perm])
    np.testing.assert_array_equal(rewards_p, rewards_b[:, perm])
    np.testing.assert_array_equal(straight_p, straight_b[perm])
    for name in ("positions", "W", "rate", "snr", "collided", "headings"):
        np.testing.assert_array_equal(getattr(permuted, name), getattr(batch, name)[perm])
    np.testing.assert_array_equal(info_p["slot_rewards"], info["slot_rewards"][perm])

    single = LSCEnv(s, straight_rule=straight_rule)
    for i in range(len(eps)):
        obs, _ = single.reset(options={"episode": (eps, i)})
        np.testing.assert_array_equal(obs, obs_b[0][i])
        for t in range(s.n_slots):
            obs, reward, terminated, truncated, step_info = single.step(actions[t, i])
            np.testing.assert_array_equal(obs, obs_b[t + 1][i])
            assert reward == rewards_b[t][i]
            assert terminated == (t == s.n_slots - 1) and not truncated
        np.testing.assert_array_equal(step_info["slot_rewards"], info["slot_rewards"][i])
    assert batch.collided.sum() > 0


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
        env.step(rng.normal(0, 3.0, (len(eps), direct_action_dim(s))))
    np.testing.assert_array_equal(env.positions[:, -1], eps.uav_end)


def test_decoding_layout_and_power():
    s = Scenario.preset("default").replace(n_antennas=3, n_uavs=2)
    n, m = 3, 2
    y = np.arange(direct_action_dim(s), dtype=float) / direct_action_dim(s) - 0.5
    W, headings = decode_action(y, s)
    np.testing.assert_allclose(total_power(W), s.p_max_w, rtol=1e-12)
    Ac = y[: n * m].reshape(n, m) + 1j * y[n * m : 2 * n * m].reshape(n, m)
    As = (y[2 * n * m : 2 * n * m + n * n].reshape(n, n)
          + 1j * y[2 * n * m + n * n : 2 * n * m + 2 * n * n].reshape(n, n))
    factor = np.sqrt(s.p_max_w / (np.sum(np.abs(Ac) ** 2) + np.sum(np.abs(As) ** 2)))
    np.testing.assert_allclose(W[:, :m], factor * Ac, rtol=1e-12)
    np.testing.assert_allclose(W[:, m:], factor * As, rtol=1e-12)
    np.testing.assert_allclose(headings, np.pi * y[-m:], rtol=1e-12)
    # The stored action undoes the decoding of a power-normalised y.
    y_unit = y.copy()
    y_unit[: -m] *= factor / np.sqrt(s.p_max_w)
    np.testing.assert_allclose(encode_applied_action(W, headings, s), y_unit, atol=1e-12)
