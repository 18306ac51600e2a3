"""Methods from other packages (entry-point group ``lscbench.methods``) and ``compare --list``."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from importlib.metadata import EntryPoint

import pandas as pd
import pytest

from lscbench import Scenario, compare, methods
from lscbench.methods import CausalMethod, registry

from conftest import ROOT, SMALL_SMOKE

EXAMPLE = ROOT / "examples" / "plugin-method"


class EntryPointMethod(CausalMethod):
    """A method that only an entry point registers (the test's own, named by ``tests/test_plugins.py``)."""

    name = "entry-point-test-method"


@pytest.fixture(scope="module")
def installed_example(tmp_path_factory):
    """The example plug-in package installed, as a user would with pip, into a folder of its own: its path."""
    work = tmp_path_factory.mktemp("plugin")
    source, target = work / "source", work / "site"
    shutil.copytree(EXAMPLE, source)  # a build writes beside its sources; keep the repository clean
    isolation = ["--no-build-isolation"] if importlib.util.find_spec("setuptools") else []
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", *isolation, "--target",
                    str(target), str(source)], check=True, capture_output=True)
    return target


def with_plugin(target) -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(target), os.environ.get("PYTHONPATH", "")]))


def test_an_installed_package_adds_a_method_that_list_shows_and_compare_runs(installed_example, tmp_path):
    env = with_plugin(installed_example)
    listed = subprocess.run([sys.executable, "-m", "lscbench.compare", "--list"], env=env, capture_output=True,
                            text=True, check=True).stdout.splitlines()
    lines = {line.split()[0]: line for line in listed}
    assert "example plug-in" in lines["gbs-orbit"] and " causal " in lines["gbs-orbit"]
    assert "gbs-orbit flown through the safety layer" in lines["gbs-orbit-safe"]  # a -safe variant, as for ours
    assert "gbs-orbit" not in methods.names()  # this process never saw the package: nothing of lscbench changed

    out = tmp_path / "r"
    sets = [item for text in SMALL_SMOKE for item in ("--set", text)]
    proc = subprocess.run([sys.executable, "-m", "lscbench.compare", "--methods", "gbs-orbit,gbs-orbit-safe,random",
                           "--profile", "smoke", "--episodes", "2", "--jobs", "1", *sets, "--out", str(out)],
                          env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    episodes = pd.read_parquet(out / "episodes.parquet")
    orbit = episodes[episodes["method"].str.startswith("gbs-orbit")]
    assert len(orbit) == 4 and set(orbit["status"]) == {"ok"}
    # The harness flew the plug-in's headings under the straight-flight rule and scored them itself.
    assert orbit["mission_ok"].all() and orbit["power_ok"].all() and orbit["speed_ok"].all()
    d_min = Scenario.preset("default").d_min
    safe = orbit[orbit["method"] == "gbs-orbit-safe"]
    assert (safe["min_uav_distance_m"] >= d_min).all()
    meta = json.loads((out / "meta.json").read_text())
    assert meta["methods"] == ["gbs-orbit", "gbs-orbit-safe", "random"]


def test_list_prints_one_line_per_registered_method(capsys):
    assert compare.main(["--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == methods.names()
    by_name = {line.split()[0]: line.split() for line in lines}
    assert by_name["sca"][1:3] == ["model-based", "oracle"]
    assert by_name["sb3-ppo"][1:5] == ["sb3", "causal", "extra", "rl"]
    assert by_name["deeplsc-cer"][1:5] == ["learning", "causal", "no", "extra"]
    assert "replay=transition" in " ".join(by_name["deeplsc-cer"])  # a factory's method shows its configuration


def test_a_broken_plugin_is_left_out_with_a_warning_and_the_others_load(monkeypatch):
    points = [EntryPoint("broken", "no_such_package_of_lscbench:Method", registry.ENTRY_POINT_GROUP),
              EntryPoint("not-a-method", "json:JSONDecoder", registry.ENTRY_POINT_GROUP),
              EntryPoint("good", "test_plugins:EntryPointMethod", registry.ENTRY_POINT_GROUP)]
    monkeypatch.setattr(registry, "entry_points", lambda group: [p for p in points if p.group == group])
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))  # leave the session's registry as it was
    with pytest.warns(UserWarning) as caught:
        loaded = registry.load_plugins()
    assert loaded == ["entry-point-test-method"]
    assert isinstance(methods.get("entry-point-test-method"), EntryPointMethod)
    messages = [str(w.message) for w in caught]
    assert any("'broken'" in m for m in messages) and any("'not-a-method'" in m and "not a lscbench Method" in m
                                                           for m in messages)
