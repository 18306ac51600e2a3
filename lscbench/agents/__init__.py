"""The one learning core (methods.md §4–§5): every learning scheme is an ``AgentConfig`` of ``Agent``."""

from lscbench.agents.agent import Agent, GreedyPolicy, load, train_agent
from lscbench.agents.config import SCHEMES, AgentConfig

__all__ = ["SCHEMES", "Agent", "AgentConfig", "GreedyPolicy", "load", "train_agent"]
