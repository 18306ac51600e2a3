"""Which comparisons the figures need, and reading their results directories.

Every row of a results directory carries its scenario's fields as columns (``Scenario.columns``), so a figure
selects its rows by scenario: Fig. 3, Table II and Fig. 4 use the base scenario; Fig. 5 / Table III the rows
that differ from it in ``n_uavs`` only; Fig. 6 / Table IV those that differ in ``n_slots`` only. The T = 40 point
of Fig. 6 is therefore the M = 4 point of Fig. 5, computed once.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from lscbench.episodes import Episodes, make_episodes
from lscbench.harness.results import TABLES
from lscbench.model.scenario import ConfigError, Scenario, parse_assignment

LEARNERS = ("deeplsc", "deeplsc-cne", "deeplsc-cer", "deeplsc-w", "ac2")
"""The paper's five schemes, in its order."""
MODEL_BASED = ("sca-straight", "sca")
ORACLE = "sca"
# sca first: it is the longest unit, so starting it first keeps the pool's workers busy to the end.
RUN_ORDER = ("sca", "sca-straight", *LEARNERS)


@dataclass(frozen=True)
class Comparison:
    """One ``lscbench.compare`` run the figures need: its results folder name and its sweep."""

    name: str
    field: str
    values: tuple[int, ...]

    def arguments(self, out: Path, profile: str, scenario: str, overrides: list[str], jobs: int) -> list[str]:
        """The command line (after ``python -m lscbench.compare``) that makes or resumes this comparison."""
        # The sweep sets its own field; a base-scenario override of that field would be given twice.
        sets = [item for text in overrides if parse_assignment(text)[0] != self.field for item in ("--set", text)]
        sweep = f"{self.field}={','.join(str(v) for v in self.values)}"
        return ["--methods", ",".join(RUN_ORDER), "--profile", profile, "--scenario", scenario, *sets,
                "--sweep", sweep, "--jobs", str(jobs), "--out", str(out / self.name), "--resume"]


# The paper's grids (§V-C, §V-D). T = 40 is left out of the second: it is the M = 4 point of the first.
PLAN = (
    Comparison("vs-n_uavs", "n_uavs", (2, 3, 4, 5)),
    Comparison("vs-n_slots", "n_slots", (50, 60, 70)),
)


@dataclass(frozen=True)
class Results:
    """The rows of one or more results directories, each (scenario, method, run, episode[, slot]) once.

    episodes, slots, curves: the tables of harness §1, with the scenario columns on every row.
    """

    episodes: pd.DataFrame
    slots: pd.DataFrame
    curves: pd.DataFrame


KEYS = {
    "episodes": ["scenario_hash", "method", "run", "episode"],
    "slots": ["scenario_hash", "method", "run", "episode", "slot"],
    "curves": ["scenario_hash", "method", "run", "episode"],
}


def load_results(directories: list[Path]) -> Results:
    """Concatenate the tables of ``directories`` (each a ``compare --out`` folder), dropping repeated rows.

    A folder without ``episodes.parquet`` (a comparison still running, or never run) is an error naming it; a
    comparison without learning methods has no ``curves.parquet``, which reads as no rows.
    """
    frames: dict[str, list[pd.DataFrame]] = {name: [] for name in TABLES}
    for directory in directories:
        if not (Path(directory) / "episodes.parquet").is_file():
            raise ConfigError(f"--results: {directory} has no episodes.parquet; is it a finished comparison?")
        for name in TABLES:
            path = Path(directory) / f"{name}.parquet"
            if path.is_file():
                frames[name].append(pd.read_parquet(path))
    tables = {name: pd.concat(parts, ignore_index=True).drop_duplicates(KEYS[name], ignore_index=True)
              if parts else pd.DataFrame(columns=KEYS[name]) for name, parts in frames.items()}
    return Results(**tables)


def select(frame: pd.DataFrame, base: Scenario, vary: str | None = None) -> pd.DataFrame:
    """The rows of ``frame`` whose scenario equals ``base`` in every field except ``vary``."""
    keep = pd.Series(True, index=frame.index)
    for column, value in base.columns().items():
        if column != vary:
            keep &= frame[column] == value
    return frame[keep]


def methods_present(frame: pd.DataFrame) -> list[str]:
    """The methods in ``frame``: the paper's schemes and the model-based ones in a fixed order, then any other."""
    known = [*LEARNERS, *MODEL_BASED]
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
