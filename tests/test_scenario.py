import dataclasses

import pytest

from lscbench import ConfigError, Scenario
from lscbench.cli import parse_assignment, scenario_with_overrides


def test_presets_hold_the_spec_defaults():
    default, paper = Scenario.preset("default"), Scenario.preset("paper")
    assert default == Scenario()  # the dataclass defaults are preset `default`
    assert default.sensing_gain_db == 72.0 and paper.sensing_gain_db == 0.0
    assert dataclasses.replace(paper, sensing_gain_db=72.0) == default
    assert default.n_antennas == 6 and default.n_uavs == 4 and default.n_slots == 40
    assert default.uav_start_box == ((-150.0, -80.0), (60.0, 150.0))
    assert default.target_start == (-60.0, 100.0, 70.0)
    assert default.p_max_w == pytest.approx(10.0) and default.noise_uav_w == pytest.approx(1e-11)


def test_toml_round_trip_and_replace(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('n_uavs = 2\nsensing_constraint = "per_slot"\nuav_end_box = [[0, 10], [0, 10]]\n')
    s = Scenario.from_toml(path)
    assert s.n_uavs == 2 and s.sensing_constraint == "per_slot" and s.uav_end_box == ((0.0, 10.0), (0.0, 10.0))
    assert s.replace(n_uavs=3).n_uavs == 3 and s.n_uavs == 2
    assert scenario_with_overrides("default", ["n_uavs=5", "gbs_xy=[1, 2]"]).gbs_xy == (1.0, 2.0)
    assert parse_assignment("sensing_constraint=per_slot") == ("sensing_constraint", "per_slot")


def nudged(value):
    """A valid value near ``value`` of the same type: a count one larger, a number 1 % larger, a vector or box with
    its first coordinate 1 m further, the other sensing rule, the other bool."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        return value * 1.01
    if isinstance(value, str):
        return {"average": "per_slot", "per_slot": "average"}[value]
    return (nudged(value[0]) if isinstance(value[0], tuple) else value[0] + 1.0, *value[1:])


def test_content_hash_tracks_every_field():
    base = Scenario.preset("default")
    assert base.content_hash() == Scenario.preset("default").content_hash()
    hashes = {base.content_hash()}
    for field in dataclasses.fields(Scenario):
        changed = base.replace(**{field.name: nudged(getattr(base, field.name))})
        assert getattr(changed, field.name) != getattr(base, field.name)
        hashes.add(changed.content_hash())
    assert len(hashes) == 1 + len(dataclasses.fields(Scenario))  # every field, each change its own hash


BAD = [
    ({"n_antennas": 0}, "n_antennas"),
    ({"n_uavs": 0}, "n_uavs"),
    ({"n_uavs": 9}, "n_uavs"),
    ({"n_uavs": 2.5}, "n_uavs"),
    ({"n_uavs": True}, "n_uavs"),
    ({"n_slots": 1}, "n_slots"),
    ({"n_slots": 20}, "uav_start_box, uav_end_box"),  # missions unreachable in 20 slots
    ({"uav_speed": 0.0}, "uav_speed"),
    ({"uav_speed": "fast"}, "uav_speed"),
    ({"p_max": float("inf")}, "p_max"),
    ({"noise_uav": float("nan")}, "noise_uav"),
    ({"uav_start_box": ((-80.0, -150.0), (60.0, 150.0))}, "uav_start_box"),
    ({"uav_end_box": ((0.0, 1.0),)}, "uav_end_box"),
    ({"gbs_xy": (0.0,)}, "gbs_xy"),
    ({"target_start": (0.0, 0.0, float("inf"))}, "target_start"),
    ({"gm_memory_azimuth": 1.5}, "gm_memory_azimuth"),
    ({"gm_std_elevation": -1.0}, "gm_std_elevation"),
    ({"d_min": -1.0}, "d_min"),
    ({"sensing_constraint": "sometimes"}, "sensing_constraint"),
    ({"path_loss_on_squared_distance": 1}, "path_loss_on_squared_distance"),
    ({"uav_altitude": 0.0}, "uav_altitude"),
    ({"bogus_field": 1}, "bogus_field"),
]


@pytest.mark.parametrize("fields,name", BAD)
def test_bad_values_name_their_field(fields, name):
    with pytest.raises(ConfigError) as err:
        Scenario.preset("default").replace(**fields)
    message = str(err.value)
    assert message.startswith(name + ":") and "\n" not in message
    assert isinstance(err.value, ValueError)


def test_every_constructor_path_validates(tmp_path):
    with pytest.raises(ConfigError, match="^n_uavs:"):
        Scenario(n_uavs=20)
    with pytest.raises(ConfigError, match="^n_uavs:"):
        Scenario.from_mapping({"n_uavs": -1})
    bad = tmp_path / "bad.toml"
    bad.write_text("n_antennas = -3\n")
    with pytest.raises(ConfigError, match="^n_antennas:"):
        Scenario.from_toml(bad)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("antennas = 3\n")
    with pytest.raises(ConfigError, match="^antennas: unknown scenario field"):
        Scenario.from_toml(unknown)
    broken = tmp_path / "broken.toml"
    broken.write_text("n_uavs = = 3\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        Scenario.from_toml(broken)
    with pytest.raises(ConfigError, match="cannot read"):
        Scenario.from_toml(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="^scenario: unknown preset"):
        Scenario.preset("nope")
    with pytest.raises(ConfigError, match="^n_slots:"):
        scenario_with_overrides("default", ["n_slots=[1, 2]"])
