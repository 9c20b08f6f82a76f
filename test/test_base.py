"""The simulated diff-drive base (issue 13): the limiter and the wheel odometry in the core,
then sim_plant + pid_controller + diff_drive in-process on an isolated domain, driven on
cmd_vel by the test's probe, every check on messages actually received."""

import math

import numpy as np
import pytest
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from ros_helpers import BaseGraph, Collector, let_go
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from wmr_control.base.wheels import wheel_pair
from wmr_control.control.speed_limiter import (
    AngularLimits,
    AxisLimiter,
    LinearLimits,
    TwistLimiter,
    wheel_speeds,
)
from wmr_control.model.odometry import WheelOdometry, relative_drift
from wmr_control.model.plant import Pose, arc_step
from wmr_control.model.robot import ChassisParams
from wmr_control.nodes.messages import DATA_QOS, pose_of, to_ns

R, B = ChassisParams().wheel_radius, ChassisParams().track_width
DT = 0.005
EPS = 1e-9


def limiter(**wheel) -> TwistLimiter:
    return TwistLimiter(LinearLimits(), AngularLimits(), R, B, wheel.get("limit", 8.0))


def check_steps(v: np.ndarray, limits, dt: float, skip: np.ndarray | None = None) -> None:
    """Every step of the velocity sequence ``v`` (starting at rest) within the limits: the
    acceleration (speeding up / slowing down) and the jerk; ``skip``: steps not checked (and
    the jerk of the step after them)."""
    v = np.concatenate(([0.0], v))
    a = np.diff(v) / dt
    jerk = np.diff(np.concatenate(([0.0], a))) / dt
    assert np.all(v <= limits.max_velocity + EPS) and np.all(v >= limits.min_velocity - EPS)
    speeding = np.abs(v[1:]) > np.abs(v[:-1])
    crossing = v[1:] * v[:-1] < 0
    def off(x):  # 0 switches a limit off
        return x if x > 0 else np.inf

    bound = np.where(speeding, off(limits.max_acceleration), off(limits.max_deceleration))
    ok_a = np.abs(a) <= bound * (1 + 1e-9) + EPS
    ok_j = np.abs(jerk) <= off(limits.max_jerk) * (1 + 1e-9) + EPS
    if skip is not None:
        ok_a |= skip
        ok_j |= skip | np.concatenate(([False], skip[:-1]))
        crossing &= ~skip
    assert not crossing.any()  # through zero, never across it in one step
    assert ok_a.all(), np.flatnonzero(~ok_a)[:5]
    assert ok_j.all(), np.flatnonzero(~ok_j)[:5]


# The limiter (core) -------------------------------------------------------------------------

def s_curve_time(dv: float, acc: float, jerk: float) -> float:
    """Time of the jerk-limited change ``dv`` from rest to rest in acceleration."""
    if dv <= acc * acc / jerk:  # triangular acceleration: the peak is never reached
        return 2.0 * math.sqrt(dv / jerk)
    return dv / acc + acc / jerk


@pytest.mark.parametrize(("axis", "target"), [("linear", 0.5), ("angular", 0.5),
                                              ("angular", 2.5), ("linear", -0.7)])
def test_a_step_follows_the_analytic_s_curve(axis, target):
    limits = LinearLimits() if axis == "linear" else AngularLimits()
    lim = AxisLimiter(limits)
    v = np.array([lim.step(target, DT) for _ in range(1000)])
    check_steps(v, limits, DT)
    reached = int(np.argmax(np.abs(v - target) < 1e-12)) * DT + DT
    expected = s_curve_time(abs(target), limits.max_acceleration, limits.max_jerk)
    assert abs(reached - expected) <= 2 * DT  # the discrete ramp: within two steps
    assert np.all(np.abs(v) <= abs(target) + 1e-12)  # no overshoot
    # the middle of a long change is at the acceleration limit
    if abs(target) > limits.max_acceleration ** 2 / limits.max_jerk:
        a = np.diff(v) / DT
        assert np.max(np.abs(a)) == pytest.approx(limits.max_acceleration, rel=1e-9)


def test_every_step_of_random_commands_is_within_the_limits():
    rng = np.random.default_rng(1)
    lim = limiter()
    out = []
    for _ in range(60):  # a new command every 0.05 to 1 s, reversals included
        v, w = rng.uniform(-1.2, 1.2), rng.uniform(-4, 4)
        for _ in range(rng.integers(10, 200)):
            out.append(lim.step(v, w, DT))
    vs = np.array([o.v for o in out])
    ws = np.array([o.omega for o in out])
    clamped = np.array([o.clamped for o in out])
    assert 0 < clamped.sum() < 0.05 * len(out)  # transients between turns only
    check_steps(vs, LinearLimits(), DT, skip=clamped)  # the others: every step
    check_steps(ws, AngularLimits(), DT, skip=clamped)
    wheels = np.array([(o.omega_r, o.omega_l) for o in out])
    assert np.max(np.abs(wheels)) <= 8.0 * (1 + 1e-12)  # the motors' limit on top, always


def test_a_command_from_rest_never_reaches_the_wheel_limit_on_its_way():
    for v, w in ((0.6, 2.0), (-0.8, 3.0), (0.3, -3.0), (0.8, 0.0)):
        lim = limiter()
        out = [lim.step(v, w, DT) for _ in range(600)]
        assert not any(o.clamped for o in out)
        check_steps(np.array([o.v for o in out]), LinearLimits(), DT)
        check_steps(np.array([o.omega for o in out]), AngularLimits(), DT)
        tv, tw, _ = lim.target(v, w)
        assert (out[-1].v, out[-1].omega) == pytest.approx((tv, tw))


def test_separate_acceleration_and_deceleration():
    limits = LinearLimits(max_acceleration=0.5, max_deceleration=2.0, max_jerk=0.0)
    lim = AxisLimiter(limits)
    up = [lim.step(0.5, DT) for _ in range(200)]  # 1 s at 0.5 m/s^2
    assert up[-1] == pytest.approx(0.5)
    assert np.diff(up[:50]) / DT == pytest.approx(np.full(49, 0.5))
    down = [lim.step(-0.2, DT) for _ in range(200)]  # 2 m/s^2 to 0, then 0.5 m/s^2
    k = int(np.argmax(np.array(down) <= 0.0))
    assert k == pytest.approx(0.5 / 2.0 / DT, abs=1)
    assert (down[k + 10] - down[k + 9]) / DT == pytest.approx(-0.5)
    check_steps(np.array(up + down), limits, DT)


def test_the_wheel_limit_keeps_the_curvature():
    lim = limiter()
    v, w, limited = lim.target(2.0, 2.0)  # far beyond both the speed and the wheel limit
    assert limited and v / w == pytest.approx(1.0)
    assert max(map(abs, wheel_speeds(R, B, v, w))) == pytest.approx(8.0)
    for _ in range(2000):
        out = lim.step(2.0, 2.0, DT)
    assert out.v / out.omega == pytest.approx(1.0) and out.limited
    assert max(abs(out.omega_r), abs(out.omega_l)) == pytest.approx(8.0)


def test_inverse_kinematics_inverts_eq_1_2():
    from wmr_control.model.plant import body_velocity
    from wmr_control.model.robot import RobotParams

    omega_r, omega_l = wheel_speeds(R, B, 0.4, -1.3)
    assert body_velocity(RobotParams(), omega_r, omega_l) == pytest.approx((0.4, -1.3))


# Wheel odometry (core) ----------------------------------------------------------------------

def test_wheel_odometry_follows_exact_arcs():
    odo = WheelOdometry(R, B)
    truth = Pose()
    phi_r = phi_l = 0.0
    odo.update(0, phi_r, phi_l)
    for k in range(1, 401):
        w_r, w_l = 3.0 + math.sin(k / 50), 2.0
        v, omega = R * (w_r + w_l) / 2, R * (w_r - w_l) / B
        truth = arc_step(truth, v, omega, DT)
        phi_r, phi_l = phi_r + w_r * DT, phi_l + w_l * DT
        odo.update(round(k * DT * 1e9), phi_r, phi_l)
    assert (odo.pose.x, odo.pose.y, odo.pose.theta) == pytest.approx(
        (truth.x, truth.y, truth.theta), abs=1e-12)
    assert odo.v == pytest.approx(v) and odo.omega == pytest.approx(omega)


def test_wheel_odometry_ignores_an_encoder_jump():
    odo = WheelOdometry(R, B)
    odo.update(0, 100.0, 100.0)
    assert not odo.update(5_000_000, 0.0, 0.0)  # 100 rad in 5 ms: re-anchored
    assert odo.pose == Pose() and odo.resets == 1


def test_relative_drift_aligns_the_start():
    truth = np.array([[1.0, 2.0, math.pi / 2], [1.0, 3.0, math.pi / 2]])
    odom = np.array([[0.0, 0.0, 0.0], [1.1, 0.0, 0.0]])  # 10 % too far
    d = relative_drift(truth, odom)
    assert d["wheel_odom_drift_m"] == pytest.approx(0.1)
    assert d["wheel_odom_drift_per_m"] == pytest.approx(0.1)


# The base in a graph ------------------------------------------------------------------------

class Driver:
    """Publishes a command on cmd_vel every ``period`` of the probe's clock (like teleop at
    10 Hz), stamped now; ``command = None`` stops publishing."""

    def __init__(self, graph, stamped=True, period=0.1, frame=""):
        self.graph, self.stamped, self.frame = graph, stamped, frame
        node = graph.watcher
        self.pub = node.create_publisher(TwistStamped if stamped else Twist, "cmd_vel", DATA_QOS)
        self.command = None
        self.timer = node.create_timer(period, self.send)

    def send(self):
        if self.command is None:
            return
        v, w = self.command
        twist = Twist()
        twist.linear.x, twist.angular.z = float(v), float(w)
        if not self.stamped:
            self.pub.publish(twist)
            return
        msg = TwistStamped(twist=twist)
        msg.header.stamp = self.graph.watcher.get_clock().now().to_msg()
        msg.header.frame_id = self.frame
        self.pub.publish(msg)


def fit_circle(xy: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle (Kasa): centre and radius."""
    x, y = xy[:, 0], xy[:, 1]
    a = np.column_stack((x, y, np.ones_like(x)))
    c = np.linalg.lstsq(a, x * x + y * y, rcond=None)[0]
    cx, cy = c[0] / 2, c[1] / 2
    return cx, cy, math.sqrt(c[2] + cx * cx + cy * cy)


@pytest.fixture
def base(context):
    g = BaseGraph(context)
    yield g
    g.close()


@pytest.fixture
def lockstep_base(context):
    g = BaseGraph(context, lockstep=True, plant_params=[Parameter("slip.wheel_std", value=0.0)])
    yield g
    g.close()


def test_a_constant_command_drives_a_circle_of_radius_v_over_omega(lockstep_base):
    got = run_lockstep(lockstep_base, (0.3, 1.0), 4.0, collect=("odom",))  # R = 0.3 m
    odoms = unique_by_stamp(got["odom"].messages)
    # after 1.5 s of simulated time (the limits reach v and omega in 0.7 s)
    settled = [m for m in odoms if to_ns(m.header.stamp) > 1.5e9]
    assert len(settled) > 200 * 2.0
    xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in settled])
    _, _, radius = fit_circle(xy)
    assert radius == pytest.approx(0.3, rel=0.02)
    twist = np.array([(m.twist.twist.linear.x, m.twist.twist.angular.z) for m in settled])
    assert np.median(twist[:, 0]) / np.median(twist[:, 1]) == pytest.approx(0.3, rel=0.02)


def test_unstamped_mode_drives_and_the_timeout_brings_the_robot_to_rest(context):
    """In lockstep: the teleop's period, diff_drive's 0.5 s timeout and the ramp down are all
    judged on the graph's simulated clock, so the machine's load changes nothing."""
    g = BaseGraph(context, lockstep=True, plant_params=[Parameter("slip.wheel_std", value=0.0)],
                  drive_params=[Parameter("use_stamped_cmd_vel", value=False)])
    try:
        odoms = Collector(g.watcher, Odometry, "odom", DATA_QOS)
        drive = Driver(g, stamped=False, period=0.05)
        ticks = []
        g.watcher.create_subscription(Clock, "/clock", ticks.append, DATA_QOS)
        assert g.spin(until=lambda: ticks, timeout=5)
        drive.command = (0.4, 0.0)
        assert g.spin(until=lambda: g.plant.sim_time >= 2.0, timeout=30)
        drive.command = None  # the teleop stops sending
        stopped_ns = to_ns(g.watcher.get_clock().now().to_msg())
        # 0.5 s timeout, then 0.4 m/s down at 1 m/s^2 (jerk 5 m/s^3): at rest in about 1.1 s
        assert g.spin(until=lambda: g.plant.sim_time >= 4.5, timeout=30)
        after = [m for m in unique_by_stamp(odoms.messages)
                 if to_ns(m.header.stamp) >= stopped_ns]
        v = np.array([m.twist.twist.linear.x for m in after])
        t = (np.array([to_ns(m.header.stamp) for m in after]) - stopped_ns) * 1e-9
        assert v[0] > 0.39 and t[-1] > 2.0  # driving at the stop; two seconds seen after it
        assert np.all(v[t < 0.4] > 0.39)  # still driving within the timeout
        assert np.max(np.abs(v[t > 1.5])) < 1e-3  # at rest
        assert np.all(np.diff(v[(t > 0.6) & (t < 1.5)]) <= 1e-9)  # slowing down all the way
        assert g.drive.timeout_count > 0
    finally:
        g.close()


def run_lockstep(graph, command, seconds, collect=("wheel_speed_ref",)):
    """Drive the lockstep base with ``command`` for ``seconds`` of simulated time."""
    got = {t: Collector(graph.watcher, {"wheel_speed_ref": JointState, "odom": Odometry,
                                        "wheel_odom": Odometry}[t], t, DATA_QOS)
           for t in collect}
    drive = Driver(graph, period=0.05)
    ticks = []
    graph.watcher.create_subscription(Clock, "/clock", ticks.append, DATA_QOS)
    assert graph.spin(until=lambda: ticks, timeout=5)
    drive.command = command
    assert graph.spin(until=lambda: graph.plant.sim_time >= seconds, timeout=30)
    return got


def unique_by_stamp(messages):
    out = {}
    for m in messages:
        out.setdefault(to_ns(m.header.stamp), m)
    return [out[k] for k in sorted(out)]


def test_a_step_command_respects_the_limits_on_every_step(lockstep_base):
    got = run_lockstep(lockstep_base, (0.6, 2.0), 2.0)
    refs = unique_by_stamp(got["wheel_speed_ref"].messages)
    stamps = np.array([to_ns(m.header.stamp) for m in refs])
    assert np.all(np.diff(stamps) == 5_000_000)  # every step answered, 5 ms apart
    wheels = np.array([wheel_pair(m.name, m.velocity, "velocity")[0] for m in refs])
    v = R * (wheels[:, 0] + wheels[:, 1]) / 2  # eq. 1-2 from the references received
    w = R * (wheels[:, 0] - wheels[:, 1]) / B
    first = int(np.argmax(np.abs(v) > 0))
    v, w = v[first:], w[first:]
    check_steps(v, LinearLimits(), DT)
    check_steps(w, AngularLimits(), DT)
    scale = 8.0 / ((0.6 + B / 2 * 2.0) / R)  # the wheel limit, curvature kept
    assert (v[-1], w[-1]) == pytest.approx((0.6 * scale, 2.0 * scale))  # reached
    a = np.diff(v) / DT
    assert np.max(a) == pytest.approx(1.0, rel=1e-6)  # at the limit on the way


def test_wheel_odometry_equals_the_truth_on_a_straight_run(lockstep_base):
    got = run_lockstep(lockstep_base, (0.5, 0.0), 2.0, collect=("odom", "wheel_odom"))
    truth = {to_ns(m.header.stamp): pose_of(m) for m in got["odom"].messages}
    wheel = {to_ns(m.header.stamp): pose_of(m) for m in got["wheel_odom"].messages}
    common = sorted(set(truth) & set(wheel))
    assert len(common) > 300
    assert truth[common[-1]].x > 0.5
    for k in common:
        assert (wheel[k].x, wheel[k].y, wheel[k].theta) == pytest.approx(
            (truth[k].x, truth[k].y, truth[k].theta), abs=1e-9)
    cov = got["wheel_odom"].messages[-1].pose.covariance
    assert cov[0] == pytest.approx(1e-4 * truth[common[-1]].x, rel=1e-6)  # grows with distance


def test_wheel_odometry_drifts_once_the_wheels_slip(context):
    g = BaseGraph(context, lockstep=True,
                  plant_params=[Parameter("slip.wheel_std", value=2e-3),
                                Parameter("slip.seed", value=3.0)])
    try:
        got = run_lockstep(g, (0.5, 0.0), 2.0, collect=("odom", "wheel_odom"))
    finally:
        g.close()
    truth = {to_ns(m.header.stamp): pose_of(m) for m in got["odom"].messages}
    wheel = {to_ns(m.header.stamp): pose_of(m) for m in got["wheel_odom"].messages}
    common = sorted(set(truth) & set(wheel))
    drift = relative_drift(np.array([[truth[k].x, truth[k].y, truth[k].theta] for k in common]),
                           np.array([[wheel[k].x, wheel[k].y, wheel[k].theta] for k in common]))
    assert drift["wheel_odom_drift_m"] > 1e-3  # 400 samples of 2 mrad: millimetres


def test_wmr_bringup_base_is_driven_on_cmd_vel(context, tmp_path, processes):
    """`wmr bringup --base` in its own process, driven by this test's TwistStamped (no
    frame, as `ros2 topic pub` sends it) at 10 Hz: it drives, and its wheel odometry agrees
    with the truth."""
    import json

    import rclpy
    from rclpy.experimental import EventsExecutor

    out = tmp_path / "base.json"
    proc = processes.start("wmr", "bringup", "--base", "--duration", "8", "--json", str(out))
    node = rclpy.create_node("teleop", context=context)
    pub = node.create_publisher(TwistStamped, "cmd_vel", DATA_QOS)

    def send():
        msg = TwistStamped()
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.twist.linear.x, msg.twist.angular.z = 0.4, 0.5
        pub.publish(msg)

    node.create_timer(0.1, send)
    ex = EventsExecutor(context=context)
    ex.add_node(node)
    try:
        from ros_helpers import spin_until

        assert spin_until(ex, lambda: proc.poll() is not None, timeout=60)
        stdout, stderr = proc.communicate(timeout=10)
    finally:
        proc.kill()
        let_go(ex, node)
    assert proc.returncode == 0, stderr
    assert "drive it with geometry_msgs/TwistStamped" in stderr
    metrics = json.loads(out.read_text())["metrics"]
    # driven: 0.4 m/s once this probe is discovered (seconds on a loaded machine, of the 8 s)
    assert metrics["distance_m"] > 0.1
    assert metrics["wheel_odom_drift_max_m"] < 1e-6
    assert metrics["final_theta_rad"] != 0.0


def test_wmr_analyze_reports_the_wheel_odometry_drift_of_a_recorded_base_run(context, tmp_path):
    import json

    from wmr_control.cli.main import main as cli_main
    from wmr_control.nodes.record import Recorder

    g = BaseGraph(context, plant_params=[Parameter("slip.wheel_std", value=2e-3)])
    bag = tmp_path / "base_bag"
    try:
        rec = Recorder(str(bag), ["odom", "wheel_odom"], context=context)
        g.ex.add_node(rec)
        odoms = Collector(g.watcher, Odometry, "wheel_odom", DATA_QOS)
        Driver(g).command = (0.5, 0.0)
        assert g.spin(until=lambda: len(rec._subscriptions_by_topic) == 2, timeout=10)
        n = len(odoms.messages)
        # 2 s at 0.5 m/s after the acceleration ramp: about 0.75 m (1.5 s gave 0.498 m)
        assert g.spin(until=lambda: len(odoms.messages) > n + 400, timeout=10)
        rec.close()
        g.ex.remove_node(rec)
        rec.destroy_node()
    finally:
        g.close()
    out = tmp_path / "drift.json"
    assert cli_main(["analyze", str(bag), "--json", str(out)]) == 0
    metrics = json.loads(out.read_text())["metrics"]
    assert metrics["wheel_odom_samples"] > 250
    assert metrics["distance_m"] > 0.5
    assert 1e-4 < metrics["wheel_odom_drift_m"] < 0.5  # the slip shows, finitely


def test_refused_commands_move_nothing_and_a_dead_base_gets_0_v(base):
    refs = Collector(base.watcher, JointState, "wheel_speed_ref", DATA_QOS)
    volts = Collector(base.watcher, JointState, "motor_voltage", DATA_QOS)
    pub = base.watcher.create_publisher(TwistStamped, "cmd_vel", DATA_QOS)
    assert base.spin(until=lambda: pub.get_subscription_count() >= 1 and refs.messages)
    now = base.watcher.get_clock().now().nanoseconds

    def command(frame="base_link", v=0.5, age=0.0):
        msg = TwistStamped()
        msg.header.frame_id = frame
        t = now - round(age * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = t // 10**9, t % 10**9
        msg.twist.linear.x = v
        return msg

    for bad in (command(frame="map"), command(v=math.nan), command(age=2.0)):
        pub.publish(bad)
    assert base.spin(until=lambda: sum(base.drive.guard.dropped.values()) == 3, timeout=3)
    assert base.drive.guard.dropped == {"cmd_vel": 3}
    base.spin(0.2)
    assert all(wheel_pair(m.name, m.velocity, "v")[0] == (0.0, 0.0) for m in refs.messages)
    pub.publish(command())  # a good one moves the base
    assert base.spin(until=lambda: wheel_pair(refs.messages[-1].name, refs.messages[-1].velocity,
                                              "v")[0][0] > 0.0, timeout=3)
    base.ex.remove_node(base.drive)  # diff_drive dies: the PID's watchdog puts 0 V on
    base.drive.destroy_node()
    n = len(volts.messages)
    assert base.spin(until=lambda: len(volts.messages) > n and wheel_pair(
        volts.messages[-1].name, volts.messages[-1].effort, "e")[0] == (0.0, 0.0), timeout=3)
    base.drive = None  # gone


def test_limits_are_validated_as_ros_parameters(context):
    from wmr_control.nodes.diff_drive import DiffDrive

    node = DiffDrive(context=context)
    try:
        result = node.set_parameters([Parameter("linear.x.min_velocity", value=0.5)])[0]
        assert not result.successful and "out of range" in result.reason
        assert node.set_parameters([Parameter("angular.z.max_jerk", value=10)])[0].successful
        assert node.limiter.angular.limits.max_jerk == 10.0  # applied from the next step
    finally:
        node.destroy_node()
