"""The method interface (methods.md §1).

A method is told the scenario constants and each episode's mission. A causal method is then asked, slot by slot,
for a ``Decision`` given what it may see in that slot (``SlotState``). The oracle method gets the whole episode,
its future target path included, and returns a ``Plan``. The harness applies every decision through the shared
dynamics and scores the result itself: no method reports its own score.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar, Protocol

import numpy as np

from lscbench.episodes import Episodes
from lscbench.model.scenario import Scenario
from lscbench.profiles import Profile


@dataclass(frozen=True)
class Mission:
    """Where the UAVs start and must end: uav_start, uav_end (M, 2) m."""

    uav_start: np.ndarray
    uav_end: np.ndarray


@dataclass(frozen=True)
class SlotState:
    """The state S(t) of slot t: H_c complex (N, M), h_s complex (N,) (H_s = h_s h_s^T), U(t) (M, 2) m."""

    t: int
    Hc: np.ndarray
    hs: np.ndarray
    positions: np.ndarray


@dataclass(frozen=True)
class Decision:
    """One slot's decision: W = [W_c, W_s] complex (N, M+N); headings (M,) rad, or None to fly straight."""

    W: np.ndarray
    headings: np.ndarray | None = None
    solver_status: str | None = None
    """What the method's solver said of this slot (``optimal``, ``optimal_inaccurate``, …), if it has one."""
    next_positions: np.ndarray | None = None
    """u(t+1) (M, 2) m, for a method that flies its own trajectory instead of headings (methods.md §1); each
    move must be at most v, and the record's speed and mission checks judge it as they judge an oracle's plan."""


@dataclass(frozen=True)
class Plan:
    """An oracle's whole episode: positions u(0 … T) (T+1, M, 2) m and W(0 … T−1) complex (T, N, M+N)."""

    positions: np.ndarray
    W: np.ndarray
    solver_status: list[str] | None = None
    """Per slot, what the method's solver said (``optimal``, ``optimal_inaccurate``, …), if it has one."""
    record_fields: dict[str, Any] = field(default_factory=dict)
    """Fields of the method's own (system-model §7) that the harness adds to the episode's record."""


@dataclass(frozen=True)
class FitContext:
    """What a method may use to prepare on the train split."""

    run: int
    """Run number; runs differ only in the training seed."""
    training_seed: int
    """Training seed = base seed + run (``Unit.seed`` is the base seed)."""
    training_episodes: int
    """The profile's training budget, in train-split episodes."""
    fit_episodes: int = 8
    """The profile's budget for the model-based fits that solve SCA on train episodes."""
    device: str = "cpu"
    """Torch device for learning methods."""
    simulated_episodes: int | None = None
    """The episodes a learner simulates over its ``training_episodes`` (rollouts of the env or the model, counted
    with repetition; methods.md §9's budgets), or None for the learner's own budget."""
    on_training_episode: Callable[[dict[str, Any]], None] = lambda record: None
    """Called with each training episode's record as soon as it exists (progress reporting)."""

    @property
    def base_seed(self) -> int:
        """The comparison's base seed (the eval episodes'), shared by all runs."""
        return self.training_seed - self.run


class EpisodePolicy(Protocol):
    """A causal method's decision maker for one episode; it may keep state across the episode's slots.

    A policy may also have ``record_fields() -> dict``: fields of the method's own (system-model §7) that the
    harness adds to the episode's record once the episode is played, e.g. whether its planned flights were found.
    """

    def decide(self, state: SlotState) -> Decision: ...


class Method:
    """Base of every method. Subclass ``CausalMethod`` or ``OracleMethod`` and register it (``registry.register``,
    or the entry-point group ``lscbench.methods`` from another package); docs/adding-a-method.md is the contract."""

    name: ClassVar[str] = ""
    family: ClassVar[str] = ""
    """What kind of method it is, as ``compare --list`` shows it (``reference``, ``model-based``, ``learning``,
    ``sb3``); empty: the top-level package that defines it (a plug-in's)."""
    extra: ClassVar[str | None] = None
    """The optional extra of lscbench the method needs (``rl`` for Stable-Baselines3), or None."""
    oracle: ClassVar[bool] = False
    learning: ClassVar[bool] = False
    nlp: ClassVar[bool] = False
    """Whether the method's plan passes through the CasADi/IPOPT trajectory NLP. Such numbers repeat exactly on one
    machine, but across CPUs only to about the NLP's own tolerance, so the regression check holds them to theirs."""
    straight_rule: ClassVar[bool] = True
    """Whether the harness applies the straight-flight rule of system-model §3 to the method's headings."""
    safety: ClassVar[bool] = False
    """Whether the harness flies the method's headings through the safety layer (methods.md §9): a
    ``<name>-safe`` method, made by ``lscbench.methods.safe``."""
    fit_seconds_per_episode: ClassVar[float] = 0.0
    """Scheduling estimate (harness §3): seconds of ``fit`` per episode that ``fit_work`` counts, on one core at
    the default preset's size; only the order of units depends on it."""
    eval_seconds_per_episode: ClassVar[float] = 1.0
    """Scheduling estimate: seconds to play and score one eval episode, as above."""
    episodes_per_unit: ClassVar[int | None] = None
    """Set by a method with nothing to fit whose episodes are slow: the harness then splits its eval episodes into
    units of this many, so that workers overlap them (harness §3)."""

    @classmethod
    def configuration(cls) -> str:
        """What makes this method what it is, in one line for ``compare --list``: its settings where a factory made
        it (a learning scheme's configuration, an SB3 algorithm), else the first line of its docstring."""
        text = " ".join((cls.__doc__ or "").split())
        return text.split(". ")[0].removesuffix(".")

    def check(self, scenario: Scenario) -> None:
        """Refuse, with a one-line ``ConfigError``, what this method cannot run (a missing optional extra, a
        missing tuned file): the harness asks before any work starts."""

    def settings(self, scenario: Scenario) -> dict:
        """What decides this method's results on ``scenario`` beyond the code and a unit's scenario, profile, seed
        and run: values read from a committed file (a tuned configuration). Part of a unit's identity, so that
        ``--resume`` never keeps a unit made under other settings; none by default."""
        return {}

    def fit_work(self, profile: Profile, simulated_episodes: int | None = None) -> int:
        """The episodes ``fit`` works through at ``profile``, which ``fit_seconds_per_episode`` prices: the
        profile's fit episodes (the λ fits); a learner counts its training records (at ``simulated_episodes``)."""
        return profile.fit_episodes

    def fit(self, scenario: Scenario, context: FitContext) -> list[dict]:
        """Prepare on the train split; returns one training record per training episode (none by default)."""
        return []

    def fitted_parameters(self) -> dict:
        """Values fitted on the train split (λ, ρ, …), recorded in meta.json."""
        return {}

    def training_used(self) -> dict:
        """What ``fit`` trained on, for a learner: ``train_episodes`` (distinct train episodes), ``simulated_episodes``
        (episodes played in the env or rolled out through the model, with repetition) and ``gradient_steps``
        (optimiser steps of its main network); the harness adds them to every eval record. None by default."""
        return {}

    def save(self, directory: Path) -> None:
        """Write what ``fit`` trained into ``directory`` (learning methods)."""
        raise NotImplementedError(f"{self.name} has nothing to save")


class CausalMethod(Method):
    """A method that decides slot by slot from what it has seen so far."""

    chooses_headings: ClassVar[bool] = True
    """False for a method that flies its own trajectory by ``Decision.next_positions``: the safety layer, which
    guards headings, has nothing to change there, and the method gets no ``-safe`` variant."""

    def start_episode(self, scenario: Scenario, mission: Mission, rng: np.random.Generator) -> EpisodePolicy:
        raise NotImplementedError


class OracleMethod(Method):
    """A method that sees the whole eval episode before slot 0."""

    oracle: ClassVar[bool] = True

    def plan(self, scenario: Scenario, episode: Episodes, rng: np.random.Generator) -> Plan:
        """Plan the single episode in ``episode`` (a batch of one)."""
        raise NotImplementedError
