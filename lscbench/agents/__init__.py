"""The one learning core (methods.md §4–§5): every learning scheme is an ``AgentConfig`` of ``Agent``.

The schemes (``SCHEMES``) import without torch, so that listing methods stays fast; ``Agent`` and the rest load
torch on first use.
"""

from lscbench.agents.config import SCHEMES, AgentConfig

__all__ = ["SCHEMES", "Agent", "AgentConfig", "GreedyPolicy", "load", "train_agent"]

_TORCH_NAMES = ("Agent", "GreedyPolicy", "load", "train_agent")


def __getattr__(name: str):
    if name in _TORCH_NAMES:
        from lscbench.agents import agent

        return getattr(agent, name)
    raise AttributeError(f"module 'lscbench.agents' has no attribute {name!r}")
