"""Results directories (harness §1, §3): atomic writes of parquet, JSON and text, each unit's stored result,
and the run's metadata.

A finished unit lives in ``OUT/units/<unit.key>/`` (``episodes.parquet``, ``slots.parquet``, ``curves.parquet``,
``unit.json``). The folder is written under a temporary name and renamed when complete, so a unit folder that
exists is whole, whenever the run was killed.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lscbench.harness.evaluate import Unit, UnitResult, cpu_model
from lscbench.model.record import closest_approaches, feasible_score
from lscbench.model.scenario import Scenario
from lscbench.files import atomic_write, write_json, write_text  # noqa: F401  (the harness writes through here)

UNITS = "units"
TABLES = ("episodes", "slots", "curves")

PACKAGES = ("lscbench", "numpy", "scipy", "pandas", "pyarrow", "torch", "cvxpy", "clarabel", "casadi", "gymnasium",
            "stable-baselines3", "sb3-contrib")


def write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """Atomically write ``frame`` as parquet (without the pandas index)."""
    atomic_write(Path(path), lambda tmp: frame.to_parquet(tmp, index=False))


def write_csv(path: Path, frame: pd.DataFrame) -> None:
    """Atomically write ``frame`` as CSV (without the pandas index)."""
    atomic_write(Path(path), lambda tmp: frame.to_csv(tmp, index=False))


def unit_dir(out: Path, unit: Unit) -> Path:
    """Where ``unit``'s result is stored under the results directory ``out``."""
    return Path(out) / UNITS / unit.key


def write_unit(out: Path, result: UnitResult) -> Path:
    """Store a unit's result atomically: a complete folder under a temporary name, then one rename."""
    final = unit_dir(out, result.unit)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.", suffix=".tmp"))
    try:
        tmp.chmod(0o755)  # mkdtemp makes it private; a results folder is meant to be shared
        for name in TABLES:
            pd.DataFrame(getattr(result, name)).to_parquet(tmp / f"{name}.parquet", index=False)
        # The commit and the machine are kept per unit: a resumed run may assemble units that different code
        # versions, or different machines, made.
        record = {"unit": result.unit.identity(), "train_s": result.train_s, "fitted": result.fitted,
                  "errors": result.errors, "git_commit": git_commit(), "machine": result.machine}
        (tmp / "unit.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
        if final.exists():  # a rerun replaces the earlier result (a crash here only loses this unit)
            shutil.rmtree(final)
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def read_unit(out: Path, unit: Unit) -> tuple[dict[str, pd.DataFrame], dict[str, Any]] | None:
    """A stored unit's tables (``episodes``, ``slots``, ``curves``) and its ``unit.json`` record, or None."""
    folder = unit_dir(out, unit)
    if not (folder / "unit.json").is_file():
        return None
    return read_unit_folder(folder, unit.scenario)


def read_unit_folder(folder: Path, scenario: Scenario) -> tuple[dict[str, pd.DataFrame], dict[str, Any]]:
    """The tables and ``unit.json`` record of the unit stored in ``folder``, a unit of ``scenario``, with the
    record columns that units stored before those columns existed lack (``complete_episodes``)."""
    record = json.loads((Path(folder) / "unit.json").read_text())
    tables = {name: pd.read_parquet(Path(folder) / f"{name}.parquet") for name in TABLES}
    tables["episodes"] = complete_episodes(tables["episodes"], tables["slots"], scenario)
    return tables, record


def complete_episodes(episodes: pd.DataFrame, slots: pd.DataFrame, scenario: Scenario) -> pd.DataFrame:
    """Re-score stored episode rows that lack ``feasible_sum_rate`` or the closest approaches, from their own
    record (sum_rate, feasible) and their recorded positions (slots.parquet), by the functions that score new
    records (``lscbench.model.record``), and give a failed episode that older units left at NaN its feasible
    sum-rate of 0. Rows that have them are returned unchanged."""
    if not len(episodes):
        return episodes
    episodes = episodes.copy()
    if "feasible_sum_rate" not in episodes or episodes["feasible_sum_rate"].isna().any():
        episodes["feasible_sum_rate"] = feasible_score(episodes["sum_rate"], episodes["feasible"])
    if "min_uav_distance_m" not in episodes and slots.empty:  # no episode flew a slot: nothing to measure
        episodes["min_uav_distance_m"] = episodes["min_target_distance_m"] = float("nan")
    elif "min_uav_distance_m" not in episodes:
        s = scenario
        ordered = slots.sort_values(["run", "episode", "slot"])
        played = ordered[["run", "episode"]].drop_duplicates().to_numpy()  # each with slots 0 … T
        shape = (len(played), s.n_slots + 1)
        positions = np.stack([ordered[[f"u{m}_x", f"u{m}_y"]].to_numpy(float).reshape(*shape, 2)
                              for m in range(s.n_uavs)], axis=2)
        target = ordered[["target_x", "target_y", "target_z"]].to_numpy(float).reshape(*shape, 3)
        closest = closest_approaches(positions, s.uav_altitude, target)
        where = {(int(run), int(episode)): i for i, (run, episode) in enumerate(played)}
        rows = [where.get((int(run), int(episode))) for run, episode in zip(episodes["run"], episodes["episode"])]
        for name, values in closest.items():
            episodes[name] = [float("nan") if i is None else float(values[i]) for i in rows]
    return episodes


def remove_partial_units(out: Path) -> list[Path]:
    """Delete the temporary folders that units killed while being stored left behind; returns them."""
    leftovers = sorted((Path(out) / UNITS).glob(".*.tmp"))
    for folder in leftovers:
        shutil.rmtree(folder, ignore_errors=True)
    return leftovers


def finished(out: Path, unit: Unit) -> bool:
    """Whether ``unit`` is stored without errors; ``--resume`` skips exactly these (failed units run again)."""
    path = unit_dir(out, unit) / "unit.json"
    return path.is_file() and not json.loads(path.read_text())["errors"]


def check_identical_episodes(episodes: pd.DataFrame) -> None:
    """harness §2: every method's rows for an episode carry the same episode_hash."""
    per_episode = episodes.groupby(["scenario_hash", "episode"])["episode_hash"].nunique()
    bad = per_episode[per_episode > 1]
    if len(bad):
        raise RuntimeError(f"methods saw different eval episodes: {list(bad.index)[:5]}")


def package_versions() -> dict[str, str | None]:
    """Installed versions of the packages that shape the numbers."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


@lru_cache(maxsize=1)  # asked once per stored unit; the source tree does not change during a run
def git_commit() -> str | None:
    """The commit of the source tree the package runs from, if it is a git checkout."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None


def machine() -> dict[str, Any]:
    """The machine the run used."""
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu": cpu_model(),
        "cpus": os.cpu_count(),
        "python": sys.version.split()[0],
    }
