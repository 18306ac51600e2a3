"""Training budgets (methods.md §7)."""

from __future__ import annotations

from dataclasses import dataclass

from lscbench.model.scenario import ConfigError


@dataclass(frozen=True)
class Profile:
    """A training budget and a number of runs (training seeds) per learning method."""

    name: str
    training_episodes: int
    """Train-split episodes a learning method may use (methods.md §7)."""
    runs: int
    """Runs (training seeds) per learning method."""
    fit_episodes: int
    """Train-split episodes on which the SCA-based methods fit λ (a λ search of the fast engine each)."""


PROFILES = {
    "smoke": Profile("smoke", training_episodes=20, runs=1, fit_episodes=2),
    # methods.md §3: at least 40 fit episodes in quick and paper, so that 95 % is a quantile, not a maximum.
    "quick": Profile("quick", training_episodes=300, runs=2, fit_episodes=40),
    "paper": Profile("paper", training_episodes=5000, runs=20, fit_episodes=100),
}


def get_profile(name: str) -> Profile:
    """The profile called ``name``."""
    if name not in PROFILES:
        raise ConfigError(f"profile: must be one of {', '.join(PROFILES)}, got {name!r}")
    return PROFILES[name]
