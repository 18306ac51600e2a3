"""The method registry: the harness finds methods only through ``get(name)``."""

from __future__ import annotations

from lscbench.methods.base import Method
from lscbench.model.scenario import ConfigError

_REGISTRY: dict[str, type[Method]] = {}


def register(cls: type[Method]) -> type[Method]:
    """Class decorator: make ``cls`` available under ``cls.name``."""
    if not cls.name:
        raise ValueError(f"{cls.__qualname__} has no name")
    if cls.name in _REGISTRY and _REGISTRY[cls.name] is not cls:
        raise ValueError(f"method name {cls.name!r} is already registered")
    _REGISTRY[cls.name] = cls
    return cls


def names() -> list[str]:
    """Every registered method name, sorted."""
    return sorted(_REGISTRY)


def classes() -> list[type[Method]]:
    """Every registered method class, in the order of ``names()``: what a method is, without making one."""
    return [_REGISTRY[name] for name in names()]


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
