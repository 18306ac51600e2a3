"""Which comparisons the figures need, and reading their results directories.

Every row of a results directory carries its scenario's fields as columns (``Scenario.columns``), so a figure
selects its rows by scenario: Fig. 3, Table II and Fig. 4 use the base scenario; Fig. 5 / Table III the rows
that differ from it in ``n_uavs`` only; Fig. 6 / Table IV those that differ in ``n_slots`` only. The base
scenario, the M = 4 point of Fig. 5 and the T = 40 point of Fig. 6, is computed once.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from lscbench.episodes import Episodes, make_episodes
from lscbench.harness.results import TABLES, UNITS, read_unit_folder
from lscbench.model.scenario import ConfigError, Scenario

LEARNERS = ("deeplsc", "deeplsc-cne", "deeplsc-cer", "deeplsc-w", "ac2")
"""The paper's five schemes, in its order."""
BEYOND = ("apg", "apg-hybrid", "deeplsc-tuned")
"""The learners of methods.md §9 that the whole grid runs."""
SB3 = tuple(f"sb3-{a}{s}" for a in ("td3", "sac", "ppo", "recurrentppo") for s in ("", "-shaped"))
"""The SB3 reference learners, run on the base scenario only."""
HYBRIDS = ("ppo-hybrid", "td3-hybrid")
"""The model-free hybrids (SB3 headings, optimised beams), run on the base scenario only."""
SAFE = ("random-safe", "deeplsc-safe", "deeplsc-tuned-safe", "apg-safe", "apg-hybrid-safe", "ppo-hybrid-safe",
        "td3-hybrid-safe")
"""Causal methods played through the safety layer (methods.md §9), run on the base scenario only."""
SWEEP = ("sb3-ppo-shaped", "sb3-sac-shaped", "deeplsc-tuned", "ppo-hybrid", "td3-hybrid", "apg")
"""The learners of the experience sweep (methods.md §9), each trained at several budgets of simulated episodes."""
EXPERIENCE = "experience"
"""The folder, under a profile's results, of the experience sweep's ``compare --out`` folders (one per budget)."""
DIRECT = "sca-direct"
"""The causal reference: optimised beams on the direct flights (methods.md §3)."""
MODEL_BASED = ("zf-direct", DIRECT, "sca")
ORACLE = "sca"
RANDOM = "random"
HYBRID = "apg-hybrid"
"""Learned headings with the engine's beams: a learner, but not one whose beams were learned."""
MODEL_GRADIENT = ("apg", HYBRID)
"""Learners trained through the model's own gradients rather than from sampled rewards alone."""
# sca first: it is the longest unit, so starting it first keeps the pool's workers busy to the end.
RUN_ORDER = ("sca", DIRECT, "zf-direct", RANDOM, *LEARNERS, *BEYOND)


@dataclass(frozen=True)
class PlannedRun:
    """One comparison the figures need: its results folder name, its sweep (none for the base scenario) and its
    methods."""

    name: str
    field: str | None
    values: tuple[int, ...]
    methods: tuple[str, ...] = RUN_ORDER

    def sweeps(self) -> dict[str, list[int]]:
        """The ``sweeps`` argument of ``lscbench.run`` for this comparison."""
        return {self.field: list(self.values)} if self.field else {}

    def overrides(self, base_overrides: dict[str, Any]) -> dict[str, Any]:
        """The base scenario's overrides without the swept field, which the sweep sets (it would be given twice)."""
        return {name: value for name, value in base_overrides.items() if name != self.field}


# The paper's grids (§V-C, §V-D) around the base scenario, which is computed once, in its own folder, with the
# SB3 references beside the grid's methods; figures find each point by its scenario columns, not its folder.
PLAN = (
    PlannedRun("default", None, (), RUN_ORDER + HYBRIDS + SB3 + SAFE),
    PlannedRun("vs-n_uavs", "n_uavs", (2, 3, 5)),
    PlannedRun("vs-n_slots", "n_slots", (50, 60, 70)),
)


@dataclass(frozen=True)
class StoredResults:
    """The rows of the finished units of one or more results directories, each (scenario, method, run, episode
    [, slot]) once.

    episodes, slots, curves: the tables of harness §1, with the scenario columns on every row.
    train_s: training seconds per (scenario_hash, method), summed over runs.
    profiles: the names of the profiles the units were made with.
    """

    episodes: pd.DataFrame
    slots: pd.DataFrame
    curves: pd.DataFrame
    train_s: dict[tuple[str, str], float]
    profiles: set[str]


KEYS = {
    "episodes": ["scenario_hash", "method", "run", "episode"],
    "slots": ["scenario_hash", "method", "run", "episode", "slot"],
    "curves": ["scenario_hash", "method", "run", "episode"],
}


def plan_points(base: Scenario, plan: tuple[PlannedRun, ...] = PLAN) -> list[tuple[Scenario, PlannedRun]]:
    """Every scenario of ``plan`` around ``base``, with the comparison that runs it."""
    return [(base.replace(**{c.field: v}) if c.field else base, c)
            for c in plan for v in (c.values if c.field else (None,))]


def plan_scenarios(base: Scenario, plan: tuple[PlannedRun, ...] = PLAN) -> dict[str, Scenario]:
    """The scenarios of ``plan`` around ``base``, by content hash."""
    return {s.content_hash(): s for s, _ in plan_points(base, plan)}


def planned_methods(base: Scenario, plan: tuple[PlannedRun, ...] = PLAN) -> dict[tuple[int, int], tuple[str, ...]]:
    """The methods ``plan`` runs at each (n_uavs, n_slots) around ``base``."""
    return {(s.n_uavs, s.n_slots): c.methods for s, c in plan_points(base, plan)}


def load_results(directories: list[Path], scenarios: dict[str, Scenario], source: str = "--results") -> StoredResults:
    """The finished units (``units/*/unit.json``, harness §3) of ``directories``, each a ``compare --out``
    folder, read straight from the unit folders, so that committed units are results without an assembly step.

    A unit's rows get the columns of its scenario, found by hash in ``scenarios`` or in the folder's meta.json;
    a unit of another scenario is left out. A unit stored in two folders counts once. A folder without finished
    units is an error naming it, and so are two units that play the same eval episodes of one (scenario, method,
    run), as a stale unit beside the one that replaced it under another key (a retuned ``deeplsc-tuned``): which
    to keep is not for the reader to guess. ``source`` names, in those errors, where the folders came from.
    """
    frames: dict[str, list[pd.DataFrame]] = {name: [] for name in TABLES}
    train_s: dict[tuple[str, str], float] = {}
    profiles, seen = set(), set()
    played: dict[tuple[str, str, int], list[tuple[range, Path]]] = {}
    for directory in map(Path, directories):
        records = sorted((directory / UNITS).glob("*/unit.json"))
        if not records:
            raise ConfigError(f"{source}: {directory} holds no finished units ({UNITS}/*/unit.json)")
        known = dict(scenarios)
        if (directory / "meta.json").is_file():
            known.update(recorded_scenarios(directory))
        for path in records:
            record = json.loads(path.read_text())
            scenario_hash, method = record["unit"]["scenario_hash"], record["unit"]["method"]
            if scenario_hash not in known or path.parent.name in seen:
                continue
            seen.add(path.parent.name)
            _claim(played, record["unit"], path.parent, source)
            profiles.add(record["unit"]["profile"]["name"])
            train_s[(scenario_hash, method)] = train_s.get((scenario_hash, method), 0.0) + record["train_s"]
            columns = dict(known[scenario_hash].columns(), scenario_hash=scenario_hash)
            for name, frame in read_unit_folder(path.parent, known[scenario_hash])[0].items():
                if len(frame):
                    frames[name].append(frame.assign(**columns))
    tables = {name: pd.concat(parts, ignore_index=True).drop_duplicates(KEYS[name], ignore_index=True)
              if parts else pd.DataFrame(columns=KEYS[name]) for name, parts in frames.items()}
    return StoredResults(**tables, train_s=train_s, profiles=profiles)


def _claim(played: dict[tuple[str, str, int], list[tuple[range, Path]]], unit: dict, folder: Path,
           source: str) -> None:
    """Record that the unit of ``unit.json``'s identity ``unit``, stored in ``folder``, plays its eval episodes;
    a ``ConfigError`` naming both folders where another unit already plays one of them."""
    episodes = range(*unit.get("block", (0, unit["n_episodes"])))
    owner = (unit["scenario_hash"], unit["method"], unit["run"])
    for other, where in played.setdefault(owner, []):
        if range(max(episodes.start, other.start), min(episodes.stop, other.stop)):
            raise ConfigError(f"{source}: {where} and {folder} both hold {unit['method']} run {unit['run']} on "
                              f"scenario {unit['scenario_hash']}; remove the stale one")
    played[owner].append((episodes, folder))


def select(frame: pd.DataFrame, base: Scenario, vary: str | None = None) -> pd.DataFrame:
    """The rows of ``frame`` whose scenario equals ``base`` in every field except ``vary``."""
    keep = pd.Series(True, index=frame.index)
    for column, value in base.columns().items():
        if column != vary:
            keep &= frame[column] == value
    return frame[keep]


def methods_present(frame: pd.DataFrame) -> list[str]:
    """The methods in ``frame``: the paper's schemes and the model-based ones in a fixed order, then any other."""
    known = [*LEARNERS, *BEYOND, *HYBRIDS, *SB3, *MODEL_BASED, RANDOM, *SAFE]
    found = list(dict.fromkeys(frame["method"]))
    return [m for m in known if m in found] + [m for m in found if m not in known]


def recorded_episode(scenario: Scenario, rows: pd.DataFrame) -> Episodes:
    """The seeded eval episode (system-model §8) that ``rows`` (slots of one scenario and episode) recorded,
    with its start and destination; a ConfigError if its hash differs from the recorded one, so that a
    trajectory is never paired with another episode's endpoints."""
    episode = make_episodes(scenario, 1, seed=int(rows["seed"].iloc[0]), first=int(rows["episode"].iloc[0]))
    if episode.hash(0) != rows["episode_hash"].iloc[0]:
        raise ConfigError(f"--scenario: eval episode {rows['episode'].iloc[0]} of the base scenario does not match "
                          f"the recorded one (hash {rows['episode_hash'].iloc[0]})")
    return episode


def recorded_scenarios(directory: Path) -> dict[str, Scenario]:
    """The scenarios of a ``compare --out`` folder, from its meta.json, by scenario_hash."""
    meta = json.loads((Path(directory) / "meta.json").read_text())
    return {s["scenario_hash"]: Scenario.from_mapping({k: v for k, v in s.items() if k != "scenario_hash"})
            for s in meta["scenarios"]}


def read_results(path: Path | str) -> tuple[StoredResults, dict[str, Scenario]]:
    """The results under ``path``, a ``compare --out`` folder or a folder of them (the published
    ``benchmarks/results/<profile>``), and the scenarios present, by hash: those of ``PLAN`` around the
    ``default`` preset and those the folders' meta.json record. For notebooks and other readers."""
    path = Path(path)
    folders = [path] if (path / UNITS).is_dir() else [p for p in sorted(path.iterdir()) if (p / UNITS).is_dir()]
    scenarios = plan_scenarios(Scenario.preset("default"))
    for folder in folders:
        if (folder / "meta.json").is_file():
            scenarios.update(recorded_scenarios(folder))
    results = load_results(folders, scenarios, source="path")
    present = set(results.episodes["scenario_hash"])
    return results, {h: s for h, s in scenarios.items() if h in present}


def load_sweep(root: Path, base: Scenario) -> pd.DataFrame:
    """The eval episode rows of the experience sweep under ``root`` / ``EXPERIENCE`` (its ``compare --out``
    folders, any number of them), for the base scenario, each with the ``budget`` of simulated episodes its unit
    asked for and the unit's ``train_s`` (one run's training seconds). Empty where there is no sweep. Two units of
    one (method, budget, run) are an error naming both, as in ``load_results``."""
    rows, owners = [], {}
    for path in sorted((Path(root) / EXPERIENCE).glob(f"*/{UNITS}/*/unit.json")):
        record = json.loads(path.read_text())
        unit = record["unit"]
        if unit["scenario_hash"] != base.content_hash() or unit.get("simulated_episodes") is None:
            continue
        owner = (unit["method"], unit["simulated_episodes"], unit["run"])
        if owner in owners:
            raise ConfigError(f"--root: {owners[owner]} and {path.parent} both hold {unit['method']} run "
                              f"{unit['run']} at {unit['simulated_episodes']} simulated episodes; remove the stale one")
        owners[owner] = path.parent
        episodes = pd.read_parquet(path.parent / "episodes.parquet")  # the sweep scores eval rows only
        rows.append(episodes.assign(budget=int(unit["simulated_episodes"]), train_s=float(record["train_s"])))
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(columns=["method", "budget", "run"])
