"""Environments: ``BatchEnv`` steps a batch of episodes at once; ``LSCEnv`` is its Gymnasium face for one.

Slot t uses u(t), q(t) and W(t); the heading chosen in slot t moves the UAVs to u(t+1) (system-model §1).
Both environments share one implementation of the dynamics, the one in ``BatchEnv``.

The formulation options beyond the paper (methods.md §9) are ``BatchEnv`` options (an ``encoding.Formulation``
and ``RewardConfig.sensing_attribution``) and, for Gymnasium learners, the wrappers ``TimeFeature``,
``SpanBeams`` and ``SlotSensingPenalty`` around ``LSCEnv``, which call the same functions. So is the safety
layer (``lscbench.model.safety``): ``BatchEnv(safety=True)``, and the wrapper ``SafetyLayer`` around ``LSCEnv``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from lscbench.encoding import Formulation, direct_action_dim, span_action_dim, span_to_direct, state_scale, time_feature
from lscbench.episodes import Episodes, make_episodes
from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.constraints import collision_violations
from lscbench.model.mobility import move_uavs, must_fly_straight
from lscbench.model.record import episode_record
from lscbench.model.reward import RewardConfig, episode_rewards, immediate_rewards, step_sensing_penalty
from lscbench.model.safety import safe_headings
from lscbench.model.scenario import ConfigError, Scenario
from lscbench.model.signal import sensing_snr, sum_rate


class BatchEnv:
    """The dynamics of a batch of B episodes, stepped together.

    After ``reset()``, each ``step`` advances every episode by one slot. The full history is kept:
    ``positions`` (B, T+1, M, 2) m, ``W`` (B, T, N, M+N), ``rate`` (B, T) bps/Hz, ``snr`` (B, T) linear,
    ``collided`` (B, T) for the move of each slot, ``headings`` (B, T, M) rad as flown. With ``safety``, the
    safety layer replaces proposed headings before the UAVs move (methods.md §9); each step's info then holds
    ``safety_changed`` (B, M), the UAVs whose move it replaced, and ``safe`` (B,), False where it found no move
    from which a collision-free completion exists.
    """

    def __init__(
        self,
        scenario: Scenario,
        episodes: Episodes,
        straight_rule: bool = True,
        reward: RewardConfig = RewardConfig(),
        formulation: Formulation = Formulation(),
        safety: bool = False,
    ) -> None:
        self.scenario = scenario
        self.episodes = episodes
        self.straight_rule = straight_rule
        self.safety = safety
        self.reward_config = reward
        self.formulation = formulation
        self.scale = state_scale(scenario)
        self.obs_dim = formulation.state_dim(scenario)
        self._hs = channel_vector(episodes.target, scenario)  # (B, T+1, N): the target path is exogenous
        self.t = -1

    @property
    def batch_size(self) -> int:
        return len(self.episodes)

    def reset(self) -> np.ndarray:
        """Start every episode at its u^I; returns S(0), float32 (B, obs_dim)."""
        s, b = self.scenario, self.batch_size
        T, M, N = s.n_slots, s.n_uavs, s.n_antennas
        self.t = 0
        self.positions = np.empty((b, T + 1, M, 2))
        self.positions[:, 0] = self.episodes.uav_start
        self.W = np.empty((b, T, N, M + N), dtype=complex)
        self.rate = np.empty((b, T))
        self.snr = np.empty((b, T))
        self.collided = np.empty((b, T), dtype=bool)
        self.headings = np.empty((b, T, M))
        self._Hc = uav_channels(self.positions[:, 0], s)
        self._plan = None  # the safety layer's, made at its first call
        return self._observe()

    def current_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What a causal method sees in slot t: H_c (B, N, M), h_s (B, N) and U(t) (B, M, 2)."""
        return self._Hc, self._hs[:, self.t], self.positions[:, self.t]

    def step(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, dict[str, Any]]:
        """Step with actions y (B, action_dim), decoded as the formulation says (methods.md §4, §9)."""
        W, headings = self.formulation.decode(y, self._Hc, self._hs[:, self.t], self.scenario)
        return self.step_decoded(W, headings)

    def step_decoded(
        self, W: np.ndarray, headings: np.ndarray | None, next_positions: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, bool, dict[str, Any]]:
        """Step with beamformers W (B, N, M+N) and headings (B, M) rad; ``None`` flies every UAV straight.

        The straight-flight rule overrides headings when ``straight_rule`` is on. ``next_positions`` u(t+1)
        (B, M, 2) m, for a method that flies its own trajectory (methods.md §1), replaces the headings: the UAVs
        move there, and the record's speed and mission checks judge the move, as they judge an oracle's plan.
        Returns S(t+1) (B, obs_dim), the step rewards (B,), whether the episodes ended, and an info dict.
        The step reward is R(t), or −δ1 for a move that collides, less ``step_sensing_penalty``: with the paper's
        attribution the last step carries −T·δ2·shortfall, so the undiscounted return equals Σ_t r_t of eq. 16.
        """
        s, t = self.scenario, self.t
        if not 0 <= t < s.n_slots:
            raise RuntimeError("BatchEnv.step called before reset() or after the last slot")
        u, u_end = self.positions[:, t], self.episodes.uav_end
        if next_positions is not None:
            move = np.asarray(next_positions, dtype=float) - u
            headings = np.arctan2(move[..., 1], move[..., 0])
            straight = np.zeros(u.shape[:-1], dtype=bool)
        elif headings is None:
            headings = np.zeros(u.shape[:-1])
            straight = np.ones(u.shape[:-1], dtype=bool)
        elif self.straight_rule:
            straight = must_fly_straight(u, u_end, t, s.n_slots, s.uav_speed)
        else:
            straight = np.zeros(u.shape[:-1], dtype=bool)
        safety: dict[str, Any] = {}
        if self.safety and next_positions is None:
            move = safe_headings(u, u_end, headings, straight, t, s, self._plan)
            self._plan = move.plan
            headings, straight = move.headings, move.straight
            safety = {"safety_changed": move.changed, "safe": move.safe}
        rate = sum_rate(self._Hc, W, s.noise_uav_w)
        snr = sensing_snr(self._hs[:, t], W, s.noise_gbs_w, s.sensing_gain_lin)
        new_u, flown = move_uavs(u, u_end, headings, straight, s.uav_speed)
        if next_positions is not None:
            new_u = np.asarray(next_positions, dtype=float)
        collided = collision_violations(new_u, s.uav_altitude, self.episodes.target[:, t + 1], s.d_min) > 0

        self.W[:, t], self.rate[:, t], self.snr[:, t] = W, rate, snr
        self.collided[:, t], self.headings[:, t], self.positions[:, t + 1] = collided, flown, new_u
        self.t = t + 1
        self._Hc = uav_channels(new_u, s)

        done = self.t == s.n_slots
        cfg = self.reward_config
        reward = immediate_rewards(rate, collided, cfg) - step_sensing_penalty(self.snr[:, : t + 1], done, s, cfg)
        info: dict[str, Any] = {
            "rate": rate,
            "snr": snr,
            "collided": collided,
            "straight": straight,
            **safety,
        }
        if done:
            info["slot_rewards"] = episode_rewards(self.rate, self.collided, self.snr, s, cfg)
        return self._observe(), reward, done, info

    def _observe(self) -> np.ndarray:
        t = self.t
        return self.formulation.observe(self._Hc, self._hs[:, t], self.positions[:, t], t, self.episodes.uav_end,
                                        self.scenario, self.scale)


class LSCEnv(gym.Env):
    """Gymnasium environment of one episode at a time (registered as ``lscbench/LSC-v0``).

    Observation: S(t) scaled, float32. Action: y ∈ [−1, 1]^(2NM+2N²+M) (methods.md §4).
    ``reset(seed=...)`` draws an episode number from the env's generator and builds that episode of ``split``
    under base seed ``episode_seed`` through ``make_episodes``; given ``episodes``, each reset plays the next of
    them instead, in order and then again from the first (a learner's train episodes); ``options={"episode":
    (episodes, i)}`` replays row i of a given ``Episodes``. The final ``info`` holds ``slot_rewards``, the
    per-slot rewards of eq. 16.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: Scenario | str = "default",
        straight_rule: bool = True,
        split: str = "train",
        episode_seed: int = 0,
        reward: RewardConfig = RewardConfig(),
        observe_mission: bool = False,
        episodes: Episodes | None = None,
    ) -> None:
        self.scenario = Scenario.from_name_or_path(scenario) if isinstance(scenario, str) else scenario
        self.straight_rule = straight_rule
        self.split = split
        self.episode_seed = episode_seed
        self.reward_config = reward
        self.formulation = Formulation(observe_mission=observe_mission)
        self.episodes = episodes
        self.played = 0
        dim = self.formulation.state_dim(self.scenario)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(direct_action_dim(self.scenario),), dtype=np.float32)
        self._core: BatchEnv | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and "episode" in options:
            episodes, i = options["episode"]
            episode = episodes.select([i])
        elif self.episodes is not None:
            episode = self.episodes.select([self.played % len(self.episodes)])
            self.played += 1
        else:
            number = int(self.np_random.integers(0, 2**31 - 1))
            episode = make_episodes(self.scenario, 1, seed=self.episode_seed, split=self.split, first=number)
        self._core = BatchEnv(self.scenario, episode, self.straight_rule, self.reward_config, self.formulation)
        obs = self._core.reset()[0]
        return obs, {"episode_hash": episode.hash(0), "episode": int(episode.index[0])}

    @property
    def core(self) -> BatchEnv:
        """The ``BatchEnv`` (a batch of one) playing the current episode."""
        if self._core is None:
            raise RuntimeError("LSCEnv: no episode before reset()")
        return self._core

    def step(self, action):
        if self._core is None:
            raise RuntimeError("LSCEnv.step called before reset()")
        obs, reward, done, info = self._core.step(np.asarray(action, dtype=float)[None])
        info = {key: value[0] for key, value in info.items()}
        return obs[0], float(reward[0]), done, False, info


def _core(env: gym.Env) -> BatchEnv:
    return env.unwrapped.core


class TimeFeature(gym.ObservationWrapper):
    """Appends (T − t)/T to the observation, as ``Formulation(time_feature=True)`` does in ``BatchEnv``."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        if env.unwrapped.formulation.observe_mission:
            raise ConfigError("time_feature: already part of observe_mission's features")
        low = np.append(env.observation_space.low, -np.inf).astype(np.float32)
        self.observation_space = gym.spaces.Box(low, -low, dtype=np.float32)

    def observation(self, observation):
        core = _core(self.env)
        return np.append(observation, np.float32(time_feature(core.t, core.scenario.n_slots)))


class SpanBeams(gym.ActionWrapper):
    """Actions as coefficients on the channels' span (``encoding.span_to_direct``), as
    ``Formulation(action_space="span")`` reads them in ``BatchEnv``."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        dim = span_action_dim(env.unwrapped.scenario)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(dim,), dtype=np.float32)

    def action(self, action):
        core = _core(self.env)
        Hc, hs, _ = core.current_state()
        return span_to_direct(np.asarray(action, dtype=float)[None], Hc, hs, core.scenario)[0]


class SlotSensingPenalty(gym.Wrapper):
    """Pays every slot its own sensing shortfall instead of the episode-average one at the end, as
    ``RewardConfig(sensing_attribution="slot")`` does in ``BatchEnv``; ``slot_rewards`` follow suit."""

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        core = _core(self.env)
        paid, dense = core.reward_config, dataclasses.replace(core.reward_config, sensing_attribution="slot")
        snr, s = core.snr[:, : core.t], core.scenario
        reward += float(step_sensing_penalty(snr, terminated, s, paid)[0]
                        - step_sensing_penalty(snr, terminated, s, dense)[0])
        if terminated:
            info["slot_rewards"] = episode_rewards(core.rate, core.collided, core.snr, s, dense)[0]
        return observation, reward, terminated, truncated, info


def with_options(env: gym.Env, formulation: Formulation, sensing_attribution: str = "episode") -> gym.Env:
    """``env`` (an ``LSCEnv`` of the paper's formulation) wrapped so that it reads actions, observes and pays as
    ``BatchEnv(reward=RewardConfig(sensing_attribution=...), formulation=formulation)`` would."""
    if formulation.observe_mission:
        raise ConfigError("observe_mission: an LSCEnv option (observe_mission=True), not a wrapper")
    if sensing_attribution == "slot":
        env = SlotSensingPenalty(env)
    if formulation.time_feature:
        env = TimeFeature(env)
    if formulation.action_space == "span":
        env = SpanBeams(env)
    return env


class SafetyLayer(gym.Wrapper):
    """Switches on the safety layer of the ``BatchEnv`` that plays each episode, as ``BatchEnv(safety=True)``
    does; the step's info gains ``safety_changed`` (M,) and ``safe``."""

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        _core(self.env).safety = True
        return observation, info


class RecordEpisodes(gym.Wrapper):
    """Calls ``on_episode`` with the system-model §7 record of every finished episode, scored from the core's
    history by the harness's record function, plus its hash and ``episode_return``, the return the wrapped env
    paid (Σ of the final ``slot_rewards``)."""

    def __init__(self, env: gym.Env, on_episode: Callable[[dict[str, Any]], None]) -> None:
        super().__init__(env)
        self.on_episode = on_episode

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        if terminated:
            core = _core(self.env)
            record, _ = episode_record(core.scenario, core.positions[0], core.W[0], core.episodes.target[0],
                                       core.episodes.uav_end[0])
            self.on_episode(dict(record, episode_hash=core.episodes.hash(0),
                                 episode_return=float(np.sum(info["slot_rewards"]))))
        return observation, reward, terminated, truncated, info
