"""The Python API under the commands (``lscbench.run``, harness.md): what it returns agrees with what the command
writes, and bad arguments are refused before any work."""

import pandas as pd
import pytest

import lscbench
from lscbench import compare
from lscbench.cli import parse_overrides

from conftest import SMALL_SMOKE

OVERRIDES = parse_overrides(SMALL_SMOKE)
TIMING = ["wall_s", "decide_ms"]


def test_run_returns_the_tables_the_command_writes(tmp_path):
    results = lscbench.run(["random", "zf-direct"], overrides=OVERRIDES, profile="smoke", episodes=2, jobs=1,
                           progress=False, versus=[("zf-direct", "random")])
    assert results.out is None
    out = tmp_path / "r"
    sets = [item for text in SMALL_SMOKE for item in ("--set", text)]
    assert compare.main(["--methods", "random,zf-direct", "--profile", "smoke", "--episodes", "2", "--jobs", "1",
                         *sets, "--out", str(out)]) == 0
    written = pd.read_parquet(out / "episodes.parquet")
    returned = tmp_path / "returned.parquet"  # through parquet too: a missing object reads back as None, not NaN
    results.episodes.to_parquet(returned)
    pd.testing.assert_frame_equal(pd.read_parquet(returned).drop(columns=TIMING), written.drop(columns=TIMING))
    pd.testing.assert_frame_equal(results.slots, pd.read_parquet(out / "slots.parquet"))
    assert list(results.summary["method"]) == list(pd.read_csv(out / "summary.csv")["method"])
    assert "P(zf-direct > random)" in results.table() and results.errors == []
    assert results.meta["episodes"] == 2 and results.meta["scenario"]["n_uavs"] == OVERRIDES["n_uavs"]


@pytest.mark.parametrize("arguments, message", [
    ({"episodes": 0}, "episodes: must be an integer >= 1, got 0"),
    ({"seed": -1}, "seed: must be an integer >= 0"),
    ({"methods": "random,nope"}, "methods: unknown method 'nope'"),
    ({"overrides": {"n_uavs": 9}}, "n_uavs: must be an integer in [1, 8]"),
    ({"sweeps": {"n_uavs": [2, 3]}, "overrides": {"n_uavs": 2}}, "sweeps: n_uavs is also given in overrides"),
    ({"versus": [("random", "sca")]}, "versus: 'sca' is not among"),
    ({"resume": True}, "resume: give the results directory"),
])
def test_bad_arguments_raise_config_error_before_any_work(arguments, message, tmp_path):
    out = None if arguments.get("resume") else tmp_path / "r"
    with pytest.raises(lscbench.ConfigError) as caught:
        lscbench.run(**{"methods": "random", "profile": "smoke", "episodes": 1, "out": out, **arguments})
    assert str(caught.value).startswith(message) and "\n" not in str(caught.value)
    assert not (tmp_path / "r").exists()
