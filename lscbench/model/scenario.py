"""The scenario: every constant of the system model (system-model §2), validated on every constructor path.

Configuration values are in the units of the spec table (metres, metres per slot, degrees, dBm, dB).
The properties ending in ``_w``, ``_lin`` or ``_rad`` give the linear / radian values that the physics uses.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from lscbench.model.units import db_to_linear, dbm_to_watts

MAX_UAVS = 8


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type or out of range; the message names the field."""


Box = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class Scenario:
    """One ISAC scenario. Field units follow system-model §2; see the module docstring."""

    n_antennas: int = 6
    n_uavs: int = 4
    n_slots: int = 40
    uav_speed: float = 10.0
    target_speed: float = 10.0
    gbs_xy: tuple[float, float] = (0.0, 0.0)
    uav_altitude: float = 80.0
    uav_start_box: Box = ((-150.0, -80.0), (60.0, 150.0))
    uav_end_box: Box = ((90.0, 160.0), (50.0, 160.0))
    target_start: tuple[float, float, float] = (-60.0, 100.0, 70.0)
    target_azimuth0: float = 30.0
    target_elevation0: float = 30.0
    gm_memory_azimuth: float = 0.9
    gm_memory_elevation: float = 0.9
    gm_mean_azimuth: float = 10.0
    gm_mean_elevation: float = 10.0
    gm_std_azimuth: float = 10.0
    gm_std_elevation: float = 10.0
    p_max: float = 40.0
    noise_uav: float = -80.0
    noise_gbs: float = -80.0
    path_loss_exponent: float = 3.2
    ref_path_loss: float = -30.0
    ref_distance: float = 1.0
    antenna_spacing: float = 0.5
    snr_min: float = 1.0
    d_min: float = 10.0
    sensing_gain_db: float = 72.0
    sensing_constraint: str = "average"
    path_loss_on_squared_distance: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _check_field(f.name, getattr(self, f.name)))
        _check_reachable(self)

    # ---- constructors -------------------------------------------------------------------------------
    @classmethod
    def preset(cls, name: str) -> Scenario:
        """Load a preset shipped in ``lscbench/model/presets/NAME.toml`` (``default`` or ``paper``)."""
        names = preset_names()
        if name not in names:
            raise ConfigError(f"scenario: unknown preset {name!r}; allowed: {', '.join(names)} or a .toml file")
        text = resources.files("lscbench.model.presets").joinpath(f"{name}.toml").read_text()
        return cls.from_mapping(_parse_toml(text, f"preset {name}"))

    @classmethod
    def from_toml(cls, path: str | Path) -> Scenario:
        """Load a scenario from a TOML file whose top-level keys are scenario fields (missing ones take defaults)."""
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise ConfigError(f"scenario: cannot read file {str(path)!r}: {exc.strerror or exc}") from None
        return cls.from_mapping(_parse_toml(text, str(path)))

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> Scenario:
        """Build from a field → value mapping, rejecting unknown fields."""
        check_field_names(values)
        return cls(**values)

    @classmethod
    def from_name_or_path(cls, spec: str) -> Scenario:
        """A preset name, or a path to a TOML file."""
        if spec.endswith(".toml") or "/" in spec:
            return cls.from_toml(spec)
        return cls.preset(spec)

    def replace(self, **fields: Any) -> Scenario:
        """A copy with some fields changed; validates like every constructor."""
        check_field_names(fields)
        return dataclasses.replace(self, **fields)

    # ---- derived values ----------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-compatible mapping of every field (tuples become lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def columns(self) -> dict[str, Any]:
        """Every field as a scalar column for results tables: vectors become ``NAME_x``, ``NAME_y`` (``NAME_z``),
        boxes ``NAME_x_min``, ``NAME_x_max``, ``NAME_y_min``, ``NAME_y_max``."""
        out: dict[str, Any] = {}
        for name, value in self.to_dict().items():
            if not isinstance(value, list):
                out[name] = value
            elif isinstance(value[0], list):
                for axis, (low, high) in zip("xy", value):
                    out[f"{name}_{axis}_min"], out[f"{name}_{axis}_max"] = low, high
            else:
                out.update({f"{name}_{axis}": v for axis, v in zip("xyz", value)})
        return out

    def content_hash(self) -> str:
        """SHA-256 (first 16 hex digits) of the canonical JSON of every field."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def p_max_w(self) -> float:
        """P_max in watts."""
        return dbm_to_watts(self.p_max)

    @property
    def noise_uav_w(self) -> float:
        """σ_m² in watts."""
        return dbm_to_watts(self.noise_uav)

    @property
    def noise_gbs_w(self) -> float:
        """σ_b² in watts."""
        return dbm_to_watts(self.noise_gbs)

    @property
    def ref_path_loss_lin(self) -> float:
        """L_0 as a linear power ratio."""
        return db_to_linear(self.ref_path_loss)

    @property
    def sensing_gain_lin(self) -> float:
        """G_s as a linear power ratio (system-model §9.1)."""
        return db_to_linear(self.sensing_gain_db)

    @property
    def snr_min_lin(self) -> float:
        """Γ_min as a linear ratio."""
        return db_to_linear(self.snr_min)


def preset_names() -> list[str]:
    """Names of the presets shipped with the package."""
    files = resources.files("lscbench.model.presets").iterdir()
    return sorted(f.name.removesuffix(".toml") for f in files if f.name.endswith(".toml"))


# ---- validation -----------------------------------------------------------------------------------------
# Each rule: (kind, low, high, low_inclusive, high_inclusive). Ranges are those of harness §4 where it names
# them; elsewhere they are the physically meaningful ones.
_INF = math.inf
_RULES: dict[str, tuple] = {
    "n_antennas": ("int", 1, 64, True, True),
    "n_uavs": ("int", 1, MAX_UAVS, True, True),
    "n_slots": ("int", 2, 10_000, True, True),
    "uav_speed": ("float", 0, _INF, False, False),
    "target_speed": ("float", 0, _INF, True, False),
    "gbs_xy": ("vec2", -_INF, _INF, False, False),
    "uav_altitude": ("float", 0, _INF, False, False),
    "uav_start_box": ("box", -_INF, _INF, False, False),
    "uav_end_box": ("box", -_INF, _INF, False, False),
    "target_start": ("vec3", -_INF, _INF, False, False),
    "target_azimuth0": ("float", -360, 360, True, True),
    "target_elevation0": ("float", -90, 90, True, True),
    "gm_memory_azimuth": ("float", 0, 1, True, True),
    "gm_memory_elevation": ("float", 0, 1, True, True),
    "gm_mean_azimuth": ("float", -360, 360, True, True),
    "gm_mean_elevation": ("float", -90, 90, True, True),
    "gm_std_azimuth": ("float", 0, 180, True, True),
    "gm_std_elevation": ("float", 0, 90, True, True),
    "p_max": ("float", -_INF, _INF, False, False),
    "noise_uav": ("float", -_INF, _INF, False, False),
    "noise_gbs": ("float", -_INF, _INF, False, False),
    "path_loss_exponent": ("float", 0, _INF, False, False),
    "ref_path_loss": ("float", -_INF, _INF, False, False),
    "ref_distance": ("float", 0, _INF, False, False),
    "antenna_spacing": ("float", 0, _INF, False, False),
    "snr_min": ("float", -_INF, _INF, False, False),
    "d_min": ("float", 0, _INF, True, False),
    "sensing_gain_db": ("float", -_INF, _INF, False, False),
    "sensing_constraint": ("choice", ("average", "per_slot")),
    "path_loss_on_squared_distance": ("bool",),
}


def _range_text(low, high, low_inc, high_inc) -> str:
    left = "[" if low_inc else "("
    right = "]" if high_inc else ")"
    fmt = lambda x: "inf" if x == _INF else "-inf" if x == -_INF else f"{x:g}"  # noqa: E731
    return f"{left}{fmt(low)}, {fmt(high)}{right}"


def _in_range(x: float, low, high, low_inc, high_inc) -> bool:
    if not math.isfinite(x):
        return False
    above = x >= low if low_inc else x > low
    below = x <= high if high_inc else x < high
    return above and below


def _number(name: str, value: Any, integer: bool, what: str) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{name}: must be {what}, got {value!r}")
    if integer:
        if isinstance(value, float) and not value.is_integer():
            raise ConfigError(f"{name}: must be {what}, got {value!r}")
        return int(value)
    return float(value)


def _check_field(name: str, value: Any) -> Any:
    rule = _RULES[name]
    kind = rule[0]
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: must be true or false, got {value!r}")
        return value
    if kind == "choice":
        if value not in rule[1]:
            raise ConfigError(f"{name}: must be one of {', '.join(rule[1])}, got {value!r}")
        return value
    low, high, low_inc, high_inc = rule[1:]
    span = _range_text(low, high, low_inc, high_inc)
    if kind in ("int", "float"):
        what = f"{'an integer' if kind == 'int' else 'a number'} in {span}"
        x = _number(name, value, kind == "int", what)
        if not _in_range(x, low, high, low_inc, high_inc):
            raise ConfigError(f"{name}: must be {what}, got {value!r}")
        return x
    if kind in ("vec2", "vec3"):
        size = int(kind[-1])
        what = f"a list of {size} finite numbers"
        if not isinstance(value, (list, tuple)) or len(value) != size:
            raise ConfigError(f"{name}: must be {what}, got {value!r}")
        xs = tuple(_number(name, v, False, what) for v in value)
        if not all(math.isfinite(v) for v in xs):
            raise ConfigError(f"{name}: must be {what}, got {value!r}")
        return xs
    if kind == "box":
        what = "[[x_min, x_max], [y_min, y_max]] with finite x_min <= x_max and y_min <= y_max"
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise ConfigError(f"{name}: must be {what}, got {value!r}")
        box = []
        for side in value:
            if not isinstance(side, (list, tuple)) or len(side) != 2:
                raise ConfigError(f"{name}: must be {what}, got {value!r}")
            lo, hi = (_number(name, v, False, what) for v in side)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ConfigError(f"{name}: must be {what}, got {value!r}")
            box.append((lo, hi))
        return tuple(box)
    raise AssertionError(f"no rule kind {kind}")


def _check_reachable(s: Scenario) -> None:
    """system-model §3: every start–end pair the boxes admit must be at most T·v apart."""
    (sx0, sx1), (sy0, sy1) = s.uav_start_box
    (ex0, ex1), (ey0, ey1) = s.uav_end_box
    dx = max(abs(ex1 - sx0), abs(sx1 - ex0))
    dy = max(abs(ey1 - sy0), abs(sy1 - ey0))
    farthest = math.hypot(dx, dy)
    reach = s.n_slots * s.uav_speed
    if farthest > reach * (1 + 1e-12):
        raise ConfigError(
            f"uav_start_box, uav_end_box: the farthest start-end pair is {farthest:.1f} m apart, more than "
            f"n_slots*uav_speed = {s.n_slots}*{s.uav_speed:g} = {reach:.1f} m; shrink or move the boxes, "
            "or raise n_slots or uav_speed"
        )


def check_field_names(names) -> None:
    """Refuse a name that is not a scenario field, listing the fields."""
    known = {f.name for f in dataclasses.fields(Scenario)}
    for name in names:
        if name not in known:
            raise ConfigError(f"{name}: unknown scenario field; allowed: {', '.join(sorted(known))}")


def _parse_toml(text: str, where: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"scenario: {where} is not valid TOML: {exc}") from None
