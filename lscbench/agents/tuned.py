"""Tuned configurations of the learning core (methods.md §9, harness §7): TOML files under ``tuned/``, one per
scenario, written by ``python -m lscbench.tune --write`` and read by ``deeplsc-tuned``.

A file holds ``[provenance]`` (scheme, scenario and its hash, study budget, val score, seed, commit) and
``[agent]``, every ``AgentConfig`` field, so that a later change of a default does not change a tuned scheme.
A scenario's file is the one whose provenance names its content hash, as ``scenario_hash`` (tuned on it) or in
``transfer_to`` (the configuration tuned on ``scenario_hash`` reused untuned, e.g. on the grid's other M and T,
where a study per point would cost more than the grid itself).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from lscbench.agents.config import AgentConfig
from lscbench.files import write_text
from lscbench.model.scenario import ConfigError, Scenario

TUNED_DIR = Path(__file__).parent / "tuned"
TUNE_HINT = ("python -m lscbench.tune --scheme deeplsc --scenario {scenario} --trials 40 --episodes 300 "
             "--study tune.sqlite --write")


def tuned_path(name: str) -> Path:
    """Where the tuned file of the scenario called ``name`` lives."""
    return TUNED_DIR / f"{name}.toml"


def load_tuned(scenario: Scenario, directory: Path | None = None) -> tuple[AgentConfig, dict[str, Any]]:
    """The tuned ``AgentConfig`` of ``scenario`` and its provenance; a one-line ``ConfigError`` naming the file to
    create and the command that creates it when none is committed."""
    table, provenance = tuned_table(scenario, directory)
    return AgentConfig.from_dict(table), provenance


def tuned_table(scenario: Scenario, directory: Path | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The ``agent`` table of ``scenario``'s tuned file as written, and its provenance (``load_tuned``'s error
    where there is none). The table, not the ``AgentConfig`` it makes, identifies the tuning: a field that the
    code adds later, with its default, does not make a committed unit look retuned."""
    directory = TUNED_DIR if directory is None else directory  # looked up here, so that a test may move it
    wanted = scenario.content_hash()
    for path in sorted(Path(directory).glob("*.toml")):
        data = tomllib.loads(path.read_text())
        provenance = data.get("provenance", {})
        if provenance.get("scenario_hash") == wanted:
            return data["agent"], provenance
        if wanted in provenance.get("transfer_to", []):
            return data["agent"], dict(provenance, transferred_to=wanted)
    raise ConfigError(f"deeplsc-tuned: no tuned configuration for scenario {wanted} in {directory}; create "
                      f"{directory}/<scenario>.toml with: {TUNE_HINT.format(scenario='<scenario> [--set ...]')}")


def transferred_scenarios(path: Path) -> list[str]:
    """The content hashes in the ``transfer_to`` of the tuned file at ``path``; none where there is no file."""
    if not Path(path).exists():
        return []
    return list(tomllib.loads(Path(path).read_text()).get("provenance", {}).get("transfer_to", []))


def write_tuned(path: Path, config: AgentConfig, provenance: dict[str, Any]) -> Path:
    """Write ``config`` and ``provenance`` as TOML, atomically."""
    import tomli_w  # the tune extra: only writing needs it

    text = tomli_w.dumps({"provenance": provenance, "agent": config.to_dict()})
    header = "# Written by python -m lscbench.tune --write; read by the method deeplsc-tuned.\n"
    write_text(Path(path), header + text)
    return Path(path)
