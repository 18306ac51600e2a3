"""The learning methods (methods.md §4–§5): each registered name is a configuration of the one core.

``fit`` trains on the train split (training seed = base seed + run) and returns the training records;
evaluation is the noise-free actor, its hidden state carried over the episode.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lscbench.agents.config import SCHEMES, AgentConfig
from lscbench.episodes import make_episodes
from lscbench.methods.base import CausalMethod, Decision, FitContext, Mission, SlotState
from lscbench.methods.registry import register
from lscbench.scenario import Scenario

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

    def fit(self, scenario: Scenario, context: FitContext) -> list[dict]:
        from lscbench.agents import train_agent  # torch loads here, not when the methods are listed

        episodes = make_episodes(scenario, context.training_episodes, seed=context.seed, split="train")
        self.agent, records = train_agent(scenario, self.config(), episodes, context.seed, context.device,
                                          context.on_training_episode)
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


def _register_scheme(scheme: str) -> type[LearningMethod]:
    doc = f"The learning scheme {scheme!r}: {SCHEMES[scheme]!r}."
    cls = type(f"Scheme_{scheme.replace('-', '_')}", (LearningMethod,),
               {"name": scheme, "constrained": SCHEMES[scheme].constrained, "__doc__": doc, "__module__": __name__})
    return register(cls)


for _scheme in SCHEMES:
    _register_scheme(_scheme)
