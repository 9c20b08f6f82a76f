"""The one parameter set: defaults, sources, validation, ROS params files."""

import math
import re
from pathlib import Path

import pytest
import yaml

from wmr_control.base.spec import ParameterError, check_value, numeric_fields, spec_of, with_prefix
from wmr_control.model.robot import ChassisParams, MotorParams, RobotParams
from wmr_control.storage.params_files import (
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
    } | {
        "contact." + k for k in ("model", "friction", "longitudinal_stiffness",
                                 "cornering_stiffness", "caster_offset", "slip_speed_floor")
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
    """Each effect at 0 is gone from the plant, not just stored as 0."""
    from wmr_control.model.plant import DynamicPlant

    off = robot.replace({"motor.coulomb_friction": 0, "motor.stiction_torque": 0,
                         "motor.current_limit": 0, "motor.dead_zone": 0,
                         "motor.viscous_friction": 0})
    m = off.motor
    small = 0.6 * robot.motor.dead_zone  # inside the default dead zone
    held, free = DynamicPlant(robot, dt=0.001), DynamicPlant(off, dt=0.001)
    held.advance(small, small, 0.01)
    free.advance(small, small, 0.01)
    assert held.state.current_r == 0.0 and free.state.current_r > 0.0  # no dead zone
    free.advance(small, small, 2.0)
    assert not (free.state.stuck_r or free.state.stuck_l)  # no stiction
    # neither Coulomb nor viscous friction: the steady speed is u / K_e (back-EMF alone)
    assert free.state.motor_speed_r == pytest.approx(small / m.back_emf_constant, rel=1e-6)
    burst = DynamicPlant(off, dt=0.0005)
    burst.advance(48.0, 48.0, 0.002)
    assert abs(burst.state.current_r) > 2 * robot.motor.current_limit  # no current limit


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


# Every accepted value is safe -----------------------------------------------------------------

def _all_groups():
    from wmr_control.graph.node_settings import CarrotTiming, PlantRates, StartPose
    from wmr_control.graph.validation import InputChecks
    from wmr_control.model.sensors import NoiseParams
    from wmr_control.paths.reference import PATHS
    from wmr_control.sim.config import CONTROLLER_GROUPS

    return [ChassisParams, MotorParams, *CONTROLLER_GROUPS.values(), *PATHS.values(), PlantRates,
            StartPose, CarrotTiming, NoiseParams, InputChecks]


def _bound_cases():
    for cls in _all_groups():
        for f in numeric_fields(cls):
            yield pytest.param(cls, f, id=f"{cls.__name__}.{f.name}")


@pytest.mark.parametrize("cls, f", list(_bound_cases()))
def test_every_parameter_is_bounded_with_a_reason(cls, f):
    spec = spec_of(f)
    assert math.isfinite(spec.minimum) and math.isfinite(spec.maximum), "unbounded"
    assert spec.bounds or spec.integer, "no reason given for the bounds"
    key = cls.key(f.name)
    low = math.nextafter(spec.minimum, -math.inf) if not spec.min_exclusive else spec.minimum
    high = math.nextafter(spec.maximum, math.inf) if not spec.max_exclusive else spec.maximum
    for outside in (low, high, spec.minimum - 1e300, spec.maximum + 1e300):
        with pytest.raises(ParameterError, match=re.escape(key) + ": must be"):
            check_value(key, outside, spec)


def test_messages_show_a_dimensionless_bound_without_its_unit():
    with pytest.raises(ParameterError) as err:
        RobotParams().replace({"motor.gear_ratio": 1e5})
    assert str(err.value) == "motor.gear_ratio: must be <= 10000, got 100000"
    with pytest.raises(ParameterError, match=r"must be <= 5 m, got 1e\+300$"):
        RobotParams().replace({"chassis.wheel_radius": 1e300})


def test_huge_integers_and_long_values_give_short_messages():
    with pytest.raises(ParameterError, match="must be finite") as err:
        RobotParams().replace({"chassis.mass": 10 ** 5000})
    assert len(str(err.value)) < 100
    with pytest.raises(ParameterError, match="expected a number") as err:
        RobotParams().replace({"chassis.mass": [[1] * 1000] * 1000})
    assert len(str(err.value)) < 120


def _ends(cls):
    """(key, value) at each accepted end of every parameter of ``cls``."""
    for f in numeric_fields(cls):
        spec = spec_of(f)
        lo = math.nextafter(spec.minimum, math.inf) if spec.min_exclusive else spec.minimum
        hi = math.nextafter(spec.maximum, -math.inf) if spec.max_exclusive else spec.maximum
        yield cls.key(f.name), "min", lo
        yield cls.key(f.name), "max", hi


STRONGEST = {"motor.torque_constant": 100.0, "motor.back_emf_constant": 100.0,
             "motor.current_limit": 0.0}
FRICTIONLESS = {"motor.coulomb_friction": 0.0, "motor.stiction_torque": 0.0}
FAST = {"pid.period": 1e-4, "fbl.rate": 1e4, "sim.physics_dt": 1e-4}

#: what an end needs of the other parameters to pass the cross-checks (a string: no batch run
#: can have it; the string is in the expected refusal). Where only the default PID gains would
#: make the wheel-speed loop unstable, the test takes a P loop at half its bound instead.
COMPANIONS = {
    ("chassis.com_offset", "min"): {"chassis.length": 20.0},
    ("chassis.com_offset", "max"): {"chassis.length": 20.0},
    ("chassis.length", "min"): {"chassis.front_distance": 0.0, "chassis.com_offset": 0.0},
    ("chassis.front_distance", "max"): {"chassis.length": 20.0},
    ("motor.torque_constant", "max"): {"motor.back_emf_constant": 100.0},
    ("motor.back_emf_constant", "max"): {"motor.torque_constant": 100.0},
    # 1 kN m of friction: only the strongest motor without a current limit breaks away
    ("motor.coulomb_friction", "max"): {"motor.stiction_torque": 1e3, **STRONGEST},
    ("motor.stiction_torque", "max"): {"motor.coulomb_friction": 0.0, **STRONGEST},
    ("motor.supply_voltage", "min"): {"motor.dead_zone": 0.0},
    # 2 pV left above the dead zone: only a frictionless motor turns (slowly)
    ("motor.dead_zone", "max"): {"motor.supply_voltage": 1e4, **FRICTIONLESS},
    ("motor.armature_resistance", "max"): {"motor.supply_voltage": 1e4},  # 10 A at rest
    ("motor.torque_constant", "min"): {"motor.back_emf_constant": 1e-4, **FRICTIONLESS},
    ("motor.back_emf_constant", "min"): {"motor.torque_constant": 1e-4, **FRICTIONLESS},
    # gains at their ends: a fast loop on a motor slow enough for them to be stable
    ("pid.kp", "max"): {"pid.ki": 0.0, **FAST, "motor.armature_resistance": 10.0},
    ("pid.ki", "max"): {**FAST, "motor.armature_resistance": 10.0},
    ("pid.kd", "max"): {"pid.ki": 0.0, **FAST, "motor.armature_resistance": 1e3,
                        "motor.supply_voltage": 1e4, "chassis.mass": 1e4},
    ("pid.voltage_limit", "max"): {"motor.supply_voltage": 1e4},
    ("fbl.k_l", "min"): {"fbl.rate": 1e4, "pid.period": 1e-4, "sim.physics_dt": 1e-4},
    ("fbl.k_theta", "min"): {"fbl.rate": 1e4, "pid.period": 1e-4, "sim.physics_dt": 1e-4},
    ("fbl.rate", "min"): "k_theta",  # needs |K_theta| < 2 rate: see the test
    ("fbl.rate", "max"): {"pid.period": 1e-4, "sim.physics_dt": 1e-4},
    ("fbl.min_distance", "max"): {"fbl.rho": 0.0},
    ("pid.period", "min"): {"fbl.rate": 1e4, "sim.physics_dt": 1e-5},
    ("pid.period", "max"): "whole multiple",  # above 1 / fbl.rate < 1/30 s: only a pid node
    ("sim.physics_dt", "min"): {"pid.period": 1e-4, "fbl.rate": 1e4},
    ("sim.physics_dt", "max"): "whole multiple",  # above pid.period: only a sim_plant node
}


def stable_gains(values):
    """No change where the default PID gains keep the wheel-speed loop of the robot in
    ``values`` stable; else a P loop (ki = kd = 0) at half the largest stable kp."""
    from wmr_control.control.pid import PidParams

    robot = RobotParams().replace({k: v for k, v in values.items()
                                   if k.startswith(("chassis.", "motor."))})
    period = values.get("pid.period", PidParams().period)
    pid = PidParams(period=period)
    modes = robot.wheel_modes()
    if all(pid.pole_radius(a, b) < 1.0 for _, a, b in modes):
        return {}
    loop = PidParams(kp=1e4, ki=0.0, period=period)
    kp = min(loop.largest_stable_kp(a, b) for _, a, b in modes)
    return {"pid.kp": kp / 2, "pid.ki": 0.0}


def _extreme_cases():
    from wmr_control.sim.config import CONTROLLER_GROUPS

    for cls in [ChassisParams, MotorParams, *CONTROLLER_GROUPS.values()]:
        for key, end, value in _ends(cls):
            yield pytest.param(key, end, value, id=f"{key}={end}")


@pytest.mark.parametrize("key, end, value", list(_extreme_cases()))
def test_each_parameter_at_its_ends_simulates_finitely(key, end, value):
    import numpy as np

    from wmr_control.control.outer_laws import CONTROLLERS
    from wmr_control.paths.reference import make_path
    from wmr_control.sim.config import loop_config
    from wmr_control.sim.loop import run_closed_loop

    extra = COMPANIONS.get((key, end), {})
    if extra == "k_theta":  # the slowest outer loop with gains it can run
        rate = value
        extra = {"fbl.k_theta": -rate, "fbl.k_l": -rate, "pid.period": 1 / rate,
                 "sim.physics_dt": 1 / rate}
    elif isinstance(extra, str):
        with pytest.raises(ParameterError, match=extra):
            loop_config({key: value})
        return
    group = key.split(".", 1)[0]
    controller = group if group in CONTROLLERS else "fbl"
    values = {key: value, **extra}
    if not key.startswith("pid."):
        values.update(stable_gains(values))
    config = loop_config(values, controller=controller)
    duration = 0.1 if config.sim.physics_dt < 1e-4 else 0.5
    result = run_closed_loop(make_path("circle"), config, duration)
    assert all(np.all(np.isfinite(v)) for v in result.series.values())
    assert np.isfinite(result.energy_j)


def test_voltage_limit_is_checked_against_the_supply():
    from types import SimpleNamespace

    from wmr_control.control.pid import PidParams, check_inner_loop
    from wmr_control.model.robot import ChassisParams
    from wmr_control.sim.config import loop_config

    robot = {"motor": MotorParams(), "chassis": ChassisParams()}
    with pytest.raises(ParameterError, match=r"pid\.voltage_limit \(100 V\) must not exceed "
                                             r"motor\.supply_voltage \(48 V\)"):
        loop_config({"pid.voltage_limit": 100.0})
    check_inner_loop(SimpleNamespace(pid=PidParams(voltage_limit=48.0), **robot))
    node_pid = with_prefix(PidParams, "")(voltage_limit=60.0)  # pid_controller's bare names
    with pytest.raises(ParameterError, match=r"^voltage_limit \(60 V\)"):
        check_inner_loop(SimpleNamespace(pid=node_pid, **robot))
    assert loop_config({"pid.voltage_limit": 24.0}).pid.output_limit(48.0) == 24.0


@pytest.mark.parametrize("values, words", [
    ({"motor.current_limit": 1e-6}, "motor.current_limit"),  # 60 nN m against 5 mN m
    ({"motor.supply_voltage": 0.5, "motor.dead_zone": 0.45}, "motor.supply_voltage"),  # 43 mA
])
def test_a_motor_that_could_never_start_is_refused(values, words):
    from wmr_control.sim.config import loop_config

    with pytest.raises(ParameterError, match=rf"the motor can never start: .*\({words}\)"):
        loop_config(values)
    loop_config({"motor.current_limit": 0.09})  # 5.4 mN m: it breaks away


# Params files are read as rcl reads them ------------------------------------------------------

RCL_CASES = {
    "mixed_list": '/**:\n  ros__parameters:\n    foo: [1, "a"]\n',
    "int_and_float": "node:\n  ros__parameters:\n    foo: [1, 2.0]\n",
    "alias": "node:\n  ros__parameters:\n    a: &x 1.0\n    b: *x\n",
    "value_before_parameters": "node:\n  foo: 1\n",
    "key_beside_parameters": "node:\n  ros__parameters:\n    a: 1\n  other: 2\n",
    "list_at_top": "- 1\n",
    "bad_node_name": "'bad node':\n  ros__parameters:\n    a: 1\n",
    "fine": "/**:\n  ros__parameters:\n    chassis: {mass: 70.0}\n    names: [a, b]\n"
            "sim_plant:\n  ros__parameters:\n    lockstep: true\n",
    "namespaced": "/ns:\n  node:\n    ros__parameters:\n      foo: 1\n",
    "wildcard_node": "/**/carrot:\n  ros__parameters:\n    rate: 100.0\n",
}


def _rcl_accepts(path: Path) -> bool:
    import rclpy

    ctx = rclpy.Context()
    try:
        rclpy.init(args=["--ros-args", "--params-file", str(path)], context=ctx)
        return True
    except Exception:  # noqa: BLE001 - rclpy's RCLError: rcl refused the file
        return False
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("name", sorted(RCL_CASES))
def test_params_files_refused_exactly_where_rcl_refuses_them(tmp_path, name):
    f = tmp_path / f"{name}.yaml"
    f.write_text(RCL_CASES[name])
    try:
        read_ros_params(f)
        ours = True
    except ParameterError as exc:
        ours = False
        assert str(exc).startswith(str(f)) and "\n" not in str(exc)
    assert ours == _rcl_accepts(f)


@pytest.mark.parametrize("text, words", [
    ("[" * 100_000, "nested more than"),
    ("a: &a [x, x]\nb: &b [*a, *a]\nc: [*b, *b]\n", "aliases"),
    ("/**:\n  ros__parameters:\n    chassis: {mass: 1\n    x: [\n", "line 4, column 6"),
])
def test_params_file_yaml_errors_are_one_short_line(tmp_path, text, words):
    f = tmp_path / "p.yaml"
    f.write_text(text)
    with pytest.raises(ParameterError) as err:
        read_ros_params(f)
    message = str(err.value)
    assert message.startswith(f"{f}: not valid YAML: ") and words in message
    assert "\n" not in message and len(message) < 200 + len(str(f))


def test_params_files_must_be_small_regular_text(tmp_path):
    with pytest.raises(ParameterError, match="^/dev/zero: not a regular file$"):
        read_ros_params("/dev/zero")
    big = tmp_path / "big.yaml"
    big.write_text("#" * (2 << 20))
    with pytest.raises(ParameterError, match="big.yaml: .*too large"):
        read_ros_params(big)
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"/**:\n  ros__parameters:\n    a: \xff\xfe\n")
    with pytest.raises(ParameterError, match=r"bin\.yaml: not a text file \(invalid UTF-8 at "
                                             r"byte 31\)"):
        read_ros_params(binary)
    with pytest.raises(ParameterError, match="is a directory"):
        read_ros_params(tmp_path)


@pytest.mark.parametrize("namespace", ["", "/", "robot", "/robot1", "/a_b/c2", "bad ns", "1abc",
                                       "//", "/a/", "/~", "a{b}", "/a" * 100, "/a" * 130,
                                       "_x/y"])
def test_namespace_check_agrees_with_rclpy(namespace):
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace

    from wmr_control.base.names import namespace_problem

    full = namespace if namespace.startswith("/") else "/" + namespace
    try:
        validate_namespace(full)
        valid = True
    except InvalidNamespaceException:
        valid = False
    problem = namespace_problem(namespace)
    assert (problem is None) == valid, problem


def _within(spec, fraction: float) -> float:
    """A value inside ``spec``'s range at ``fraction`` of the way, on a log scale where the
    range is positive (so tiny and huge values are drawn alike)."""
    lo, hi = spec.minimum, spec.maximum
    if lo > 0:
        value = math.exp(math.log(lo) + fraction * (math.log(hi) - math.log(lo)))
    else:
        value = lo + fraction * (hi - lo)
    return min(max(value, math.nextafter(lo, math.inf)), math.nextafter(hi, -math.inf))


def _robot_fractions():
    from hypothesis import strategies as st

    keys = [cls.key(f.name) for cls in (ChassisParams, MotorParams) for f in numeric_fields(cls)]
    ends = st.sampled_from([0.0, 1.0])
    return st.fixed_dictionaries({k: st.one_of(ends, st.floats(0.0, 1.0)) for k in keys})


def test_accepted_robots_simulate_finitely():
    """Property: any robot that passes validation (many parameters near their ends at once,
    the dependent ones placed inside what the cross-checks allow) simulates finitely."""
    import numpy as np
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from wmr_control.paths.reference import PATHS, make_path
    from wmr_control.sim.config import loop_config
    from wmr_control.sim.loop import run_closed_loop

    specs = RobotParams.specs()

    @settings(max_examples=30, deadline=None, derandomize=True)
    @given(_robot_fractions(), st.sampled_from(sorted(PATHS)))
    def check(fractions, trajectory):
        v = {k: _within(specs[k], f) for k, f in fractions.items()}
        length = v["chassis.length"]
        h_max = specs["chassis.com_offset"].maximum  # |h| below the length and its own bound
        v["chassis.com_offset"] = (2 * fractions["chassis.com_offset"] - 1) * 0.99 * min(
            length, h_max)
        v["chassis.front_distance"] = fractions["chassis.front_distance"] * length
        v["motor.back_emf_constant"] = min(max(v["motor.torque_constant"] * (
            0.5 + 1.5 * fractions["motor.back_emf_constant"]), 1e-4), 100.0)
        v["motor.dead_zone"] = 0.99 * fractions["motor.dead_zone"] * v["motor.supply_voltage"]
        v["motor.stiction_torque"] = min((1 + fractions["motor.stiction_torque"]) * v[
            "motor.coulomb_friction"], 1e3) if fractions["motor.stiction_torque"] > 0.5 else 0.0
        if v["motor.torque_constant"] * v["motor.current_limit"] == 0.0:
            v["motor.current_limit"] = 0.0  # a limit too small to give any torque: none
        motor = MotorParams(**{k.split(".", 1)[1]: v[k] for k in v if k.startswith("motor.")}
                            | {"stiction_torque": 0.0, "coulomb_friction": 0.0})
        torque = v["motor.torque_constant"] * motor.starting_current()[0]
        friction = max(v["motor.coulomb_friction"], v["motor.stiction_torque"])
        if friction >= torque:  # a motor that can start: its friction scaled below its torque
            for k in ("motor.coulomb_friction", "motor.stiction_torque"):
                v[k] *= 0.9 * torque / friction
        v.update(stable_gains(v))  # a stable wheel-speed loop
        config = loop_config(v)  # accepted by construction
        result = run_closed_loop(make_path(trajectory), config, 0.3)
        assert all(np.all(np.isfinite(s)) for s in result.series.values())
        assert math.isfinite(result.energy_j)
        runs.append(trajectory)

    runs: list[str] = []
    check()
    assert len(runs) >= 30
