"""The lockstep loop's fast paths give what the general code gives (issue 26): the wheels'
check on the graph's own messages, the finite check, the robot of a node's settings, the
nodes' clock reading."""

import array
import itertools
import math
from types import SimpleNamespace

import numpy as np
import pytest

from wmr_control.base.numerics import finite
from wmr_control.base.wheels import LEFT_JOINT, RIGHT_JOINT, wheel_pair
from wmr_control.graph.validation import all_finite, wheel_values
from wmr_control.model.robot import ChassisParams, ContactParams, MotorParams, RobotParams

BIG = 1.7976931348623157e308
NUMBERS = [0.0, -0.0, 1.5, -88.0, 88.2, 1e308, -1e308, BIG, math.inf, -math.inf, math.nan]


@pytest.mark.parametrize("names", [
    [LEFT_JOINT, RIGHT_JOINT], [RIGHT_JOINT, LEFT_JOINT], (LEFT_JOINT, RIGHT_JOINT),
    [LEFT_JOINT, LEFT_JOINT], [RIGHT_JOINT, "caster"], [LEFT_JOINT], [],
    [LEFT_JOINT, RIGHT_JOINT, "caster"], ["caster", RIGHT_JOINT, LEFT_JOINT],
    [LEFT_JOINT.encode(), RIGHT_JOINT],
])
@pytest.mark.parametrize("bound", [math.inf, 88.2, 1e308])
def test_wheel_values_is_wheel_pair(names, bound):
    """Every verdict and value as wheel_pair's (its problem worded the same), whatever the
    names, the number of values, their kind of sequence and their size."""
    for pair in itertools.product(NUMBERS, repeat=2):
        for values in (list(pair), tuple(pair), array.array("d", pair), np.array(pair),
                       list(pair) * 2, list(pair[:1]), list(pair) + [0.0]):
            want = wheel_pair(names, values, "effort", bound, "V")
            got = wheel_values(names, values, "effort", bound, "V")
            assert repr(got) == repr(want), (names, values, bound)
            assert got[0] is None or type(got[0][0]) is float


def test_all_finite_is_finite():
    rng = np.random.default_rng(3)
    cases = [(), (1.0,), (math.nan,), (BIG, BIG), (BIG, BIG, -BIG), (math.inf, -math.inf),
             (1e308, 1e308, math.nan), (-BIG, -BIG), (0.0, -math.inf, 1.0)]
    cases += [tuple(rng.choice(NUMBERS, n)) for n in (1, 2, 3, 4, 6) for _ in range(200)]
    for values in cases:
        assert all_finite(*values) == finite(*values), values


def test_robot_of_keeps_one_robot_per_set_of_groups():
    from wmr_control.nodes.parameters import robot_of

    chassis, motor = ChassisParams(mass=80.0), MotorParams()
    settings = SimpleNamespace(chassis=chassis, motor=motor)
    robot = robot_of(settings)
    assert robot == RobotParams(chassis, motor) and robot_of(settings) is robot
    assert robot_of(SimpleNamespace(chassis=chassis, motor=motor)) is robot  # the same groups
    other = robot_of(SimpleNamespace(chassis=ChassisParams(mass=80.0), motor=motor))
    assert other == robot and other is not robot  # equal groups, other objects: built again
    contact = ContactParams(model=1, friction=0.4)
    slipping = robot_of(SimpleNamespace(chassis=chassis, motor=motor, contact=contact))
    assert slipping == RobotParams(chassis, motor, contact) and slipping is not robot
    for k in range(200):  # many settings: the kept robots stay few, each still right
        s = SimpleNamespace(chassis=ChassisParams(mass=10.0 + k), motor=motor)
        assert robot_of(s).chassis.mass == 10.0 + k


def test_node_time_ns_is_the_clock_now(context):
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.time import Time

    from wmr_control.nodes.inputs import arrival_ns, clock_ns, node_time_ns

    wall = rclpy.create_node("wall_clock", context=context)
    simulated = rclpy.create_node("sim_clock", context=context,
                                  parameter_overrides=[Parameter("use_sim_time", value=True)])
    try:
        before = wall.get_clock().now().nanoseconds
        got = node_time_ns(wall)
        assert before <= got <= wall.get_clock().now().nanoseconds
        clock = simulated.get_clock()
        assert node_time_ns(simulated) == clock.now().nanoseconds == 0  # no /clock yet
        clock.set_ros_time_override(Time(seconds=12, nanoseconds=345))
        assert clock_ns(clock) == node_time_ns(simulated) == arrival_ns(simulated) == (
            clock.now().nanoseconds) == 12_000_000_345
    finally:
        wall.destroy_node()
        simulated.destroy_node()


def test_the_monitor_samples_what_the_series_builder_samples(context):
    """bringup's monitor reads each signal with the topic's layout kept and samples it
    itself (harness.numbers_sample on the numbers of a message of the kept layout,
    harness.monitor_sample on the view of any other): the same samples, bit for bit, as
    SeriesBuilder.add_message makes of the message, for the graph's messages and for odd ones
    (the wheels in the other order, missing, repeated or among others, values not finite or
    too many, flags not whole)."""
    from geometry_msgs.msg import Vector3Stamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from wmr_control.analysis.series import SeriesBuilder
    from wmr_control.nodes.harness import Monitor
    from wmr_control.nodes.messages import read_message, stamp_of, wheel_msg

    rng = np.random.default_rng(11)
    robot = RobotParams()
    to_amps = 1.0 / (robot.motor.gear_ratio * robot.motor.torque_constant)
    monitor = Monitor(robot, context=context)
    reference = SeriesBuilder()
    try:
        def numbers(n):
            return [float(v) for v in rng.choice([*rng.normal(0, 10, 8), *NUMBERS[:8]], n)]

        messages: list[tuple[str, type, object]] = []
        for k in range(400):
            stamp = stamp_of(int(rng.integers(0, 10**12)))
            odom = Odometry()
            odom.header.stamp, odom.header.frame_id = stamp, "odom"
            p, q, v = odom.pose.pose.position, odom.pose.pose.orientation, odom.twist.twist
            p.x, p.y, q.z, q.w, v.linear.x, v.linear.y = numbers(6)
            messages += [("odom", Odometry, odom), ("carrot", Odometry, odom)]
            error = Vector3Stamped()
            error.header.stamp = stamp
            error.vector.x, error.vector.y = numbers(2)
            error.vector.z = float(rng.choice([0.0, 1.0, 2.0, 3.0, 2.6, -1.0, 0.49]))
            messages.append(("tracking_error", Vector3Stamped, error))
            names = [[LEFT_JOINT, RIGHT_JOINT], [RIGHT_JOINT, LEFT_JOINT], [LEFT_JOINT],
                     [LEFT_JOINT, LEFT_JOINT], [RIGHT_JOINT, "caster", LEFT_JOINT]][
                0 if k % 3 else int(rng.integers(0, 5))]
            n = len(names) if k % 7 else int(rng.integers(0, 4))
            for topic in ("wheel_speed_ref", "motor_voltage", "joint_states"):
                msg = wheel_msg(stamp)
                msg.name = names
                msg.position, msg.velocity, msg.effort = numbers(n), numbers(n), numbers(
                    len(names))
                messages.append((topic, JointState, msg))
        recorders = {}
        for topic, msg_type, msg in messages:
            data = serialize_message(msg)
            if topic not in recorders:
                recorders[topic] = monitor._recorder_for(topic, msg_type, to_amps)
            recorders[topic](data)
            reference.add_message(topic, read_message(data, msg_type, rclpy_stamp=False),
                                  to_amps)
        assert repr(monitor.builder._samples) == repr(reference._samples)
        assert sum(monitor.builder.count(p) for p in ("pose", "refs", "wheels")) > 800
    finally:
        monitor.destroy_node()
