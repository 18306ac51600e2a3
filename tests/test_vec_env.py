"""The SB3 vectorised env over BatchEnv (methods.md §9) against the Gymnasium env it stands for."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from lscbench.cli import scenario_with_overrides  # noqa: E402
from lscbench.encoding import Formulation  # noqa: E402
from lscbench.env import LSCEnv, RecordEpisodes, SafetyLayer, with_options  # noqa: E402
from lscbench.episodes import make_episodes  # noqa: E402
from lscbench.methods.sb3 import silent_logger  # noqa: E402
from lscbench.model.reward import RewardConfig  # noqa: E402
from lscbench.vec_env import BatchVecEnv  # noqa: E402

from conftest import SMALL_SMOKE  # noqa: E402

FORMULATIONS = {
    "paper": (Formulation(), "episode", False),
    "shaped": (Formulation(time_feature=True, action_space="span"), "slot", False),
    "safe": (Formulation(), "episode", True),
}


@pytest.mark.parametrize("name", list(FORMULATIONS))
def test_it_plays_the_train_episodes_in_order_as_the_gymnasium_env_does_step_for_step(name):
    formulation, attribution, safety = FORMULATIONS[name]
    s = scenario_with_overrides("default", SMALL_SMOKE)
    episodes = make_episodes(s, 5, seed=3, split="train")
    n_envs, batches, T = 3, 2, s.n_slots  # 6 episodes: the second batch wraps round to episode 0
    vec_records, gym_records = [], []
    venv = BatchVecEnv(s, episodes, n_envs, reward=RewardConfig(sensing_attribution=attribution),
                       formulation=formulation, safety=safety, on_episode=vec_records.append)
    env = with_options(LSCEnv(s, episodes=episodes), formulation, attribution)
    env = RecordEpisodes(SafetyLayer(env) if safety else env, gym_records.append)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (batches, T, n_envs, venv.action_space.shape[0])).astype(np.float32)

    played = [[] for _ in range(batches * n_envs)]  # per gym episode: (obs, reward, done, slot_rewards)
    obs = venv.reset()
    for k in range(batches):
        assert [info["episode"] for info in venv.reset_infos] == [(k * n_envs + i) % 5 for i in range(n_envs)]
        for t in range(T):
            next_obs, rewards, dones, infos = venv.step(actions[k, t])
            for i in range(n_envs):
                final = infos[i].get("terminal_observation", next_obs[i])
                played[k * n_envs + i].append((obs[i], rewards[i], dones[i], final, infos[i].get("slot_rewards")))
            obs = next_obs
    for number, steps in enumerate(played):
        k, i = divmod(number, n_envs)
        observation, _ = env.reset()
        for t, (vec_obs, vec_reward, vec_done, vec_next, vec_slot_rewards) in enumerate(steps):
            np.testing.assert_array_equal(vec_obs, observation)
            observation, reward, done, truncated, info = env.step(actions[k, t, i])
            assert vec_reward == np.float32(reward) and vec_done == done and not truncated
            np.testing.assert_array_equal(vec_next, observation)
        np.testing.assert_array_equal(vec_slot_rewards, info["slot_rewards"])
    assert [r["episode_hash"] for r in vec_records] == [r["episode_hash"] for r in gym_records]
    for vec_record, gym_record in zip(vec_records, gym_records):
        assert vec_record.keys() == gym_record.keys()
        for key, value in gym_record.items():  # batched and single linear algebra may round apart
            expected = pytest.approx(value, rel=1e-12) if isinstance(value, float) else value
            assert vec_record[key] == expected, key


def test_ppo_learns_through_it_and_every_simulated_episode_is_recorded():
    from stable_baselines3 import PPO

    s = scenario_with_overrides("default", SMALL_SMOKE)
    records = []
    venv = BatchVecEnv(s, make_episodes(s, 4, seed=0, split="train"), 8, on_episode=records.append)
    model = PPO("MlpPolicy", venv, n_steps=s.n_slots, batch_size=80, n_epochs=1, seed=0, device="cpu")
    model.set_logger(silent_logger())
    model.learn(total_timesteps=2 * 8 * s.n_slots)
    assert len(records) == 16 and model.num_timesteps == 16 * s.n_slots
    assert all(r["mission_ok"] for r in records)  # the straight-flight rule held in every simulated episode


def test_actions_that_are_not_finite_are_refused_before_they_reach_the_physics():
    s = scenario_with_overrides("default", SMALL_SMOKE)
    venv = BatchVecEnv(s, make_episodes(s, 2, seed=0, split="train"), 2)
    venv.reset()
    actions = np.zeros((2, venv.action_space.shape[0]))
    actions[1, 0] = np.nan
    with pytest.raises(ValueError, match="^actions: must be finite"):
        venv.step(actions)
    venv.step(np.zeros_like(actions))  # the batch is where it was: the refused step did not move it
    assert venv.core.t == 1
