"""The learning methods (methods.md §4–§5): each registered name is a configuration of the one core.

``fit`` trains on the train split (training seed = base seed + run) and returns the training records;
evaluation is the noise-free actor, its hidden state carried over the episode.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lscbench.agents.config import SCHEMES, AgentConfig
from lscbench.agents.tuned import load_tuned
from lscbench.episodes import make_episodes
from lscbench.methods.base import CausalMethod, Decision, FitContext, Mission, SlotState
from lscbench.methods.model_based import EngineBeams, fit_lambda, fit_straight_lambda, per_slot_target
from lscbench.methods.registry import register
from lscbench.model.channel import channel_vector, uav_channels
from lscbench.model.scenario import Scenario
from solvers.engine import solve_slots

if TYPE_CHECKING:
    from lscbench.agents import Agent, GreedyPolicy


class LearningMethod(CausalMethod):
    """A scheme of the learning core; subclasses only name their ``SCHEMES`` entry."""

    learning = True

    def __init__(self) -> None:
        self.agent: Agent | None = None

    @classmethod
    def config(cls) -> AgentConfig:
        return SCHEMES[cls.name]

    def agent_config(self, scenario: Scenario) -> AgentConfig:
        """The configuration this method trains with on ``scenario``."""
        return self.config()

    def training_records(self, training_episodes: int) -> int:
        """How many training records ``fit`` reports: one per train episode, or one per APG gradient step."""
        config = self.config()
        return config.gradient_steps if config.algorithm == "apg" else training_episodes

    def fit(self, scenario: Scenario, context: FitContext) -> list[dict]:
        return self.train(scenario, context)

    def train(self, scenario: Scenario, context: FitContext, beams=None) -> list[dict]:
        """Train ``self.agent`` on the profile's train episodes; ``beams`` (a ``rollout.Beamformer``) chooses the
        beams of APG's training rollouts when the config's come from the engine."""
        from lscbench.agents import train_agent  # torch loads here, not when the methods are listed

        episodes = make_episodes(scenario, context.training_episodes, seed=context.seed, split="train")
        self.agent, records = train_agent(scenario, self.agent_config(scenario), episodes, context.seed, context.device,
                                          context.on_training_episode, beams)
        return records

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator) -> "LearnedPolicy":
        if self.agent is None:
            raise RuntimeError(f"{self.name}: start_episode before fit")
        return LearnedPolicy(self.agent.policy(mission.uav_end))

    def save(self, directory: Path) -> None:
        if self.agent is None:
            raise RuntimeError(f"{self.name}: save before fit")
        self.agent.save(directory, self.name)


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
        decision = self.beams.decide(state)
        return Decision(decision.W, headings, solver_status=decision.solver_status)


class APGHybrid(LearningMethod):
    """``apg-hybrid`` (methods.md §9): headings learned as ``apg``'s; beams from the per-slot engine (unpolished in
    training, for speed; polished at evaluation).

    The engine's λ is fitted as ``sca-straight``'s is, against Γ_min raised by the config's ``snr_margin_db``:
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
        self.training_lam, _ = fit_straight_lambda(design, context)
        records = self.train(scenario, context, engine_beamformer(design, self.training_lam))
        episodes = make_episodes(scenario, context.fit_episodes, seed=context.seed, split="train")
        with torch.no_grad():
            flown = rollout(self.agent.actor, scenario, episodes, c.straight_rule, c.formulation()).positions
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

    def training_records(self, training_episodes: int) -> int:
        return training_episodes  # the study tunes DDPG or AC2: one record per train episode

    def check(self, scenario: Scenario) -> None:
        load_tuned(scenario)

    def agent_config(self, scenario: Scenario) -> AgentConfig:
        config, self.provenance = load_tuned(scenario)
        return config

    def fitted_parameters(self) -> dict:
        return {"tuned": self.provenance}


def _register_scheme(scheme: str) -> type[LearningMethod]:
    doc = f"The learning scheme {scheme!r}: {SCHEMES[scheme]!r}."
    base = APGHybrid if SCHEMES[scheme].beams == "engine" else LearningMethod
    cls = type(f"Scheme_{scheme.replace('-', '_')}", (base,),
               {"name": scheme, "straight_rule": SCHEMES[scheme].straight_rule, "__doc__": doc, "__module__": __name__})
    return register(cls)


for _scheme in SCHEMES:
    _register_scheme(_scheme)
