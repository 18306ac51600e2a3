"""What the commands share: argument parsing whose errors are one line (harness §4), and the ``--set`` /
``--sweep`` syntax, read into the field → value mappings that the Python API takes."""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from typing import Any

from lscbench.model.scenario import ConfigError, Scenario, check_field_names


class OneLineParser(argparse.ArgumentParser):
    """argparse whose usage errors are one ``error: ...`` line, like every other bad input (harness §4)."""

    def error(self, message: str):
        print(f"error: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def parse_assignment(text: str) -> tuple[str, Any]:
    """``FIELD=VALUE`` → (field, value), the value parsed as a TOML value (bare words are taken as strings)."""
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ConfigError(f"--set: expected FIELD=VALUE, got {text!r}")
    check_field_names([name])
    raw = raw.strip()
    try:
        return name, tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if raw.replace("_", "").isalnum():
            return name, raw
        raise ConfigError(f"{name}: cannot parse value {raw!r} (use TOML syntax, e.g. 5, 2.5, [0, 10])") from None


def parse_overrides(assignments: list[str]) -> dict[str, Any]:
    """Repeated ``--set FIELD=VALUE`` → field → value (a field set twice keeps its last value)."""
    return dict(parse_assignment(text) for text in assignments)


def scenario_with_overrides(spec: str, assignments: list[str]) -> Scenario:
    """``--scenario`` (a preset name or a TOML file) with the ``--set`` assignments applied."""
    return Scenario.from_name_or_path(spec).replace(**parse_overrides(assignments))


def parse_sweep(text: str) -> tuple[str, list[Any]]:
    """``FIELD=V1,V2,...`` → (field, values), each value in TOML syntax (``n_uavs=2,3,4``,
    ``gbs_xy=[0, 0],[0, 10]``; bare words are taken as strings). Values are checked when the scenarios are built."""
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name or not raw.strip():
        raise ConfigError(f"--sweep: expected FIELD=V1,V2,..., got {text!r}")
    check_field_names([name])
    try:
        values = tomllib.loads(f"v = [{raw}]")["v"]
    except tomllib.TOMLDecodeError:
        values = [part.strip() for part in raw.split(",")]
        if not all(v.replace("_", "").isalnum() for v in values):
            raise ConfigError(f"--sweep {name}: cannot parse values {raw!r} (use TOML syntax, e.g. 2,3,4)") from None
    if len({json.dumps(v) for v in values}) != len(values):
        raise ConfigError(f"--sweep {name}: a value is listed twice in {raw!r}")
    return name, values


def parse_sweeps(texts: list[str]) -> dict[str, list[Any]]:
    """Repeated ``--sweep FIELD=V1,V2,...`` → field → values, in the order given."""
    sweeps = [parse_sweep(text) for text in texts]
    names = [name for name, _ in sweeps]
    if len(set(names)) != len(names):
        raise ConfigError(f"--sweep: a field is swept twice: {', '.join(names)}")
    return dict(sweeps)


def report_error(exc: ConfigError) -> int:
    """Print a bad input's one line (harness §4); the commands' exit status for it."""
    print(f"error: {exc}", file=sys.stderr)
    return 2
