"""Environments: ``BatchEnv`` steps a batch of episodes at once; ``LSCEnv`` is its Gymnasium face for one.

Slot t uses u(t), q(t) and W(t); the heading chosen in slot t moves the UAVs to u(t+1) (system-model §1).
Both environments share one implementation of the dynamics, the one in ``BatchEnv``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from lscbench.encoding import decode_action, encode_state, state_dim, state_scale
from lscbench.episodes import Episodes, make_episodes
from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.constraints import collision_violations
from lscbench.model.mobility import move_uavs, must_fly_straight
from lscbench.model.reward import RewardConfig, episode_rewards, immediate_rewards, sensing_shortfall
from lscbench.model.scenario import Scenario
from lscbench.model.signal import sensing_snr, sum_rate


class BatchEnv:
    """The dynamics of a batch of B episodes, stepped together.

    After ``reset()``, each ``step`` advances every episode by one slot. The full history is kept:
    ``positions`` (B, T+1, M, 2) m, ``W`` (B, T, N, M+N), ``rate`` (B, T) bps/Hz, ``snr`` (B, T) linear,
    ``collided`` (B, T) for the move of each slot, ``headings`` (B, T, M) rad as flown.
    """

    def __init__(
        self,
        scenario: Scenario,
        episodes: Episodes,
        constrained: bool = True,
        reward: RewardConfig = RewardConfig(),
        observe_mission: bool = False,
    ) -> None:
        self.scenario = scenario
        self.episodes = episodes
        self.constrained = constrained
        self.reward_config = reward
        self.observe_mission = observe_mission
        self.scale = state_scale(scenario)
        self.obs_dim = state_dim(scenario, observe_mission)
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
        return self._observe()

    def current_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What a causal method sees in slot t: H_c (B, N, M), h_s (B, N) and U(t) (B, M, 2)."""
        return self._Hc, self._hs[:, self.t], self.positions[:, self.t]

    def step(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, dict[str, Any]]:
        """Step with actor outputs y (B, 2NM+2N²+M), decoded as methods.md §4 says."""
        W, headings = decode_action(y, self.scenario)
        return self.step_decoded(W, headings)

    def step_decoded(
        self, W: np.ndarray, headings: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, bool, dict[str, Any]]:
        """Step with beamformers W (B, N, M+N) and headings (B, M) rad; ``None`` flies every UAV straight.

        The straight-flight rule overrides headings when the environment is constrained.
        Returns S(t+1) (B, obs_dim), the step rewards (B,), whether the episodes ended, and an info dict.
        The step reward is R(t), or −δ1 for a move that collides; the last step also carries
        −T·δ2·shortfall, so the undiscounted return equals Σ_t r_t of eq. 16.
        """
        s, t = self.scenario, self.t
        if not 0 <= t < s.n_slots:
            raise RuntimeError("BatchEnv.step called before reset() or after the last slot")
        u, u_end = self.positions[:, t], self.episodes.uav_end
        if headings is None:
            headings = np.zeros(u.shape[:-1])
            straight = np.ones(u.shape[:-1], dtype=bool)
        elif self.constrained:
            straight = must_fly_straight(u, u_end, t, s.n_slots, s.uav_speed)
        else:
            straight = np.zeros(u.shape[:-1], dtype=bool)
        rate = sum_rate(self._Hc, W, s.noise_uav_w)
        snr = sensing_snr(self._hs[:, t], W, s.noise_gbs_w, s.sensing_gain_lin)
        new_u, flown = move_uavs(u, u_end, headings, straight, s.uav_speed)
        collided = collision_violations(new_u, s.uav_altitude, self.episodes.target[:, t + 1], s.d_min) > 0

        self.W[:, t], self.rate[:, t], self.snr[:, t] = W, rate, snr
        self.collided[:, t], self.headings[:, t], self.positions[:, t + 1] = collided, flown, new_u
        self.t = t + 1
        self._Hc = uav_channels(new_u, s)

        reward = immediate_rewards(rate, collided, self.reward_config)
        info: dict[str, Any] = {
            "rate": rate,
            "snr": snr,
            "collided": collided,
            "straight": straight,
        }
        done = self.t == s.n_slots
        if done:
            cfg = self.reward_config
            reward = reward - s.n_slots * cfg.delta2 * sensing_shortfall(self.snr, s, cfg.penalty_units)
            info["slot_rewards"] = episode_rewards(self.rate, self.collided, self.snr, s, cfg)
        return self._observe(), reward, done, info

    def _observe(self) -> np.ndarray:
        t = self.t
        mission = (self.episodes.uav_end, t) if self.observe_mission else None
        return encode_state(self._Hc, self._hs[:, t], self.positions[:, t], self.scenario, self.scale, mission)


class LSCEnv(gym.Env):
    """Gymnasium environment of one episode at a time (registered as ``lscbench/LSC-v0``).

    Observation: S(t) scaled, float32. Action: y ∈ [−1, 1]^(2NM+2N²+M) (methods.md §4).
    ``reset(seed=...)`` draws an episode number from the env's generator and builds that episode of ``split``
    under base seed ``episode_seed`` through ``make_episodes``; ``options={"episode": (episodes, i)}`` replays
    row i of a given ``Episodes``. The final ``info`` holds ``slot_rewards``, the per-slot rewards of eq. 16.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: Scenario | str = "default",
        constrained: bool = True,
        split: str = "train",
        episode_seed: int = 0,
        reward: RewardConfig = RewardConfig(),
        observe_mission: bool = False,
    ) -> None:
        self.scenario = Scenario.from_name_or_path(scenario) if isinstance(scenario, str) else scenario
        self.constrained = constrained
        self.split = split
        self.episode_seed = episode_seed
        self.reward_config = reward
        self.observe_mission = observe_mission
        dim = state_dim(self.scenario, observe_mission)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(self.scenario.action_dim,), dtype=np.float32)
        self._core: BatchEnv | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and "episode" in options:
            episodes, i = options["episode"]
            episode = episodes.select([i])
        else:
            number = int(self.np_random.integers(0, 2**31 - 1))
            episode = make_episodes(self.scenario, 1, seed=self.episode_seed, split=self.split, first=number)
        self._core = BatchEnv(self.scenario, episode, self.constrained, self.reward_config, self.observe_mission)
        obs = self._core.reset()[0]
        return obs, {"episode_hash": episode.hash(0), "episode": int(episode.index[0])}

    def step(self, action):
        if self._core is None:
            raise RuntimeError("LSCEnv.step called before reset()")
        obs, reward, done, info = self._core.step(np.asarray(action, dtype=float)[None])
        info = {key: value[0] for key, value in info.items()}
        return obs[0], float(reward[0]), done, False, info
