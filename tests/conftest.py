import json
import os
from dataclasses import dataclass
from pathlib import Path

# One intra-op thread per test process: the networks are tiny, and pytest -n 2 gives each core its own worker.
# Set before torch loads. A curve is reproducible for a given thread count, so the tests that hold --jobs 2 to
# --jobs 1 report two cores, giving each worker this one thread too.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

# Property tests draw the same examples on every run, so CI is not flaky.
settings.register_profile("lscbench", derandomize=True, deadline=None, max_examples=60)
settings.load_profile("lscbench")

ROOT = Path(__file__).resolve().parents[1]
SMALL_SMOKE_REFERENCE = ROOT / "benchmarks" / "reference" / "small-smoke.json"
SMALL_SMOKE = json.loads(SMALL_SMOKE_REFERENCE.read_text())["comparison"]["set"]
"""The overrides of the regression reference small-smoke's scenario: missions fit its 20 slots, and the oracle and
the learners run on it in seconds."""

SHARES_SMALL_SMOKE = pytest.mark.xdist_group("small-smoke")
"""Mark of the tests that read ``small_smoke``: pytest -n 2 --dist loadgroup runs them on one worker, which then
runs the comparison once."""


def compare_command(comparison: dict, out: Path, jobs: int) -> list[str]:
    """The ``python -m lscbench.compare`` arguments of a reference file's ``comparison`` block, for the tests that
    run the command itself in a process of its own."""
    args = ["--scenario", comparison["scenario"], "--profile", comparison["profile"],
            "--episodes", str(comparison["episodes"]), "--seed", str(comparison["seed"]),
            "--methods", ",".join(comparison["methods"]), "--jobs", str(jobs), "--out", str(out)]
    return args + [item for assignment in comparison.get("set", []) for item in ("--set", assignment)]


@dataclass(frozen=True)
class FinishedComparison:
    """A finished comparison: its exit code (1 where a unit failed), results directory and tables."""

    code: int
    out: Path
    episodes: pd.DataFrame
    slots: pd.DataFrame
    curves: pd.DataFrame

    def rows_of(self, table: str, chosen: list[str], episodes: int | None = None) -> pd.DataFrame:
        """The rows of the ``chosen`` methods in ``table`` (episodes, slots or curves), less the columns that only
        the other methods fill: what a comparison of ``chosen`` alone writes, on the first ``episodes`` eval
        episodes if given (system-model §8: episode i's seed does not depend on how many are drawn, and the
        training curves do not depend on the eval episodes)."""
        frame = getattr(self, table)
        rows = frame["method"].isin(chosen)
        if episodes is not None and table != "curves":
            rows &= frame["episode"] < episodes
        return frame[rows].dropna(axis=1, how="all").reset_index(drop=True)


def assert_same_rows(written: pd.DataFrame, expected: pd.DataFrame) -> None:
    """``written`` holds exactly ``expected``'s rows and values. The dtypes may differ where a column of the larger
    comparison held NaN for other methods (an int column turned float)."""
    assert sorted(written.columns) == sorted(expected.columns)
    pd.testing.assert_frame_equal(written, expected[written.columns], check_dtype=False)


@pytest.fixture(scope="session")
def small_smoke(tmp_path_factory) -> FinishedComparison:
    """The comparison of the regression reference small-smoke (all its methods, as ``python -m lscbench.regress``
    runs it, in-process), once per test session: the regression check, the model-based, harness and determinism
    tests read it."""
    from lscbench import regress

    out = tmp_path_factory.mktemp("small-smoke") / "r"
    comparison = json.loads(SMALL_SMOKE_REFERENCE.read_text())["comparison"]
    results = regress.run_comparison(comparison, jobs=1, out=out, progress=False)
    tables = (pd.read_parquet(out / f"{name}.parquet") for name in ("episodes", "slots", "curves"))
    return FinishedComparison(int(bool(results.errors)), out, *tables)


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def random_complex(rng, shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
