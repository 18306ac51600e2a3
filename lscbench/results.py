"""Results directories (harness §1): atomic writes of parquet, JSON and text, and the run's metadata."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

PACKAGES = ("lscbench", "numpy", "scipy", "pandas", "pyarrow", "torch", "cvxpy", "clarabel", "casadi", "gymnasium")


def _atomic(path: Path, write) -> None:
    """Write through a temporary file in the same folder, then rename it over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """Atomically write ``frame`` as parquet (without the pandas index)."""
    _atomic(Path(path), lambda tmp: frame.to_parquet(tmp, index=False))


def write_json(path: Path, data: Any) -> None:
    """Atomically write ``data`` as indented JSON."""
    _atomic(Path(path), lambda tmp: Path(tmp).write_text(json.dumps(data, indent=2, default=str) + "\n"))


def write_text(path: Path, text: str) -> None:
    """Atomically write ``text``."""
    _atomic(Path(path), lambda tmp: Path(tmp).write_text(text))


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
