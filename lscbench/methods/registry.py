"""The method registry: the harness finds methods only through ``get(name)``.

Methods register with ``register``: lscbench's own when ``lscbench.methods`` is imported, and those of other
installed packages through the entry-point group ``lscbench.methods`` (``load_plugins``), whose every entry names a
``Method`` subclass (``package.module:Class``) or a module that registers its methods when imported.
"""

from __future__ import annotations

import inspect
import warnings
from importlib.metadata import entry_points

from lscbench.methods.base import Method, OracleMethod
from lscbench.model.scenario import ConfigError

ENTRY_POINT_GROUP = "lscbench.methods"

_REGISTRY: dict[str, type[Method]] = {}


def register(cls: type[Method]) -> type[Method]:
    """Class decorator: make ``cls`` available under ``cls.name``."""
    if not cls.name:
        raise ValueError(f"{cls.__qualname__} has no name")
    if cls.name in _REGISTRY and _REGISTRY[cls.name] is not cls:
        raise ValueError(f"method name {cls.name!r} is already registered")
    _REGISTRY[cls.name] = cls
    return cls


def load_plugins() -> list[str]:
    """Register the methods of every installed package's ``lscbench.methods`` entry points; returns their names.

    A plug-in that fails to load (a missing dependency, a clashing name) is left out with a warning naming it, so
    that one broken package does not take the benchmark down with it."""
    before = set(_REGISTRY)
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        try:
            target = entry.load()  # a module registers its methods as it is imported
            if inspect.isclass(target):
                if not issubclass(target, Method):
                    raise TypeError(f"{entry.value} is not a lscbench Method")
                register(target)
        except Exception as exc:  # noqa: BLE001 (any failure of foreign code: report it and go on)
            warnings.warn(f"lscbench: the method plug-in {entry.name!r} ({entry.value}) was not loaded: {exc}",
                          stacklevel=2)
    return sorted(set(_REGISTRY) - before)


def names() -> list[str]:
    """Every registered method name, sorted."""
    return sorted(_REGISTRY)


def classes() -> list[type[Method]]:
    """Every registered method class, in the order of ``names()``: what a method is, without making one."""
    return [_REGISTRY[name] for name in names()]


def describe(name: str) -> str:
    """One line on the method ``name`` for ``compare --list``: name, family, causal or oracle, the extra it needs,
    and its configuration."""
    cls = _REGISTRY[name]
    family = cls.family or cls.__module__.split(".")[0]
    kind = "oracle" if issubclass(cls, OracleMethod) else "causal"
    extra = f"extra {cls.extra}" if cls.extra else "no extra"
    width = max(map(len, _REGISTRY))
    return f"{name:<{width}}  {family:<12} {kind:<7} {extra:<9} {cls.configuration()}"


def get(name: str) -> Method:
    """A fresh instance of the method registered as ``name``."""
    if name not in _REGISTRY:
        raise ConfigError(f"methods: unknown method {name!r}; registered: {', '.join(names())}")
    return _REGISTRY[name]()


def parse_method_list(text: str) -> list[str]:
    """``a,b,c`` or ``all`` → validated method names, in the given order, without repeats."""
    if text.strip() == "all":
        return names()
    chosen = [part.strip() for part in text.split(",") if part.strip()]
    if not chosen:
        raise ConfigError(f"methods: no method named; registered: {', '.join(names())}")
    for name in chosen:
        get(name)
    return list(dict.fromkeys(chosen))
