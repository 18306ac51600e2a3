"""A Stable-Baselines3 ``VecEnv`` over ``BatchEnv`` (methods.md §9): hundreds of episodes stepped as one batch, so
that an SB3 learner gathers experience at the batch env's speed instead of one Gymnasium env's.

Needs the optional extra ``rl`` (stable-baselines3); lscbench imports this module only where it is used.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from lscbench.encoding import Formulation, decode_headings
from lscbench.env import BatchEnv
from lscbench.episodes import Episodes
from lscbench.model.record import episode_records
from lscbench.model.reward import RewardConfig
from lscbench.model.scenario import ConfigError, Scenario


class BatchVecEnv(VecEnv):
    """``num_envs`` episodes of ``episodes`` played together by one ``BatchEnv``, with its options.

    The train episodes are played in order: the k-th batch plays episodes k·num_envs … (k+1)·num_envs − 1, modulo
    ``len(episodes)``, so with one env it plays them as ``LSCEnv(episodes=...)`` does. Every episode of a batch
    lasts T slots, so the batch ends together and the next one starts at once (SB3's auto-reset): the last
    observation is in each info's ``terminal_observation``, beside ``slot_rewards`` and the harness's record of
    the episode, which ``on_episode`` also receives with the return the learner was paid.

    Observations are float32 (num_envs, obs_dim); actions (num_envs, action_dim) in [−1, 1], read as the
    formulation says; rewards float32 (num_envs,), as SB3 stores them. With a ``beamformer`` (H_c (B, N, M), h_s
    (B, N) → W (B, N, M+N)) the learner chooses the headings alone: an action is the M headings a = π y, and every
    slot's beams are the beamformer's (the hybrid learners of methods.md §9).
    """

    render_mode = None

    def __init__(self, scenario: Scenario, episodes: Episodes, num_envs: int, straight_rule: bool = True,
                 reward: RewardConfig = RewardConfig(), formulation: Formulation = Formulation(),
                 safety: bool = False, on_episode: Callable[[dict[str, Any]], None] = lambda record: None,
                 beamformer: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ConfigError(f"num_envs: must be an integer >= 1, got {num_envs!r}")
        self.scenario, self.episodes = scenario, episodes
        self.options = dict(straight_rule=straight_rule, reward=reward, formulation=formulation, safety=safety)
        self.on_episode, self.beamformer = on_episode, beamformer
        self.played = 0
        self.core: BatchEnv | None = None
        self.actions: np.ndarray | None = None
        observations = gym.spaces.Box(-np.inf, np.inf, shape=(formulation.state_dim(scenario),), dtype=np.float32)
        dim = scenario.n_uavs if beamformer is not None else formulation.action_dim(scenario)
        actions = gym.spaces.Box(-1.0, 1.0, shape=(dim,), dtype=np.float32)
        super().__init__(num_envs, observations, actions)

    def reset(self) -> np.ndarray:
        """Start the next ``num_envs`` train episodes; S(0), float32 (num_envs, obs_dim)."""
        rows = (self.played + np.arange(self.num_envs)) % len(self.episodes)
        self.played += self.num_envs
        self.core = BatchEnv(self.scenario, self.episodes.select(rows), **self.options)
        self.reset_infos = [{"episode": int(i)} for i in self.episodes.index[rows]]
        return self.core.reset().astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=float)
        if not np.all(np.isfinite(actions)):  # a diverged policy: stop its run here, not in the physics
            raise ValueError("actions: must be finite numbers in [-1, 1]; the learner gave NaN or inf")
        self.actions = actions

    def step_wait(self):
        if self.core is None or self.actions is None:
            raise RuntimeError("BatchVecEnv: step_wait without reset() and step_async()")
        if self.beamformer is None:
            obs, reward, done, info = self.core.step(self.actions)
        else:
            Hc, hs, _ = self.core.current_state()
            obs, reward, done, info = self.core.step_decoded(self.beamformer(Hc, hs),
                                                               decode_headings(self.actions))
        self.actions = None
        infos = [{key: value[i] for key, value in info.items() if key != "slot_rewards"}
                 for i in range(self.num_envs)]
        if done:
            core = self.core
            records, _ = episode_records(self.scenario, core.positions, core.W, core.episodes.target,
                                         core.episodes.uav_end)
            for i, record in enumerate(records):
                paid = info["slot_rewards"][i]
                scored = dict(record, episode_hash=core.episodes.hash(i), episode_return=float(np.sum(paid)))
                infos[i].update(terminal_observation=obs[i].astype(np.float32), slot_rewards=paid, record=scored)
                infos[i]["TimeLimit.truncated"] = False
                self.on_episode(scored)
            obs = self.reset()
        return obs.astype(np.float32), reward.astype(np.float32), np.full(self.num_envs, done), infos

    def close(self) -> None:
        self.core = None

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"BatchVecEnv: its episodes have no method {method_name!r}; they are one BatchEnv")

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> Sequence[bool]:
        return [False] * len(self._get_indices(indices))
