"""The learning agent: acting with exploration, training on the train split, evaluation policy, save and load.

One class serves every scheme; ``AgentConfig`` selects DDPG, AC2 or APG (methods.md §9, ``apg.py``), the replay,
augmentation, the straight-flight rule and the mission features (methods.md §4–§5).
"""

from __future__ import annotations

import copy
import json
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lscbench.agents.apg import train_apg
from lscbench.agents.augment import action_index, draw_permutations, n_permutations, state_feature_index
from lscbench.agents.config import AgentConfig
from lscbench.agents.networks import Actor, Critic, ValueNet, initialise
from lscbench.agents.replay import EpisodeReplay, SequenceBatch, TransitionReplay, augmented
from lscbench.agents.rollout import Beamformer
from lscbench.agents.updates import AC2Nets, DDPGNets, DDPGSettings, TensorBatch, ac2_update, ddpg_update
from lscbench.encoding import state_scale
from lscbench.env import BatchEnv
from lscbench.episodes import Episodes
from lscbench.files import atomic_write, write_json
from lscbench.model.record import episode_record, episode_records
from lscbench.model.scenario import ConfigError, Scenario

# Spawn-key code of the agent's streams under the training seed (0, 1: episode splits; 2: harness methods).
AGENT_STREAM = 3


class Agent:
    """Networks, optimisers, replay and counters of one scheme on one scenario, seeded by ``seed``."""

    def __init__(self, scenario: Scenario, config: AgentConfig, seed: int, device: str = "cpu") -> None:
        self.scenario, self.config, self.seed = scenario, config, seed
        self.device = torch.device(device)
        s, c = scenario, config
        self.formulation = c.formulation()
        self.state_dim = self.formulation.state_dim(s)
        self.action_dim = self.formulation.action_dim(s)
        self.n_beam = self.action_dim - s.n_uavs
        self.scale = state_scale(s)
        init_seq, run_seq = np.random.SeedSequence(seed, spawn_key=(AGENT_STREAM,)).spawn(2)
        generator = torch.Generator().manual_seed(int(init_seq.generate_state(1, np.uint64)[0] >> 1))
        self.rng = np.random.default_rng(run_seq)
        self.finished_episodes = 0
        self.finished_slots = 0
        # Updates so far: one per AC2 episode, updates_per_episode per DDPG episode, one per APG step; each steps
        # the actor's optimiser, and the critic's where there is one.
        self.gradient_steps = 0

        self.actor = Actor(self.state_dim, self.action_dim, c.hidden)
        initialise(self.actor, generator)
        self.actor.to(self.device)
        self.critic: Critic | ValueNet | None = None  # APG learns without one
        if c.algorithm != "apg":
            self.critic = (Critic(self.state_dim, self.action_dim, c.hidden) if c.algorithm == "ddpg"
                           else ValueNet(self.state_dim, c.hidden))
            initialise(self.critic, generator)
            self.critic.to(self.device)
        actor_params = list(self.actor.parameters())
        if c.algorithm == "ac2":
            self.log_std = torch.nn.Parameter(torch.full((self.action_dim,), 0.5 * np.log(c.noise_var_init),
                                                         device=self.device))
            actor_params.append(self.log_std)
        self.actor_optimiser = torch.optim.Adam(actor_params, lr=c.lr_actor)
        if self.critic is not None:
            self.critic_optimiser = torch.optim.Adam(self.critic.parameters(), lr=c.lr_critic)
        if c.algorithm == "ddpg":
            self.target_actor = copy.deepcopy(self.actor).requires_grad_(False)
            self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
            if c.replay == "episode":
                self.replay = EpisodeReplay(c.buffer_episodes, s.n_slots, self.state_dim, self.action_dim, s.n_uavs)
            else:
                self.replay = TransitionReplay(c.buffer_episodes * s.n_slots, self.state_dim, self.action_dim,
                                               s.n_uavs)

    # Acting ---------------------------------------------------------------------------------------------------

    def actor_step(self, obs: np.ndarray, hidden: torch.Tensor | None) -> tuple[np.ndarray, torch.Tensor]:
        """The actor's output y for states obs (B, state_dim), carrying the GRU state: → (B, action_dim)."""
        with torch.no_grad():
            x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)[:, None]
            y, hidden = self.actor(x, hidden)
        return y[:, 0].double().cpu().numpy(), hidden

    def noise_variance(self) -> float:
        """σ²_k = σ²_init κ^k, k = finished training episodes (spec §8.2) or slots."""
        c = self.config
        k = self.finished_episodes if c.noise_decay == "episode" else self.finished_slots
        return c.noise_var_init * c.noise_decay_rate**k

    def explore(self, y: np.ndarray) -> np.ndarray:
        """The exploratory action: y + d, d ~ N(0, σ²_k) (DDPG), or a Gaussian draw around y (AC2).

        With ``noise_relative`` the beam entries' std is σ_k times the rms of y's beam part, row by row.
        """
        if self.config.algorithm == "ddpg":
            std = np.sqrt(self.noise_variance())
            if self.config.noise_relative:
                rms = np.sqrt(np.mean(np.square(y[:, : self.n_beam]), axis=-1, keepdims=True))
                std = np.concatenate([np.broadcast_to(std * rms, (len(y), self.n_beam)),
                                      np.full((len(y), y.shape[1] - self.n_beam), std)], axis=1)
        else:
            std = self.log_std.detach().exp().double().cpu().numpy()
        return y + std * self.rng.standard_normal(y.shape)

    def make_env(self, episodes: Episodes) -> BatchEnv:
        c = self.config
        return BatchEnv(self.scenario, episodes, c.straight_rule, c.reward(), self.formulation, c.safety)

    # Training -------------------------------------------------------------------------------------------------

    def play_training_episode(self, episode: Episodes) -> tuple[SequenceBatch, np.ndarray, BatchEnv]:
        """Play one training episode (a batch of one) with exploration.

        Returns the experience (L = T), the raw draws y (1, T, action_dim) and the finished environment.
        """
        s = self.scenario
        env = self.make_env(episode)
        obs, hidden = env.reset(), None
        states = [obs]
        draws, straight = [], []
        for _ in range(s.n_slots):
            y, hidden = self.actor_step(obs, hidden)
            y = self.explore(y)
            obs, _, _, info = env.step(y)
            self.finished_slots += 1
            states.append(obs)
            draws.append(y)
            straight.append(info["straight"])
        straight.append(np.zeros_like(straight[-1]))
        draws_arr = np.stack(draws, axis=1)
        actions = self.formulation.stored_action(draws_arr, env.W, env.headings, s).astype(np.float32)
        straight_arr = np.stack(straight, axis=1)
        straight_heading = np.zeros(straight_arr.shape, dtype=np.float32)
        straight_heading[:, :-1] = np.where(straight_arr[:, :-1], actions[..., self.n_beam:], 0.0)
        last = np.zeros((1, s.n_slots), dtype=bool)
        last[:, -1] = True
        experience = SequenceBatch(
            states=np.stack(states, axis=1),
            actions=actions,
            rewards=info["slot_rewards"].astype(np.float32),
            last=last,
            straight=straight_arr,
            straight_heading=straight_heading,
        )
        return experience, draws_arr, env

    def replay_batch(self) -> tuple[SequenceBatch, int]:
        """A replayed, augmented mini-batch and its Λ(ω), ω = finished training episodes before this one."""
        c, s = self.config, self.scenario
        count = c.batch_episodes * (s.n_slots if c.replay == "transition" else 1)
        batch = self.replay.sample(count, self.rng)
        omega = self.finished_episodes
        copies = n_permutations(omega, s.n_uavs, c.augment_decay_rate) if c.augment else 0
        if copies == 0:
            return batch, 0
        perms = draw_permutations(s.n_uavs, copies, len(batch.rewards), self.rng)
        f = self.formulation
        return augmented(batch, perms, state_feature_index(perms, s.n_antennas, f.observe_mission, f.time_feature),
                         action_index(perms, s.n_antennas, f.action_space)), copies

    def to_tensors(self, batch: SequenceBatch) -> TensorBatch:
        return TensorBatch(*(torch.as_tensor(a, device=self.device) for a in batch))

    def update(self, experience: SequenceBatch, draws: np.ndarray) -> dict[str, float]:
        """Learn after one training episode: store and replay (DDPG), or an on-policy step (AC2)."""
        c = self.config
        if c.algorithm == "ac2":
            b = self.to_tensors(experience)
            T = experience.actions.shape[1]
            nets = AC2Nets(self.actor, self.log_std, self.critic, self.actor_optimiser, self.critic_optimiser)
            stats = ac2_update(nets, b.states[:, :T], torch.as_tensor(draws, dtype=torch.float32, device=self.device),
                               b.rewards, b.straight[:, :T], self.n_beam, c.reward_scale)
            self.gradient_steps += 1
            return dict(stats, augment_copies=0, batch_sequences=1)
        self.replay.add(experience)
        nets = DDPGNets(self.actor, self.critic, self.target_actor, self.target_critic,
                        self.actor_optimiser, self.critic_optimiser)
        settings = DDPGSettings(c.gamma, c.chi_actor, c.chi_critic, c.critic_history, c.reward_scale)
        for _ in range(c.updates_per_episode):
            batch, copies = self.replay_batch()
            stats = ddpg_update(nets, self.to_tensors(batch), self.n_beam, settings, episodic=c.replay == "episode")
            self.gradient_steps += 1
        return dict(stats, augment_copies=copies, batch_sequences=len(batch.rewards))

    def train_episode(self, episode: Episodes) -> dict[str, Any]:
        """Play one training episode, learn from it, and return its record (system-model §7 fields and more)."""
        sigma2 = self.noise_variance() if self.config.algorithm == "ddpg" else float("nan")
        experience, draws, env = self.play_training_episode(episode)
        record, _ = episode_record(self.scenario, env.positions[0], env.W[0], episode.target[0], episode.uav_end[0])
        stats = self.update(experience, draws)
        record.update(
            episode=self.finished_episodes,
            episode_hash=episode.hash(0),
            episode_return=float(np.sum(experience.rewards)),
            noise_var=sigma2,
            **stats,
        )
        self.finished_episodes += 1
        return record

    # Evaluation -----------------------------------------------------------------------------------------------

    def policy(self, uav_end: np.ndarray) -> "GreedyPolicy":
        """The noise-free policy for one episode whose destinations are ``uav_end`` (M, 2)."""
        return GreedyPolicy(self, uav_end)

    def evaluate(self, episodes: Episodes) -> list[dict[str, Any]]:
        """The noise-free policy played on a batch of episodes at once (the env's dynamics and straight-flight
        rule), scored by the harness's record function: one system-model §7 record per episode."""
        env = self.make_env(episodes)
        obs, hidden = env.reset(), None
        for _ in range(self.scenario.n_slots):
            y, hidden = self.actor_step(obs, hidden)
            obs, _, _, _ = env.step(y)
        records, _ = episode_records(self.scenario, env.positions, env.W, episodes.target, episodes.uav_end)
        return records

    # Persistence ----------------------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        state = {"actor": self.actor.state_dict()}
        if self.critic is not None:
            state["critic"] = self.critic.state_dict()
        if self.config.algorithm == "ac2":
            state["log_std"] = self.log_std.detach()
        elif self.config.algorithm == "ddpg":
            state["target_actor"] = self.target_actor.state_dict()
            state["target_critic"] = self.target_critic.state_dict()
        return state

    def save(self, directory: str | Path, scheme: str) -> Path:
        """Write ``weights.pt`` (tensors only) and ``config.json`` (scheme, agent config, scenario, counters)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        weights = {k: _to_cpu(v) for k, v in self.state_dict().items()}
        atomic_write(directory / "weights.pt", lambda tmp: torch.save(weights, tmp))
        write_json(directory / "config.json", {
            "scheme": scheme,
            "agent": self.config.to_dict(),
            "scenario": self.scenario.to_dict(),
            "seed": self.seed,
            "finished_episodes": self.finished_episodes,
            "finished_slots": self.finished_slots,
        })
        return directory


def _to_cpu(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _to_cpu(v) for k, v in value.items()}
    return value.detach().cpu()


def load(path: str | Path, device: str = "cpu") -> Agent:
    """Restore an agent written by ``Agent.save``; weights are read with ``torch.load(weights_only=True)``."""
    path = Path(path)
    try:
        meta = json.loads((path / "config.json").read_text())
        state = torch.load(path / "weights.pt", map_location=device, weights_only=True)
        agent = Agent(Scenario.from_mapping(meta["scenario"]), AgentConfig.from_dict(meta["agent"]), meta["seed"],
                      device)
        agent.actor.load_state_dict(state["actor"])
        if agent.critic is not None:
            agent.critic.load_state_dict(state["critic"])
        if agent.config.algorithm == "ac2":
            with torch.no_grad():
                agent.log_std.copy_(state["log_std"])
        elif agent.config.algorithm == "ddpg":
            agent.target_actor.load_state_dict(state["target_actor"])
            agent.target_critic.load_state_dict(state["target_critic"])
        agent.finished_episodes, agent.finished_slots = meta["finished_episodes"], meta["finished_slots"]
    except (OSError, ValueError, RuntimeError, KeyError, TypeError, pickle.UnpicklingError) as exc:
        # torch's messages run over several lines (a refused global explains weights_only at length)
        reason = f"missing {exc}" if isinstance(exc, KeyError) else (str(exc).strip().splitlines() or [repr(exc)])[0]
        raise ConfigError(f"agent: cannot read a saved agent at {path}: {reason}") from None
    return agent


class GreedyPolicy:
    """Noise-free decisions slot by slot, the actor's hidden state carried over the episode (methods.md §4).

    ``decide`` takes H_c (N, M), h_s (N,), U(t) (M, 2) and t, and returns W (N, M+N) at P_max and headings (M,)
    rad; the caller applies the straight-flight rule when the scheme applies it.
    """

    def __init__(self, agent: Agent, uav_end: np.ndarray) -> None:
        self.agent = agent
        self.uav_end = uav_end
        self.hidden: torch.Tensor | None = None

    def act(self, t: int, Hc: np.ndarray, hs: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, f = self.agent, self.agent.formulation
        obs = f.observe(Hc[None], hs[None], positions[None], t, self.uav_end[None], a.scenario, a.scale)
        y, self.hidden = a.actor_step(obs, self.hidden)
        W, headings = f.decode(y, Hc[None], hs[None], a.scenario)
        return W[0], headings[0]


def train_agent(scenario: Scenario, config: AgentConfig, episodes: Episodes, seed: int, device: str = "cpu",
                on_episode: Callable[[dict[str, Any]], None] = lambda record: None,
                beamformer: Beamformer | None = None, checkpoint_every: int = 0,
                on_checkpoint: Callable[[Agent, int], None] = lambda agent, episodes: None
                ) -> tuple[Agent, list[dict]]:
    """Train a fresh agent on ``episodes`` (train split); returns it and its training records: one per episode,
    or for APG one per gradient step, whose beams come from ``beamformer`` when the config's are the engine's.

    ``on_checkpoint(agent, finished records)`` is called after every ``checkpoint_every`` records (never when 0):
    train episodes for DDPG and AC2, gradient steps for APG; e.g. to score the policy on the val split.
    """
    agent = Agent(scenario, config, seed, device)
    if config.algorithm == "apg":
        if (beamformer is None) != (config.beams == "actor"):
            raise ValueError(f"train_agent: beams={config.beams!r} needs a beamformer exactly when not 'actor'")
        records = train_apg(agent.actor, agent.actor_optimiser, agent.rng, config, scenario, episodes, beamformer,
                            on_episode, checkpoint_every, lambda steps: on_checkpoint(agent, steps))
        agent.gradient_steps = config.gradient_steps
        agent.finished_episodes = config.gradient_steps * config.batch_episodes
        agent.finished_slots = agent.finished_episodes * scenario.n_slots
        return agent, records
    records = []
    for row in range(len(episodes)):  # in order: the training curve is the sequence of these records
        records.append(agent.train_episode(episodes.select([row])))
        on_episode(records[-1])
        if checkpoint_every and (row + 1) % checkpoint_every == 0:
            on_checkpoint(agent, row + 1)
    return agent, records
