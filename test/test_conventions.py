"""The conventions a Nav2 or diff_drive_controller user brings (issue 21), the pure rules: each
checked against values written out by hand from ros2_controllers' Jazzy files, no ROS."""

import math
import struct

import pytest

from wmr_control.base.spec import ParameterError
from wmr_control.control.speed_limiter import AngularLimits, LinearLimits
from wmr_control.graph.conventions import (
    DIFF_DRIVE_ALIASES,
    covariance_diagonal,
    limits_from_controller,
    not_taken_warnings,
    paired,
)
from wmr_control.graph.health import WARN, Problem
from wmr_control.graph.topic_types import Mismatch, TypeWatch, mismatches
from wmr_control.model.odometry import OdometryParams, WheelOdometry
from wmr_control.storage.bag import Resends

# diff_drive_controller's parameters that are ours under the same name (its
# diff_drive_controller_parameter.yaml, Jazzy), and the four it names differently
SAME_NAME = ("cmd_vel_timeout", "publish_limited_velocity", "enable_odom_tf", "tf_frame_prefix",
             "pose_covariance_diagonal", "twist_covariance_diagonal",
             *(f"{axis}.{limit}" for axis in ("linear.x", "angular.z")
               for limit in ("max_velocity", "min_velocity", "max_acceleration",
                             "max_deceleration", "max_jerk")))


# Names: aliases ------------------------------------------------------------------------------

def test_the_aliases_are_diff_drive_controllers_names_of_ours():
    assert DIFF_DRIVE_ALIASES == {"wheel_separation": "chassis.track_width",
                                  "wheel_radius": "chassis.wheel_radius",
                                  "odom_frame_id": "odom_frame", "base_frame_id": "base_frame"}
    limits = {*LinearLimits.specs(), *AngularLimits.specs()}
    assert {k for k in SAME_NAME if k.startswith(("linear.", "angular."))} == limits


@pytest.mark.parametrize(("given", "expected"), [
    ({"wheel_separation": 0.4}, {"wheel_separation": 0.4, "chassis.track_width": 0.4}),
    ({"chassis.track_width": 0.6}, {"wheel_separation": 0.6, "chassis.track_width": 0.6}),
    ({"wheel_separation": 0.4, "chassis.track_width": 0.4},
     {"wheel_separation": 0.4, "chassis.track_width": 0.4}),
    ({"base_frame_id": "base_footprint", "k": 1},
     {"base_frame_id": "base_footprint", "base_frame": "base_footprint", "k": 1}),
    ({"k": 1}, {"k": 1}),
])
def test_one_name_given_gives_both(given, expected):
    assert paired(given, DIFF_DRIVE_ALIASES) == expected


def test_both_names_with_different_values_are_refused_naming_both():
    with pytest.raises(ParameterError) as err:
        paired({"wheel_separation": 0.4, "chassis.track_width": 0.5}, DIFF_DRIVE_ALIASES,
               "diff_drive_controller's")
    text = str(err.value)
    for words in ("wheel_separation (0.4)", "chassis.track_width (0.5)",
                  "diff_drive_controller's name and ours", "give one of them"):
        assert words in text


# Spelling: the limits -------------------------------------------------------------------------

def test_nan_is_no_limit_and_a_negative_deceleration_is_its_size():
    """The example file's limits (all .NAN) and a Jazzy-signed deceleration, in ours: 0 is
    "no limit" for acceleration and jerk, the widest range allowed for velocity, min_velocity
    = -max_velocity (control_toolbox RateLimiter::set_params: min NaN -> -max)."""
    nan = math.nan
    given = {f"{a}.{n}": nan for a in ("linear.x", "angular.z")
             for n in ("max_velocity", "min_velocity", "max_acceleration", "max_deceleration",
                       "max_jerk")}
    out, notes = limits_from_controller(given, {})
    assert out == {"linear.x.max_velocity": 100.0, "linear.x.min_velocity": -100.0,
                   "linear.x.max_acceleration": 0.0, "linear.x.max_deceleration": 0.0,
                   "linear.x.max_jerk": 0.0,
                   "angular.z.max_velocity": 1000.0, "angular.z.min_velocity": -1000.0,
                   "angular.z.max_acceleration": 0.0, "angular.z.max_deceleration": 0.0,
                   "angular.z.max_jerk": 0.0}
    assert len(notes) == 10 and all("diff_drive_controller" in n for n in notes)
    out, notes = limits_from_controller({"linear.x.max_deceleration": -1.5,
                                         "angular.z.min_velocity": nan},
                                        {"angular.z.max_velocity": 2.0})
    assert out == {"linear.x.max_deceleration": 1.5, "angular.z.min_velocity": -2.0}
    assert "stored as 1.5 m/s^2" in notes[0]


def test_our_own_spelling_passes_unchanged():
    given = {"linear.x.max_deceleration": 1.0, "linear.x.min_velocity": -0.5,
             "angular.z.max_jerk": 0.0, "rate": 100.0, "base_frame": "base_link"}
    assert limits_from_controller(given, {}) == (given, [])


def test_only_parameters_that_change_behaviour_are_warned_about():
    quiet = {"wheel_separation_multiplier": 1.0, "open_loop": False,
             "linear.x.min_jerk": math.nan, "angular.z.has_velocity_limits": True,
             "left_wheel_names": ["left_wheel_joint"], "wheel_separation": 0.4}
    assert not_taken_warnings(quiet) == []
    loud = not_taken_warnings({"wheel_separation_multiplier": 1.05, "linear.x.min_jerk": -2.0,
                               "publish_rate": 50.0})
    assert len(loud) == 3
    assert loud[0].startswith("wheel_separation_multiplier: 1.05 is not taken")
    assert "symmetric" in loud[1]


# 3. Covariances --------------------------------------------------------------------------------

def test_a_given_pose_covariance_is_used_as_it_is_else_it_grows_with_distance():
    odo = WheelOdometry(0.1, 0.5)
    odo.update(0, 0.0, 0.0)
    odo.update(1_000_000_000, 20.0, 20.0)  # both wheels 20 rad: 2 m straight ahead
    params = OdometryParams(position_variance_rate=1e-4, heading_variance_rate=4e-4)
    assert odo.pose_diagonal(params) == pytest.approx((2e-4, 2e-4, 1e6, 1e6, 1e6, 8e-4))
    given = (0.001, 0.001, 0.001, 0.001, 0.001, 0.01)  # its documentation's starting values
    assert odo.pose_diagonal(params, given) == given


@pytest.mark.parametrize(("value", "empty_allowed", "words"), [
    ([0.1] * 5, True, "expected 6 variances (x, y, z, roll, pitch, yaw) or none, got 5"),
    ([], False, "expected 6 variances (x, y, z, roll, pitch, yaw), got 0"),
    ([0.0] * 5 + [-1.0], True, "the yaw variance must be a finite number >= 0, got -1.0"),
    ([0.0, math.nan, 0, 0, 0, 0], True, "the y variance must be a finite number >= 0"),
    ([True] * 6, True, "the x variance must be a finite number >= 0, got True"),
])
def test_a_covariance_diagonal_is_six_finite_variances(value, empty_allowed, words):
    with pytest.raises(ParameterError) as err:
        covariance_diagonal(empty_allowed)(value)
    assert words in str(err.value)
    assert covariance_diagonal(True)([]) == ()
    assert covariance_diagonal(False)([0, 1, 2, 3, 4, 5]) == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)


# 2. A publisher of another type --------------------------------------------------------------

TWIST, STAMPED = "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"


def test_a_publisher_of_another_type_is_a_mismatch_once_per_type():
    subscribed = {"/cmd_vel": {STAMPED}, "/joint_states": {"sensor_msgs/msg/JointState"},
                  "/quiet": {"std_msgs/msg/String"}}
    publishers = {"/cmd_vel": [("/teleop", TWIST), ("/nav", TWIST), ("/ok", STAMPED),
                               ("/nav", TWIST)],
                  "/joint_states": [("/plant", "sensor_msgs/msg/JointState"),
                                    ("/odd", "nav_msgs/msg/Odometry")]}
    assert mismatches(subscribed, publishers) == [
        Mismatch("/cmd_vel", TWIST, STAMPED, ("/nav", "/teleop")),
        Mismatch("/joint_states", "nav_msgs/msg/Odometry", "sensor_msgs/msg/JointState",
                 ("/odd",))]
    assert mismatches(subscribed, {"/cmd_vel": [("/ok", STAMPED)]}) == []


def test_the_warning_says_what_is_published_what_is_taken_and_what_to_do():
    assert Mismatch("/cmd_vel", TWIST, STAMPED, ("/teleop",)).message() == (
        "cmd_vel has a publisher of geometry_msgs/msg/Twist (/teleop), this node takes "
        "geometry_msgs/msg/TwistStamped: its messages never arrive; set "
        "use_stamped_cmd_vel:=false (or publish TwistStamped: teleop_twist_keyboard's "
        "stamped:=true, Nav2's enable_stamped_cmd_vel: true)")
    assert Mismatch("/robot1/cmd_vel", STAMPED, TWIST, ()).message().endswith(
        "its messages never arrive; set use_stamped_cmd_vel:=true")
    assert Mismatch("/odom", "std_msgs/msg/String", "nav_msgs/msg/Odometry",
                    ("/x",)).message().endswith("its messages never arrive")


def test_each_mismatch_is_told_once_and_reported_while_it_lasts():
    watch = TypeWatch()
    a = Mismatch("/cmd_vel", TWIST, STAMPED, ("/teleop",))
    b = Mismatch("/cmd_vel", "std_msgs/msg/String", STAMPED, ("/x",))
    assert watch.update([a]) == [a]
    assert watch.update([a]) == []  # still there: told already
    assert watch.problems() == [Problem(WARN, a.message())]
    assert watch.update([a, b]) == [b]
    assert watch.update([]) == [] and watch.problems() == []  # gone: no problem
    assert watch.update([a]) == []  # back: told once is enough


# 4. A re-sent sample is not a new one -------------------------------------------------------

ODOM, STRING = "nav_msgs/msg/Odometry", "std_msgs/msg/String"


def cdr(stamp_ns: int, body: bytes = b"payload") -> bytes:
    """A little-endian CDR message that starts with a header stamped ``stamp_ns`` (the
    encapsulation, then builtin_interfaces/Time: int32 sec, uint32 nanosec)."""
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return b"\x00\x01\x00\x00" + struct.pack("<iI", sec, nsec) + body


def test_a_message_equal_to_the_previous_one_on_its_topic_is_a_repeat():
    rule = Resends()
    written = [(topic, data) for topic, msgtype, t, data in [
        ("/odom", ODOM, 5, cdr(5_000_000)),
        ("/odom", ODOM, 5, cdr(5_000_000)),            # re-sent: skipped
        ("/joint_states", ODOM, 5, cdr(5_000_000)),    # same bytes, another topic: new
        ("/odom", ODOM, 5, cdr(5_000_000, b"0 V")),    # same stamp, other content: new
        ("/odom", ODOM, 5, cdr(5_000_000)),            # not the previous one: new
        ("/odom", ODOM, 10, cdr(10_000_000)),
        ("/odom", ODOM, 10, cdr(10_000_000)),          # skipped
        ("/odom", ODOM, 10, cdr(10_000_000)),          # skipped
    ] if not rule.repeat(topic, msgtype, t, data)]
    assert written == [("/odom", cdr(5_000_000)), ("/joint_states", cdr(5_000_000)),
                       ("/odom", cdr(5_000_000, b"0 V")), ("/odom", cdr(5_000_000)),
                       ("/odom", cdr(10_000_000))]
    assert rule.skipped == {"/odom": 3}


def test_a_zero_stamp_repeats_only_at_the_same_bag_time_and_no_stamp_never():
    rule = Resends()
    # a command stamped 0 ("now") sent again later: a new sample each time
    assert not rule.repeat("/cmd_vel", ODOM, 100, cdr(0))
    assert not rule.repeat("/cmd_vel", ODOM, 200, cdr(0))
    # lockstep's step 0 sent again while the clock stands at 0: a repeat
    assert rule.repeat("/cmd_vel", ODOM, 200, cdr(0))
    # a type without a header: nothing says which sample it is
    text = b"\x00\x01\x00\x00" + struct.pack("<I", 3) + b"ab\x00"
    assert not rule.repeat("/robot_description", STRING, 0, text)
    assert not rule.repeat("/robot_description", STRING, 0, text)
    assert rule.skipped == {"/cmd_vel": 1}
    # on simulated time 0 is step 0's time: answered again after the clock moved, a repeat
    simulated = Resends(simulated=True)
    assert not simulated.repeat("/motor_voltage", ODOM, 0, cdr(0))
    assert simulated.repeat("/motor_voltage", ODOM, 5_000_000, cdr(0))
