"""Methods: the registry, the interface, and one module per family.

Adding a method is one new module here and one import line below, or an entry point of group ``lscbench.methods``
in another package (docs/adding-a-method.md).
"""

from lscbench.methods.base import (
    CausalMethod,
    Decision,
    EpisodePolicy,
    FitContext,
    Method,
    Mission,
    OracleMethod,
    Plan,
    SlotState,
)
from lscbench.methods.registry import describe, get, load_plugins, names, parse_method_list, register

from lscbench.methods import learning, model_based, reference, sb3  # noqa: E402,F401  (registers the methods)

load_plugins()  # other packages' methods, before the -safe variants so that theirs get one too
from lscbench.methods import safe  # noqa: E402,F401  (last: a -safe variant of each method above)

__all__ = [
    "CausalMethod",
    "Decision",
    "EpisodePolicy",
    "FitContext",
    "Method",
    "Mission",
    "OracleMethod",
    "Plan",
    "SlotState",
    "describe",
    "get",
    "load_plugins",
    "names",
    "parse_method_list",
    "register",
]
