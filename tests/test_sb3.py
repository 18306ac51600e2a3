"""The Stable-Baselines3 reference learners (methods.md §9): refused without the extra, trained on the profile's
train episodes in order and for exactly its budget (past the off-policy learners' learning_starts, so that SB3 takes
gradient steps and the weights move), recorded per episode, deterministic, and fed at evaluation the observation
the vectorised env gave them in training."""

import importlib
import importlib.util
import tempfile

import numpy as np
import pytest

from lscbench import Scenario, compare, make_episodes, methods
from lscbench.harness.evaluate import Unit, run_unit
from lscbench.methods.base import SlotState
from lscbench.methods.sb3 import SETTINGS, SB3Policy, rollout_slots
from lscbench.model.channel import uav_channels
from lscbench.profiles import Profile

pytest.importorskip("stable_baselines3")  # the optional extra rl; CI installs it

TINY = Profile("tiny", training_episodes=6, runs=1, fit_episodes=1)


def small() -> Scenario:
    return Scenario.preset("default").replace(n_uavs=2, n_slots=20, uav_speed=20.0)


def test_without_the_extra_a_learner_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    real = importlib.util.find_spec
    hidden = ("stable_baselines3", "sb3_contrib")
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name.startswith(hidden) else real(name, *a))
    out = tmp_path / "x"
    assert compare.main(["--methods", "random,sb3-ppo", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == "error: sb3-ppo: needs the optional extra 'rl' (stable-baselines3, sb3-contrib); " \
                  "pip install 'lscbench[rl]'\n"
    assert not out.exists()


def budget(method: str, s: Scenario) -> Profile:
    """TINY, or for an off-policy learner just past its ``learning_starts`` (methods.md §9's setting, 1000 slots):
    before it SB3's TD3 and SAC take no gradient step at all, so a shorter budget would test a learner that never
    learns. PPO updates after every rollout, which TINY's 120 slots complete."""
    starts = SETTINGS[method.removeprefix("sb3-").removesuffix("-shaped")].kwargs.get("learning_starts")
    if starts is None:
        return TINY
    return Profile("past-learning-starts", training_episodes=starts // s.n_slots + 1, runs=1, fit_episodes=1)


@pytest.mark.parametrize("method", ["sb3-td3", "sb3-ppo-shaped", "sb3-recurrentppo"])
def test_trains_on_the_train_episodes_in_order_for_exactly_the_budget(method, tmp_path, monkeypatch):
    s = small()
    profile = budget(method, s)
    units = [Unit(method, 0, s, 2, 0, profile, agents_dir=str(tmp_path)), Unit(method, 0, s, 2, 0, profile)]
    scratch = tmp_path / "tempdir"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    results = [run_unit(unit) for unit in units]
    assert not list(scratch.glob("SB3-*"))  # SB3's default logger would leave a folder per training run
    for result in results:
        assert not result.errors and [r["status"] for r in result.episodes] == ["ok", "ok"]
    n = profile.training_episodes
    train = make_episodes(s, n, seed=0, split="train")
    curves = results[0].curves
    assert [r["episode"] for r in curves] == list(range(n))
    assert [r["episode_hash"] for r in curves] == [train.hash(i) for i in range(n)]
    assert all(r["mission_ok"] for r in curves)  # the straight-flight rule holds in training too
    assert [r["sum_rate"] for r in results[0].episodes] == [r["sum_rate"] for r in results[1].episodes]
    assert [r["sum_rate"] for r in curves] == [r["sum_rate"] for r in results[1].curves]

    # The trained model, as the harness saved it, learned: SB3's own counters and its weights, not our records.
    learner = methods.get(method)
    algorithm = getattr(importlib.import_module(learner.learner.module), learner.learner.algorithm)
    trained = algorithm.load(tmp_path / units[0].label / "model.zip", device="cpu")
    budget_slots = n * s.n_slots
    assert trained.num_timesteps == budget_slots
    if hasattr(trained, "learning_starts"):  # off-policy: one gradient step per slot after learning_starts
        assert (trained.train_freq.frequency, trained.gradient_steps) == (1, 1)
        assert trained._n_updates == budget_slots - trained.learning_starts > 0
    else:  # on-policy: n_epochs passes over every full rollout
        assert trained._n_updates == trained.n_epochs * (budget_slots // trained.n_steps) > 0
    # The seeded initial weights, rebuilt by SB3 itself: every tensor of the policy has moved from them.
    env = learner.make_env(s, train, lambda record: None)
    fresh = algorithm(trained.policy_class, env, seed=trained.seed, policy_kwargs=trained.policy_kwargs,
                      **({"buffer_size": 1} if hasattr(trained, "learning_starts") else {}))
    initial, learned = fresh.policy.state_dict(), trained.policy.state_dict()
    assert initial.keys() == learned.keys()
    assert not [key for key in initial if np.array_equal(initial[key].numpy(), learned[key].numpy())]


def test_ppo_rollouts_divide_the_budget():
    assert rollout_slots(300, 40) == 1000 and rollout_slots(20, 40) == 800 and rollout_slots(7, 200) == 200


class ReplayModel:
    """Stands in for a trained model: records what it is shown and answers with given actions."""

    def __init__(self, actions):
        self.actions, self.seen = actions, []

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        self.seen.append(np.array(obs))
        return self.actions[len(self.seen) - 1][None], state


@pytest.mark.parametrize("method", ["sb3-td3", "sb3-sac-shaped"])
def test_evaluation_sees_the_observation_training_saw(method):
    s = small()
    learner = methods.get(method)
    episodes = make_episodes(s, 1, seed=1, split="train")
    env = learner.make_env(s, episodes, lambda record: None)
    obs = env.reset()
    core = env.core  # the episode's BatchEnv; the vectorised env starts the next one as this one ends
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (s.n_slots, env.action_space.shape[0])).astype(np.float32)
    trained_on = [obs[0]]
    for t in range(s.n_slots):
        obs, _, _, infos = env.step(actions[t][None])
        trained_on.append(infos[0].get("terminal_observation", obs[0]))
    model = ReplayModel(actions)
    policy = SB3Policy(model, learner.formulation, s, episodes.uav_end[0], recurrent=False)
    for t in range(s.n_slots):
        u = core.positions[0, t]
        decision = policy.decide(SlotState(t, uav_channels(u, s), core._hs[0, t], u))
        np.testing.assert_allclose(model.seen[t][0], trained_on[t], rtol=1e-6)
        np.testing.assert_allclose(decision.W, core.W[0, t], rtol=1e-6, atol=1e-9 * np.abs(core.W).max())


@pytest.mark.parametrize("method, slots", [("sb3-ppo-shaped", 2 * 120), ("sb3-td3", 1100)])
def test_multi_tensor_optimisers_train_bit_for_bit_as_sb3s_default(method, slots):
    """``build_model`` switches the optimisers to foreach for speed; the weights after training (PPO's epochs, TD3's
    gradient steps past learning_starts) must equal those of the model SB3 builds from the same settings."""
    import torch

    from lscbench.methods.sb3 import policy_optimisers, silent_logger

    learner, s = methods.get(method), small()
    algorithm = getattr(importlib.import_module(learner.learner.module), learner.learner.algorithm)
    episodes = make_episodes(s, 6, seed=0, split="train")

    def sb3_default(env):
        return algorithm(learner.learner.policy, env, seed=0, device="cpu", verbose=0,
                         **learner.algorithm_kwargs(s, 6, 1, env.action_space.shape[0]))

    weights = []
    for build in (lambda env: learner.build_model(s, env, 6, 1, seed=0), sb3_default):  # SB3 seeds torch's RNG
        model = build(learner.make_env(s, episodes, lambda record: None))
        groups = [group for optimiser in policy_optimisers(model) for group in optimiser.param_groups]
        assert groups and all(bool(group["foreach"]) is (build is not sb3_default) for group in groups)
        model.set_logger(silent_logger())
        model.learn(total_timesteps=slots)
        weights.append(torch.cat([p.detach().flatten() for p in model.policy.parameters()]))
    start = sb3_default(learner.make_env(s, episodes, lambda record: None)).policy.parameters()
    assert not torch.equal(weights[1], torch.cat([p.detach().flatten() for p in start]))  # training moved them
    assert torch.equal(weights[0], weights[1])
