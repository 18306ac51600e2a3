"""The learning methods (methods.md §4–§5): each registered name is a configuration of the one core.

``fit`` trains on the train split (training seed = base seed + run) and returns the training records;
evaluation is the noise-free actor, its hidden state carried over the episode.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lscbench.agents.config import SCHEMES, AgentConfig
from lscbench.agents.tuned import load_tuned, tuned_table
from lscbench.episodes import make_episodes
from lscbench.methods.base import CausalMethod, Decision, FitContext, Mission, SlotState
from lscbench.methods.model_based import EngineBeams, fit_lambda, fit_train_lambda, per_slot_target
from lscbench.methods.registry import register
from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.scenario import Scenario
from lscbench.profiles import Profile
from solvers.engine import solve_slots

if TYPE_CHECKING:
    from lscbench.agents import Agent, GreedyPolicy

VAL_CHECKPOINTS = 20
"""Val scorings per training run, evenly spaced over its records (train episodes, or APG gradient steps)."""
VAL_EPISODES = 16
"""Val-split episodes of each scoring, the same for every run (base seed, not training seed)."""


class LearningMethod(CausalMethod):
    """A scheme of the learning core; subclasses only name their ``SCHEMES`` entry."""

    learning = True
    family = "learning"
    fit_seconds_per_episode = 1.0  # committed quick units: 0.05 (ac2) to 4 (deeplsc-cne) s per training record

    def __init__(self) -> None:
        self.agent: Agent | None = None
        self.used: dict = {}

    @classmethod
    def config(cls) -> AgentConfig:
        return SCHEMES[cls.name]

    @classmethod
    def configuration(cls) -> str:
        """The scheme's ``AgentConfig`` where it differs from the defaults (the paper's Table I)."""
        return configuration_text(cls.config())

    def agent_config(self, scenario: Scenario) -> AgentConfig:
        """The configuration this method trains with on ``scenario`` at quick's number of train episodes."""
        return self.config()

    def training_records(self, training_episodes: int, simulated_episodes: int | None = None) -> int:
        """How many training records ``fit`` reports: one per simulated episode (by default one per train episode),
        or one per APG gradient step."""
        config = budgeted(self.config(), training_episodes, simulated_episodes)
        return config.gradient_steps if config.algorithm == "apg" else simulated_episodes or training_episodes

    def fit_work(self, profile: Profile, simulated_episodes: int | None = None) -> int:
        return self.training_records(profile.training_episodes, simulated_episodes)

    def fit(self, scenario: Scenario, context: FitContext) -> list[dict]:
        return self.train(scenario, context)

    def training_used(self) -> dict:
        return self.used

    def train(self, scenario: Scenario, context: FitContext, beamformer=None) -> list[dict]:
        """Train ``self.agent`` on the profile's train episodes; ``beamformer`` (a ``rollout.Beamformer``) chooses the
        beams of APG's training rollouts when the config's come from the engine."""
        from lscbench.agents import train_agent  # torch loads here, not when the methods are listed

        config = budgeted(self.agent_config(scenario), context.training_episodes, context.simulated_episodes)
        episodes = make_episodes(scenario, context.training_episodes, seed=context.training_seed, split="train")
        if config.algorithm != "apg" and context.simulated_episodes is not None:
            # DDPG and AC2 play the train episodes in order, and again from the first, until the budget is spent.
            episodes = episodes.select(np.arange(context.simulated_episodes) % len(episodes))
        every = max(1, self.training_records(context.training_episodes, context.simulated_episodes)
                    // VAL_CHECKPOINTS)
        # apg-hybrid's actor beams are not the ones it plays: a val score of them would describe another policy.
        curve = ValCurve(scenario, context.base_seed, every if config.beams == "actor" else 0)
        self.agent, records = train_agent(scenario, config, episodes, context.training_seed, context.device,
                                          context.on_training_episode, beamformer, curve.every, curve)
        self.used = {"train_episodes": len(set(episodes.index.tolist())),
                     "simulated_episodes": self.agent.finished_episodes, "gradient_steps": self.agent.gradient_steps}
        return curve.annotate(records)

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator) -> "LearnedPolicy":
        if self.agent is None:
            raise RuntimeError(f"{self.name}: start_episode before fit")
        return LearnedPolicy(self.agent.policy(mission.uav_end))

    def save(self, directory: Path) -> None:
        if self.agent is None:
            raise RuntimeError(f"{self.name}: save before fit")
        self.agent.save(directory, self.name)


def budgeted(config: AgentConfig, training_episodes: int, simulated_episodes: int | None) -> AgentConfig:
    """``config`` at a profile's ``training_episodes`` and, when given, a budget of ``simulated_episodes``."""
    config = config.for_train_episodes(training_episodes)
    return config if simulated_episodes is None else config.for_simulated_episodes(simulated_episodes)


def configuration_text(config: AgentConfig) -> str:
    """``algorithm; field=value, ...`` for the fields of ``config`` that differ from ``AgentConfig()``'s."""
    default = AgentConfig()
    changed = [f"{f.name}={getattr(config, f.name)}" for f in dataclasses.fields(config)
               if f.name != "algorithm" and getattr(config, f.name) != getattr(default, f.name)]
    return config.algorithm + (f"; {', '.join(changed)}" if changed else "; the paper's Table I")


class ValCurve:
    """The sample-efficiency curve of one training run (harness §6): the noise-free policy scored on
    ``VAL_EPISODES`` val episodes after every ``every`` training records, with the training wall time spent so
    far, the scoring itself left out.

    The val split is only watched here, never used to choose anything, so system-model §8's rule that it serves
    tuning alone (against which the eval split stays untouched) holds in spirit; harness §6 asks for this use.
    """

    def __init__(self, scenario: Scenario, base_seed: int, every: int) -> None:
        self.every = every
        self.val = make_episodes(scenario, VAL_EPISODES, seed=base_seed, split="val") if every else None
        self.started, self.scoring_s = time.perf_counter(), 0.0
        self.points: dict[int, dict[str, float]] = {}

    def __call__(self, agent: "Agent", finished: int) -> None:
        tic = time.perf_counter()
        records = agent.evaluate(self.val)
        apg = agent.config.algorithm == "apg"  # a record is a gradient step on batch_episodes model rollouts
        self.points[finished] = {
            "val_after_episodes": finished * (agent.config.batch_episodes if apg else 1),
            "val_sum_rate": float(np.mean([r["sum_rate"] for r in records])),
            "val_sensing_ok": float(np.mean([r["sensing_ok"] for r in records])),
            "val_feasible": float(np.mean([r["feasible"] for r in records])),
            "train_wall_s": tic - self.started - self.scoring_s,
        }
        self.scoring_s += time.perf_counter() - tic

    def annotate(self, records: list[dict]) -> list[dict]:
        """``records`` with the val columns on the record after which each checkpoint was scored."""
        return [dict(record, **self.points.get(row + 1, {})) for row, record in enumerate(records)]


class LearnedPolicy:
    def __init__(self, greedy: GreedyPolicy) -> None:
        self.greedy = greedy

    def decide(self, state: SlotState) -> Decision:
        return Decision(*self.greedy.act(state.t, state.Hc, state.hs, state.positions))


def engine_beamformer(design: Scenario, lam: float):
    """A ``rollout.Beamformer``: the engine's unpolished beams at ``lam`` for detached torch channels."""
    import torch

    target = per_slot_target(design)

    def engine(Hc: torch.Tensor, hs: torch.Tensor) -> torch.Tensor:
        batch = Hc.shape[:-2]
        fast = solve_slots(Hc.reshape(-1, *Hc.shape[-2:]).cpu().numpy(), hs.reshape(-1, hs.shape[-1]).cpu().numpy(),
                           design, lam=lam, snr_target=target)
        return torch.as_tensor(fast.W.reshape(batch + fast.W.shape[-2:]), device=Hc.device)

    return engine


class HybridPolicy:
    """Headings from the learned actor, beams from the engine at the fitted λ (SDR/SCA-polished)."""

    def __init__(self, greedy: GreedyPolicy, beams: EngineBeams) -> None:
        self.greedy, self.beams = greedy, beams

    def decide(self, state: SlotState) -> Decision:
        _, headings = self.greedy.act(state.t, state.Hc, state.hs, state.positions)
        W, status = self.beams.beams(state)
        return Decision(W, headings, solver_status=status)


class APGHybrid(LearningMethod):
    """``apg-hybrid`` (methods.md §9): headings learned as ``apg``'s; beams from the per-slot engine (unpolished in
    training, for speed; polished at evaluation).

    The engine's λ is fitted as ``sca-direct``'s is, against Γ_min raised by the config's ``snr_margin_db``:
    learned flights vary more between episodes than straight ones, and the margin keeps the 95 % train coverage
    from turning into fewer met eval episodes. Training uses the λ of straight flights; better channels draw the
    engine's power away from sensing, so the evaluation λ is fitted afresh, the same way, on the learned flights
    of the same train episodes.
    """

    def __init__(self) -> None:
        super().__init__()
        self.lam, self.regimes = 0.0, []
        self.training_lam = 0.0

    def fit(self, scenario: Scenario, context: FitContext) -> list[dict]:
        import torch

        from lscbench.agents.rollout import rollout

        c = self.config()
        design = c.design(scenario)
        self.training_lam, _ = fit_train_lambda(design, context)
        records = self.train(scenario, context, engine_beamformer(design, self.training_lam))
        episodes = make_episodes(scenario, context.fit_episodes, seed=context.training_seed, split="train")
        with torch.no_grad():
            flown = rollout(self.agent.actor, scenario, episodes, c.straight_rule, c.formulation(),
                            safety=c.safety).positions
        Hc = uav_channels(flown[:, :-1].cpu().numpy(), scenario)
        hs = channel_vector(episodes.target[:, :-1], scenario)
        self.lam, self.regimes = fit_lambda(Hc, hs, design)
        return records

    def fitted_parameters(self) -> dict:
        return {"lambda": self.lam, "training_lambda": self.training_lam, "fit_episodes": len(self.regimes),
                "train_regimes": self.regimes}

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator) -> HybridPolicy:
        if self.agent is None:
            raise RuntimeError(f"{self.name}: start_episode before fit")
        return HybridPolicy(self.agent.policy(mission.uav_end), EngineBeams(self.config().design(scenario), self.lam))


@register
class TunedDeepLSC(LearningMethod):
    """``deeplsc-tuned`` (methods.md §9): the core with the configuration ``python -m lscbench.tune`` committed for
    the scenario (``lscbench/agents/tuned/``); a scenario without one is refused before any work."""

    name = "deeplsc-tuned"

    def __init__(self) -> None:
        super().__init__()
        self.provenance: dict = {}

    @classmethod
    def configuration(cls) -> str:
        return "the configuration python -m lscbench.tune committed for the scenario (lscbench/agents/tuned/)"

    def training_records(self, training_episodes: int, simulated_episodes: int | None = None) -> int:
        return simulated_episodes or training_episodes  # the study tunes DDPG or AC2: one record per episode

    def check(self, scenario: Scenario) -> None:
        load_tuned(scenario)

    def settings(self, scenario: Scenario) -> dict:
        return {"tuned_agent": tuned_table(scenario)[0]}  # a retuned file trains another agent

    def agent_config(self, scenario: Scenario) -> AgentConfig:
        config, self.provenance = load_tuned(scenario)
        return config

    def fitted_parameters(self) -> dict:
        return {"tuned": self.provenance}


def _register_scheme(scheme: str) -> type[LearningMethod]:
    """The factory of the learning schemes: one class per entry of ``agents.config.SCHEMES``, named after it, whose
    configuration that entry is (``compare --list`` shows it); APG with engine beams gets ``APGHybrid``'s fit."""
    doc = f"The learning scheme {scheme!r}: {SCHEMES[scheme]!r}."
    base = APGHybrid if SCHEMES[scheme].beams == "engine" else LearningMethod
    cls = type(f"Scheme_{scheme.replace('-', '_')}", (base,),
               {"name": scheme, "straight_rule": SCHEMES[scheme].straight_rule, "__doc__": doc, "__module__": __name__})
    return register(cls)


for _scheme in SCHEMES:
    _register_scheme(_scheme)
