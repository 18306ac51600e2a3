"""``<name>-safe`` (methods.md §9): every registered causal method that chooses headings, flown through the
safety layer (``lscbench.model.safety``), and registered under its name with the suffix ``-safe``.

A variant is its method with ``safety`` on: the harness plays its headings through the layer of ``BatchEnv``,
and a learner trains with the layer in its environment too (``AgentConfig.safety``; the Stable-Baselines3
learners' env is wrapped in ``SafetyLayer``), so that it learns under what the layer will do. Methods that fly
their own trajectories (``zf-direct``, ``sca-direct``) or plan whole episodes (the oracle) have no headings for
the layer to guard, and no variant; nor does one that flies without the straight-flight rule (``deeplsc-cne``),
through which the layer keeps missions reachable.
"""

from __future__ import annotations

import dataclasses

from lscbench.agents.config import AgentConfig
from lscbench.methods.base import CausalMethod
from lscbench.methods.learning import LearningMethod
from lscbench.methods.registry import classes, register
from lscbench.model.scenario import Scenario

SUFFIX = "-safe"


def safe_variant(method: type[CausalMethod]) -> type[CausalMethod]:
    """The class of ``<method.name>-safe``: ``method`` with the safety layer on, in play and in training."""
    variant = type(method.__name__ + "Safe", (method,), {
        "name": method.name + SUFFIX, "safety": True, "__module__": __name__,
        "__doc__": f"``{method.name}`` flown through the safety layer (methods.md §9)."})
    variant.configuration = classmethod(lambda cls: f"{method.name} flown through the safety layer")
    if issubclass(method, LearningMethod):
        def config(cls) -> AgentConfig:
            return dataclasses.replace(method.config(), safety=True)

        def agent_config(self, scenario: Scenario) -> AgentConfig:
            return dataclasses.replace(method.agent_config(self, scenario), safety=True)

        variant.config, variant.agent_config = classmethod(config), agent_config
    return variant


def guarded_methods() -> list[type[CausalMethod]]:
    """The registered causal methods that choose headings under the straight-flight rule and are not already
    guarded. The layer keeps missions reachable through the rule (``lscbench.model.safety``), so a method that
    flies without it (``deeplsc-cne``) has no variant: guarded, it missed its mission in every episode."""
    return [cls for cls in classes()
            if issubclass(cls, CausalMethod) and cls.chooses_headings and cls.straight_rule and not cls.safety]


for _method in guarded_methods():
    register(safe_variant(_method))
