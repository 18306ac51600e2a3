"""Results directories (harness §1): atomic writes of parquet, JSON and text, and the run's metadata."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from lscbench.files import atomic_write, write_json, write_text  # noqa: F401  (the harness writes through here)

PACKAGES = ("lscbench", "numpy", "scipy", "pandas", "pyarrow", "torch", "cvxpy", "clarabel", "casadi", "gymnasium")


def write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """Atomically write ``frame`` as parquet (without the pandas index)."""
    atomic_write(Path(path), lambda tmp: frame.to_parquet(tmp, index=False))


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
        "cpus": os.cpu_count(),
        "python": sys.version.split()[0],
    }
