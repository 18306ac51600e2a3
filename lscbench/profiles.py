"""Training budgets (methods.md §7)."""

from __future__ import annotations

from dataclasses import dataclass

from lscbench.scenario import ConfigError


@dataclass(frozen=True)
class Profile:
    """A training budget and a number of runs (training seeds) per learning method."""

    name: str
    training_episodes: int
    runs: int


PROFILES = {
    "smoke": Profile("smoke", training_episodes=20, runs=1),
    "quick": Profile("quick", training_episodes=300, runs=2),
    "paper": Profile("paper", training_episodes=5000, runs=20),
}


def get_profile(name: str) -> Profile:
    """The profile called ``name``."""
    if name not in PROFILES:
        raise ConfigError(f"profile: must be one of {', '.join(PROFILES)}, got {name!r}")
    return PROFILES[name]
