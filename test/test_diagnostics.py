"""Health the ROS way (issue 13): /diagnostics from every node, levels that change when a
watchdog fires, sim_plant's and carrot's ~/reset, the carrot's goal_reached. In-process nodes
on an isolated domain; every check on messages actually received."""

import math

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from ros_helpers import Collector, Graph, let_go, spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from wmr_control.base.wheels import wheel_pair
from wmr_control.graph.health import ERROR, OK, WARN, Problem, RateMeter, rate_problem, summary
from wmr_control.nodes.carrot import Carrot
from wmr_control.nodes.messages import DATA_QOS, LATCHED_QOS, pose_of, wheel_msg
from wmr_control.nodes.sim_plant import SimPlant

OK_B, WARN_B, ERROR_B = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


# The core -----------------------------------------------------------------------------------

def test_summary_takes_the_worst_level_and_its_messages():
    assert summary([None, None]) == (OK, "OK")
    assert summary([Problem(WARN, "slow"), None, Problem(ERROR, "no odom"),
                    Problem(ERROR, "no carrot")]) == (ERROR, "no odom; no carrot")


def test_rate_meter_and_the_90_percent_rule():
    meter = RateMeter(200.0)
    assert meter.sample(0) is None  # nothing to compare with yet
    meter.count += 170
    assert meter.sample(1_000_000_000) == pytest.approx(170.0)
    assert meter.sample(1_000_000_000) is None  # no time passed (simulated time stood still)
    assert rate_problem("odom", 170.0, 200.0).level == WARN
    assert rate_problem("odom", 181.0, 200.0) is None


# Nodes --------------------------------------------------------------------------------------

class Diagnostics:
    """The latest status of each name on /diagnostics."""

    def __init__(self, node):
        self.latest = {}
        self.history = []
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 10)

    def _on(self, msg):
        for s in msg.status:
            self.latest[s.name] = s
            self.history.append(s)

    def values(self, name):
        return {kv.key: kv.value for kv in self.latest[name].values}


TRACKING = ("sim_plant: simulation", "carrot: path", "fbl_controller: tracking",
            "pid_controller: wheel speed control")


@pytest.fixture
def graph(context):
    g = Graph(context, trajectory="line")
    yield g
    g.close()


@pytest.mark.realtime
def test_every_node_reports_ok_then_errors_when_its_watchdog_fires(graph):
    diag = Diagnostics(graph.watcher)

    def all_ok():
        return all(n in diag.latest and diag.latest[n].level == OK_B
                   and diag.values(n)[next(k for k in diag.values(n) if "achieved" in k)]
                   != "n/a" for n in TRACKING)

    assert graph.spin(until=all_ok, timeout=6), {
        n: (s.level, s.message) for n, s in diag.latest.items()}
    for name in TRACKING:
        status = diag.latest[name]
        assert status.hardware_id == "wmr_control"
        values = diag.values(name)
        achieved = float(next(v for k, v in values.items() if "achieved" in k))
        configured = float(next(v for k, v in values.items() if "configured" in k))
        assert achieved == pytest.approx(configured, rel=0.1)
        assert all(isinstance(v, str) for v in values.values())
    assert diag.values("pid_controller: wheel speed control")["watchdog active (0 V)"] == "False"
    graph.frozen.set()  # sim_plant stops: odom and joint_states go stale
    n = len(diag.history)

    def fired():
        return all(diag.latest[k].level == ERROR_B and diag.history.index(diag.latest[k]) >= n
                   for k in ("fbl_controller: tracking", "pid_controller: wheel speed control"))

    assert graph.spin(until=fired, timeout=4)
    assert "odom is stale" in diag.latest["fbl_controller: tracking"].message
    assert "joint_states is stale" in diag.latest["pid_controller: wheel speed control"].message
    assert diag.values("pid_controller: wheel speed control")["watchdog active (0 V)"] == "True"
    graph.frozen.clear()
    assert graph.spin(until=lambda: all(diag.latest[k].level == OK_B for k in TRACKING[2:]),
                      timeout=4)


def test_the_pid_reports_its_watchdog_on_simulated_time(context):
    """The levels of pid_controller's status, judged on the clock the test steps: OK while
    wheel_speed_ref and joint_states flow at the configured 200 Hz, ERROR with both named
    stale and the motors at 0 V once they stop (the clock going on), OK again once they
    return. No wall-clock timing decides anything here."""
    from rosgraph_msgs.msg import Clock
    from test_faults import pid_rig

    from wmr_control.nodes.messages import stamp_of

    pid, feeder, ex, volts, ref_pub, js_pub = pid_rig(context, use_sim_time=True)
    diag = Diagnostics(feeder)
    clock_pub = feeder.create_publisher(Clock, "/clock", 10)
    name = "pid_controller: wheel speed control"
    t_ns = 10_000_000_000

    def run(seconds: float, fed: bool) -> None:
        nonlocal t_ns
        for _ in range(round(seconds / 0.005)):
            t_ns += 5_000_000
            clock_pub.publish(Clock(clock=stamp_of(t_ns)))
            assert spin_until(ex, lambda now=t_ns: pid.get_clock().now().nanoseconds == now)
            if fed:
                js_pub.publish(wheel_msg(stamp_of(t_ns), velocity=(0.0, 0.0)))
                ref_pub.publish(wheel_msg(stamp_of(t_ns), velocity=(3.0, 3.0)))
        if fed:  # the stream is answered
            assert spin_until(ex, lambda: volts and volts[-1].effort[0] > 0)

    def reported_since(start: int) -> DiagnosticStatus:
        assert spin_until(ex, lambda: diag.history[start:] and any(
            s.name == name for s in diag.history[start:]))
        return diag.latest[name]

    try:
        run(2.5, fed=True)  # two reports of a healthy stream (diagnostics every 1 s)
        status = reported_since(0)
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == OK_B, status.message
        assert values["watchdog active (0 V)"] == "False"
        n = len(diag.history)
        run(2.0, fed=False)  # inputs stop; the 0.5 s timeout passes on the clock (the
        # latest report, a second after the stop or more, judges inputs a second old)
        status = reported_since(n)
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == ERROR_B
        assert "wheel_speed_ref is stale" in status.message
        assert "joint_states is stale" in status.message
        assert values["watchdog active (0 V)"] == "True"
        assert volts[-1].effort[0] == volts[-1].effort[1] == 0.0
        n = len(diag.history)
        run(3.0, fed=True)  # they return: OK again by itself (the latest report's rate
        # window, a second long, lies wholly after the return)
        status = reported_since(n)
        assert status.level == OK_B, status.message
    finally:
        pid.destroy_node()
        feeder.destroy_node()


def test_markers_and_diff_drive_report_too(context):
    from wmr_control.nodes.diff_drive import DiffDrive
    from wmr_control.nodes.markers import Markers

    nodes = [Markers(context=context), DiffDrive(context=context)]
    probe = rclpy.create_node("probe", context=context)
    diag = Diagnostics(probe)
    ex = EventsExecutor(context=context)
    for n in (*nodes, probe):
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: {"markers: markers", "diff_drive: base"} <= set(
            diag.latest), timeout=4)
        assert diag.latest["markers: markers"].level == WARN_B  # no odom: nothing to show
        assert diag.latest["diff_drive: base"].level == ERROR_B  # no joint_states
        assert "no joint_states" in diag.latest["diff_drive: base"].message
    finally:
        let_go(ex, *nodes, probe)


def call(ex, node, service, timeout=5.0):
    client = node.create_client(Trigger, service)
    assert spin_until(ex, client.service_is_ready, timeout)
    future = client.call_async(Trigger.Request())
    assert spin_until(ex, future.done, timeout)
    return future.result()


def test_sim_plant_reset_puts_the_robot_back_at_rest(context):
    plant = SimPlant(context=context, parameter_overrides=[
        Parameter("initial.x", value=1.0), Parameter("initial.theta", value=0.5),
        Parameter("input_timeout", value=5.0)])
    probe = rclpy.create_node("probe", context=context)
    odoms = Collector(probe, Odometry, "odom", DATA_QOS)
    joints = Collector(probe, JointState, "joint_states", DATA_QOS)
    volts = probe.create_publisher(JointState, "motor_voltage", DATA_QOS)
    ex = EventsExecutor(context=context)
    for n in (plant, probe):
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: plant.count_subscribers("motor_voltage") >= 1)
        volts.publish(wheel_msg(probe.get_clock().now().to_msg(), effort=(24.0, 12.0)))
        assert spin_until(ex, lambda: odoms.messages and math.hypot(
            odoms.messages[-1].pose.pose.position.x - 1.0,
            odoms.messages[-1].pose.pose.position.y) > 0.05, timeout=5)
        result = call(ex, probe, "/sim_plant/reset")
        assert result.success and "robot at (1, 0) m, 0.5 rad" in result.message
        n = len(odoms.messages)
        assert spin_until(ex, lambda: len(odoms.messages) > n + 20)
        for m in odoms.messages[n + 1:]:
            p = pose_of(m)
            assert (p.x, p.y, p.theta) == pytest.approx((1.0, 0.0, 0.5), abs=1e-12)
            assert m.twist.twist.linear.x == 0.0 and m.twist.twist.angular.z == 0.0
        velocity, _ = wheel_pair(joints.messages[-1].name, joints.messages[-1].velocity, "v")
        effort, _ = wheel_pair(joints.messages[-1].name, joints.messages[-1].effort, "e")
        assert velocity == (0.0, 0.0) and effort == (0.0, 0.0)  # no current, no torque
    finally:
        let_go(ex, plant, probe)


def test_carrot_reset_restarts_its_path(context):
    carrot = Carrot(context=context, parameter_overrides=[Parameter("trajectory", value="line")])
    probe = rclpy.create_node("probe", context=context)
    carrots = Collector(probe, Odometry, "carrot", DATA_QOS)
    ex = EventsExecutor(context=context)
    for n in (carrot, probe):
        ex.add_node(n)
    try:
        # a robot at the path's start starts the path (no waiting for a plant)
        odom = probe.create_publisher(Odometry, "odom", DATA_QOS)
        assert spin_until(ex, lambda: odom.get_subscription_count() >= 1)
        robot = Odometry()
        robot.header.frame_id = "odom"
        robot.pose.pose.orientation.w = 1.0
        odom.publish(robot)
        assert spin_until(ex, lambda: carrots.messages
                          and carrots.messages[-1].pose.pose.position.x > 0.3, timeout=5)
        assert call(ex, probe, "/carrot/reset").success
        n = len(carrots.messages)
        assert spin_until(ex, lambda: len(carrots.messages) > n + 2)
        # the line starts again: lead (5 cm) ahead of its start, at rest
        restarted = carrots.messages[n + 1]
        assert restarted.pose.pose.position.x == pytest.approx(0.05, abs=0.005)
        assert restarted.twist.twist.linear.x < 0.05
        assert carrot.progress() < 0.01
    finally:
        let_go(ex, carrot, probe)


def test_goal_reached_once_the_robot_stops_at_the_end_of_a_plan(graph):
    reached = Collector(graph.watcher, Bool, "goal_reached", LATCHED_QOS)
    diag = Diagnostics(graph.watcher)
    assert graph.spin(until=lambda: reached.messages, timeout=5)
    assert reached.messages[-1].data is False
    plan = PathMsg()
    plan.header.frame_id = "odom"
    for x in (0.0, 0.15, 0.3):
        pose = PoseStamped()
        pose.header.frame_id = "odom"
        pose.pose.position.x = x
        pose.pose.orientation.w = 1.0
        plan.poses.append(pose)
    graph.watcher.create_publisher(PathMsg, "plan", DATA_QOS).publish(plan)
    assert graph.spin(until=lambda: reached.messages[-1].data, timeout=8)
    robot = graph.plant.plant.state.pose
    assert math.hypot(robot.x - 0.3, robot.y) <= 0.1
    assert graph.spin(until=lambda: "carrot: path" in diag.latest and diag.values(
        "carrot: path")["goal reached"] == "True", timeout=3)
    assert float(diag.values("carrot: path")["progress"]) == 1.0
