"""The one parameter set: defaults, sources, validation, ROS params files."""

from pathlib import Path

import pytest
import yaml

from wmr_control.params import (
    ParameterError,
    RobotParams,
    annotated_robot_yaml,
    load_robot,
    parse_assignment,
    read_ros_params,
)

REPO = Path(__file__).resolve().parents[1]


def test_every_parameter_has_unit_description_and_source():
    for key, spec in RobotParams.specs().items():
        assert spec.unit and spec.description and spec.source, key


def test_schema_names_match_the_issue():
    expected = {
        "chassis." + k for k in ("mass", "inertia", "com_offset", "track_width", "wheel_radius",
                                 "length", "front_distance")
    } | {
        "motor." + k for k in ("gear_ratio", "torque_constant", "back_emf_constant",
                               "armature_resistance", "armature_inductance", "rotor_inertia",
                               "viscous_friction", "coulomb_friction", "stiction_torque",
                               "current_limit", "supply_voltage", "dead_zone")
    }
    assert set(RobotParams().to_dict()) == expected


def test_config_robot_yaml_holds_the_defaults():
    from_file = load_robot(REPO / "config" / "robot.yaml")
    assert from_file == RobotParams()
    raw = yaml.safe_load((REPO / "config" / "robot.yaml").read_text())
    assert set(raw) == {"/**"} and "ros__parameters" in raw["/**"]


def test_defaults_are_one_consistent_vehicle(robot):
    m, c = robot.motor, robot.chassis
    # Maxon RE40 48 V: K_t and K_e are the same constant in SI units.
    assert m.torque_constant == pytest.approx(m.back_emf_constant, rel=0.01)
    # ERRATA: about 80 kg and about 0.8 m/s top speed.
    assert c.mass == 80.0
    assert 0.8 <= robot.max_wheel_speed * c.wheel_radius <= 0.95
    # Centre of mass at the chassis centre.
    assert c.com_offset == pytest.approx(c.front_distance - c.length / 2)
    assert c.inertia == pytest.approx(c.mass * (c.length**2 + c.track_width**2) / 12, rel=1e-4)


def test_annotated_yaml_round_trips(tmp_path, robot):
    changed = robot.replace({"chassis.mass": 91.5, "motor.dead_zone": 0.0})
    f = tmp_path / "r.yaml"
    f.write_text(annotated_robot_yaml(changed))
    assert load_robot(f) == changed


@pytest.mark.parametrize("key, value, words", [
    ("chassis.mass", -3.0, "chassis.mass"),
    ("chassis.wheel_radius", 0.0, "chassis.wheel_radius"),
    ("motor.armature_inductance", float("nan"), "finite"),
    ("motor.gear_ratio", "ten", "expected a number"),
    ("motor.dead_zone", 60.0, "motor.dead_zone"),
    ("chassis.front_distance", 5.0, "chassis.length"),
    ("motor.stiction_torque", 1e-4, "motor.coulomb_friction"),
    ("chassis.massive", 1.0, "unknown parameter"),
    ("wheels.radius", 1.0, "unknown parameter"),
])
def test_invalid_values_are_refused_naming_the_parameter(robot, key, value, words):
    with pytest.raises(ParameterError, match=words.replace(".", r"\.")):
        robot.replace({key: value})


def test_zero_switches_effects_off(robot):
    off = robot.replace({"motor.coulomb_friction": 0, "motor.stiction_torque": 0,
                         "motor.current_limit": 0, "motor.dead_zone": 0,
                         "motor.viscous_friction": 0})
    assert off.motor.current_limit == 0.0


def test_params_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters: [1, 2\n")
    with pytest.raises(ParameterError, match="bad.yaml"):
        read_ros_params(bad)
    with pytest.raises(ParameterError, match="cannot read"):
        read_ros_params(tmp_path / "missing.yaml")
    no_section = tmp_path / "x.yaml"
    no_section.write_text("/**:\n  chassis: {mass: 1}\n")
    with pytest.raises(ParameterError, match="ros__parameters"):
        read_ros_params(no_section)


def test_yaml_is_parsed_as_data_only(tmp_path):
    evil = tmp_path / "evil.yaml"
    evil.write_text("/**:\n  ros__parameters:\n    chassis:\n"
                    "      mass: !!python/object/apply:os.getcwd []\n")
    with pytest.raises(ParameterError, match="not valid YAML"):
        read_ros_params(evil)


def test_node_section_overrides_the_wildcard(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    chassis: {mass: 70.0}\n"
                 "sim_plant:\n  ros__parameters:\n    chassis: {mass: 75.0}\n")
    assert read_ros_params(f)["chassis.mass"] == 70.0
    assert read_ros_params(f, "sim_plant")["chassis.mass"] == 75.0


def test_parse_assignment():
    assert parse_assignment("chassis.mass=90") == ("chassis.mass", 90)
    assert parse_assignment("fbl.k_l = -20.5") == ("fbl.k_l", -20.5)
    with pytest.raises(ParameterError):
        parse_assignment("chassis.mass")
    with pytest.raises(ParameterError):
        parse_assignment("chassis.mass=")
