"""The ROS graph, in-process on an isolated domain (conftest), with plain pytest."""

import os
import re
import signal
import subprocess
import threading
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_helpers import Collector, spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from wmr_control.base.spec import ParameterError
from wmr_control.base.wheels import WheelPair, wheel_pair
from wmr_control.control.fbl import FblParams, fbl_law
from wmr_control.model.plant import Pose
from wmr_control.nodes.carrot import Carrot
from wmr_control.nodes.fbl_controller import FblController
from wmr_control.nodes.harness import run_bringup
from wmr_control.nodes.messages import (
    LATCHED_QOS,
    WHEEL_JOINTS,
    carrot_msg,
    stamp_of,
    to_ns,
    wheel_msg,
    yaw_quaternion,
)
from wmr_control.nodes.pid_controller import PidController
from wmr_control.nodes.sim_plant import SimPlant
from wmr_control.paths.reference import CarrotPoint, make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop

# The whole loop -----------------------------------------------------------------------------

def test_lockstep_graph_matches_the_batch_simulation():
    keys = {"fbl.k_l": -30.0, "pid.kp": 10.0, "lemniscate.size": 2.0}
    ros = run_bringup("lemniscate", 8.0, keys, lockstep=True).series
    batch = run_closed_loop(make_path("lemniscate", {"lemniscate.size": 2.0}),
                            loop_config(keys), 8.0).series
    assert len(ros["t"]) == len(batch["t"]) == 1601
    for column in ("t", "x", "y", "theta", "x_ref", "e_l", "omega_r_ref", "omega_l", "u_r",
                   "u_l", "i_l"):
        assert ros[column] == pytest.approx(batch[column], abs=1e-8), column  # the README's
    late = ros["t"] > 1.0
    assert np.max(np.abs(ros["e_l"][late])) < 0.01  # and it tracks


def test_two_lockstep_runs_are_identical():
    a = run_bringup("mixed", 3.0, lockstep=True).series
    b = run_bringup("mixed", 3.0, lockstep=True).series
    assert all(np.array_equal(a[k], b[k]) for k in a)


@pytest.mark.realtime
def test_wall_clock_graph_keeps_time(context):
    """On the wall clock the graph answers in real time: samples 5 ms apart by their stamps,
    more than 100 a second, states finite and voltages within the supply. Its tracking is not
    asserted: it holds while the graph answers each sample within its 5 ms period (the paper's
    gains have a delay margin of one period, test_convergence), which a loaded machine does
    not promise; bench/wall_clock.py measures how often it holds (docs/tests.md)."""
    result = run_bringup("circle", 3.0, lockstep=False)
    s = result.series
    assert len(s["t"]) > 300  # ~200 Hz for 3 s, minus start-up
    steps = np.diff(s["t"]) / 0.005
    assert np.allclose(steps, np.round(steps), atol=1e-3) and np.all(steps >= 1 - 1e-3)
    assert all(np.all(np.isfinite(v)) for v in s.values())
    supply = loop_config({}).robot.motor.supply_voltage
    assert np.max(np.abs(np.r_[s["u_r"], s["u_l"]])) <= supply


# Parameters through the real services -------------------------------------------------------

FED_CARROT = CarrotPoint(0, 0.055, 0.0, 0.2, 0.0)  # 5.5 cm ahead: e_l = 5 mm, no limiting
# (the catch-up, 40 * 5 mm = 0.2 m/s, stays within half the headroom the carrot leaves)


def expected_sum(**gains):
    out = fbl_law(FblParams(**gains), 0.1, 0.5, Pose(), FED_CARROT)
    assert not out.limited
    return out.omega_r_ref + out.omega_l_ref


def fbl_fixture(context):
    fbl = FblController(context=context)
    feeder = rclpy.create_node("feeder", context=context)
    odom_pub = feeder.create_publisher(Odometry, "odom", 10)
    carrot_pub = feeder.create_publisher(Odometry, "carrot", 10)
    refs = Collector(feeder, JointState, "wheel_speed_ref")
    errors = Collector(feeder, Vector3Stamped, "tracking_error")
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(fbl)
    ex.add_node(feeder)

    clock = {"ns": feeder.get_clock().now().nanoseconds}

    def feed():
        """One carrot, then one odom sample 10 ms after the previous one (it triggers eq. 13)."""
        clock["ns"] = max(clock["ns"] + 10_000_000, feeder.get_clock().now().nanoseconds)
        stamp = stamp_of(clock["ns"])
        carrot_pub.publish(carrot_msg(stamp, "odom", FED_CARROT))
        spin_until(ex, lambda: fbl.carrot is not None
                   and abs(fbl.carrot.t - clock["ns"] * 1e-9) < 1e-6, timeout=2.0)
        odom = Odometry()
        odom.header.stamp = stamp
        odom.header.frame_id = "odom"
        odom.pose.pose.orientation = yaw_quaternion(0.0)
        odom_pub.publish(odom)

    return fbl, feeder, ex, feed, refs, errors


def test_set_parameters_service_changes_k_l_and_rejects_a_positive_one(context):
    fbl, feeder, ex, feed, refs, _ = fbl_fixture(context)
    try:
        def latest_sum():
            refs.messages.clear()
            feed()
            assert spin_until(ex, lambda: len(refs.messages) == 1)
            return sum(refs.messages[-1].velocity)

        assert latest_sum() == pytest.approx(expected_sum(k_l=-40.0))
        client = AsyncParameterClient(feeder, "fbl_controller")
        assert client.wait_for_services(timeout_sec=5.0)
        future = client.set_parameters([Parameter("k_l", value=-10.0)])
        assert spin_until(ex, future.done)
        assert future.result().results[0].successful
        assert latest_sum() == pytest.approx(expected_sum(k_l=-10.0))  # from the next sample on

        future = client.set_parameters([Parameter("k_l", value=5.0)])
        assert spin_until(ex, future.done)
        result = future.result().results[0]
        assert not result.successful and "k_l" in result.reason and "< 0" in result.reason
        assert fbl.get_parameter("k_l").value == -10.0
        assert fbl.params.settings.fbl.k_l == -10.0

        # an integer from the command line is fine; a string is refused with its reason
        future = client.set_parameters([Parameter("k_theta", value=-20)])
        assert spin_until(ex, future.done) and future.result().results[0].successful
        future = client.set_parameters([Parameter("rho", value="wide")])
        assert spin_until(ex, future.done)
        assert "expected a number" in future.result().results[0].reason
    finally:
        fbl.destroy_node()
        feeder.destroy_node()


def test_atomic_update_with_one_bad_value_changes_nothing(context):
    fbl, feeder, ex, *_ = fbl_fixture(context)
    try:
        client = AsyncParameterClient(feeder, "fbl_controller")
        assert client.wait_for_services(timeout_sec=5.0)
        future = client.set_parameters_atomically([Parameter("k_l", value=-12.0),
                                                   Parameter("rate", value=10.0)])
        assert spin_until(ex, future.done)
        assert not future.result().result.successful
        assert "rate" in future.result().result.reason
        assert fbl.get_parameter("k_l").value == -40.0
        assert fbl.params.settings.fbl.k_l == -40.0
    finally:
        fbl.destroy_node()
        feeder.destroy_node()


def test_bad_initial_value_stops_the_node_with_a_clear_message(context):
    with pytest.raises(ParameterError, match="k_theta"):
        FblController(context=context, parameter_overrides=[Parameter("k_theta", value=60.0)])
    with pytest.raises(ParameterError, match="chassis.mass"):
        SimPlant(context=context, parameter_overrides=[Parameter("chassis.mass", value=-1.0)])
    with pytest.raises(ParameterError, match="trajectory"):
        Carrot(context=context, parameter_overrides=[Parameter("trajectory", value="spiral")])
    with pytest.raises(ParameterError, match="publish_rate"):
        SimPlant(context=context, parameter_overrides=[Parameter("publish_rate", value=300.0)])


def test_every_parameter_has_a_description(context):
    nodes = [SimPlant(context=context), Carrot(context=context),
             FblController(context=context), PidController(context=context)]
    try:
        for node in nodes:
            names = [n for n in node.list_parameters([], 10).names if n != "use_sim_time"]
            assert len(names) > 3
            for d in node.describe_parameters(names):
                assert d.description, (node.get_name(), d.name)
    finally:
        for node in nodes:
            node.destroy_node()


# Messages -----------------------------------------------------------------------------------

def test_sim_plant_messages_follow_rep_103_105(context):
    plant = SimPlant(context=context, parameter_overrides=[Parameter("publish_rate", value=50.0)])
    listener = rclpy.create_node("listener", context=context)
    odom = Collector(listener, Odometry, "odom")
    joints = Collector(listener, JointState, "joint_states")
    pub = listener.create_publisher(JointState, "motor_voltage", 10)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(plant)
    ex.add_node(listener)
    try:
        assert spin_until(ex, lambda: len(odom.messages) > 2)

        def turning() -> bool:  # a fresh command on every check until the robot turns
            pub.publish(wheel_msg(listener.get_clock().now().to_msg(), effort=(30.0, 10.0)))
            return odom.messages[-1].twist.twist.angular.z > 0.1

        assert spin_until(ex, turning)
        o, j = odom.messages[-1], joints.messages[-1]
        assert (o.header.frame_id, o.child_frame_id) == ("odom", "base_link")
        assert o.twist.twist.linear.x > 0 and o.pose.covariance[0] > 0
        assert list(j.name) == list(WHEEL_JOINTS)
        speeds = WheelPair.from_joint_order(j.velocity)
        assert speeds == wheel_pair(j.name, j.velocity, "velocity")[0]
        assert speeds.right > speeds.left > 0 and len(j.position) == len(j.effort) == 2
    finally:
        plant.destroy_node()
        listener.destroy_node()


def test_pid_shutdown_sends_zero_volts(context):
    pid = PidController(context=context)
    listener = rclpy.create_node("listener", context=context)
    volts = Collector(listener, JointState, "motor_voltage")
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(pid)
    ex.add_node(listener)
    try:
        assert spin_until(ex, lambda: pid.voltage_pub.get_subscription_count() > 0)
        pid.shutdown()
        assert spin_until(ex, lambda: len(volts.messages) > 0)
        assert list(volts.messages[-1].effort) == [0.0, 0.0]
    finally:
        pid.destroy_node()
        listener.destroy_node()


def test_namespaced_graphs_do_not_cross_talk():
    """Two robots in one domain at the same time, each graph in its namespace (its /clock
    too), in lockstep: each runs exactly as the batch simulation of its own path, so neither
    took a message of the other (a carrot, odom or tick of the other robot would show)."""
    runs = {"robot1": "line", "robot2": "circle"}
    results: dict = {}

    def run(ns):
        results[ns] = run_bringup(runs[ns], 2.0, lockstep=True, namespace=ns).series

    threads = [threading.Thread(target=run, args=(ns,)) for ns in runs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not any(t.is_alive() for t in threads) and set(results) == set(runs)
    for ns, trajectory in runs.items():
        batch = run_closed_loop(make_path(trajectory), loop_config({}), 2.0).series
        for column in ("t", "x", "y", "theta", "omega_r_ref", "u_r"):
            assert results[ns][column] == pytest.approx(batch[column], abs=1e-8), (ns, column)
    # and they are different runs: the line stays on y = 0, the circle has turned up
    assert np.max(np.abs(results["robot1"]["y"])) < 1e-6 and results["robot2"]["y"][-1] > 0.05


# The installed executable -------------------------------------------------------------------

def test_installed_sim_plant_publishes_odom_at_its_rate(colcon_install, context):
    exe = colcon_install / "wmr_control" / "lib" / "wmr_control" / "sim_plant"
    site = next((colcon_install / "wmr_control" / "lib").glob("python3*/site-packages"))
    env = {**os.environ, "PYTHONPATH": str(site)}
    proc = subprocess.Popen([str(exe), "--ros-args", "-p", "publish_rate:=50.0"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    listener = rclpy.create_node("listener", context=context)
    odom = Collector(listener, Odometry, "odom")
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(listener)
    try:
        # a wait for the process to start (numba's cache, discovery), not a bound on anything
        assert spin_until(ex, lambda: len(odom.messages) > 25, timeout=60.0)
        # the stamps say the rate, whatever the machine's load: 20 ms apart (not the default 5)
        stamps = np.array([to_ns(m.header.stamp) for m in odom.messages[-20:]]) * 1e-9
        assert np.median(np.diff(stamps)) == pytest.approx(1 / 50.0, rel=0.05)
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        listener.destroy_node()
    assert proc.returncode == 0 and "Traceback" not in err


# More of the graph --------------------------------------------------------------------------

@pytest.mark.realtime
def test_simulated_time_at_a_real_time_factor():
    from wmr_control.nodes.sim_plant import MAX_CATCH_UP

    result = run_bringup("circle", 4.0, lockstep=False, real_time_factor=2.0)
    s = result.series
    # the run ends at the first tick at or past 4 s; a tick of a machine that fell behind
    # integrates up to MAX_CATCH_UP steps at once (measured 4.165 s with one core busy)
    late = (MAX_CATCH_UP + 1) * 0.005
    assert 4.0 <= result.sim_time <= 4.0 + late
    # at most 2x: 4 s of graph time take at least 2 s; a loaded machine makes simulated time
    # slip (measured up to 4.5 s with both cores busy), never jump: 5 ms steps only
    assert result.wall_time > 2.0 * 0.95
    assert 4.0 - 0.1 <= s["t"][-1] <= 4.0 + late  # stamps are simulated time
    steps = np.diff(s["t"]) / 0.005
    assert np.all(np.abs(steps - np.round(steps)) < 1e-6) and np.all(np.round(steps) >= 1)
    # no tracking bound here: at 2x the graph's latency is two steps of simulated time when the
    # machine is loaded, and the paper's gains can fall into a limit cycle (README, Simulated
    # time); lockstep is the mode that tracks whatever the load
    assert np.all(np.isfinite(s["e_l"]))


def test_carrot_follows_a_received_plan(context):
    """In lockstep on /clock ticks the test sends (not the wall clock): the carrot sets off
    along the plan at rest, and runs along it at ``speed`` once the start ramp is over."""
    sim = [Parameter("lockstep", value=True), Parameter("use_sim_time", value=True)]
    carrot = Carrot(context=context, parameter_overrides=[Parameter("speed", value=1.0), *sim])
    client = rclpy.create_node("planner", context=context)
    carrots = Collector(client, Odometry, "carrot")
    paths = Collector(client, PathMsg, "path", LATCHED_QOS)  # as RViz subscribes
    plan_pub = client.create_publisher(PathMsg, "plan", 10)
    clock_pub = client.create_publisher(Clock, "/clock", 10)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(carrot)
    ex.add_node(client)
    try:
        assert spin_until(ex, lambda: len(paths.messages) == 1)  # transient local: the default
        plan = PathMsg()
        plan.header.frame_id = "odom"
        for x, y in ((5.0, 5.0), (8.0, 5.0), (8.0, 9.0)):
            pose = PoseStamped()
            pose.pose.position.x, pose.pose.position.y = x, y
            plan.poses.append(pose)
        plan_pub.publish(plan)
        # the plan's path comes (the configured one may come again first, e.g. as the
        # subscription matches): the newest is the plan
        assert spin_until(ex, lambda: paths.messages[-1].poses[0].pose.position.x == 5.0)
        assert spin_until(ex, lambda: carrot.count_subscribers("/clock") >= 1)
        for k in range(1, 401):  # 2 s of 5 ms ticks, each answered before the next
            stamp = k * 5_000_000
            clock_pub.publish(Clock(clock=stamp_of(stamp)))
            assert spin_until(ex, lambda s=stamp: carrots.messages
                              and to_ns(carrots.messages[-1].header.stamp) == s)
        start = carrots.messages[0]  # the carrot sets off lead (5 cm) ahead, at rest
        assert to_ns(start.header.stamp) == 5_000_000
        assert start.pose.pose.position.x == pytest.approx(5.05, abs=0.01)
        assert start.twist.twist.linear.x < 0.05
        first = next(m for m in carrots.messages if m.twist.twist.linear.x > 1.0 - 1e-9)
        last = carrots.messages[-1]
        dt = (to_ns(last.header.stamp) - to_ns(first.header.stamp)) * 1e-9
        moved = last.pose.pose.position.x - first.pose.pose.position.x
        assert moved == pytest.approx(1.0 * dt, rel=1e-6)  # along +x at `speed`
        assert last.pose.pose.position.y == pytest.approx(5.0)
        assert last.twist.twist.linear.x == pytest.approx(1.0)
    finally:
        carrot.destroy_node()
        client.destroy_node()


def test_cmd_vel_carries_the_references_as_v_and_omega(context):
    fbl = FblController(context=context,
                        parameter_overrides=[Parameter("publish_cmd_vel", value=True)])
    feeder = rclpy.create_node("feeder", context=context)
    refs = Collector(feeder, JointState, "wheel_speed_ref")
    cmds = Collector(feeder, TwistStamped, "cmd_vel")
    odom_pub = feeder.create_publisher(Odometry, "odom", 10)
    carrot_pub = feeder.create_publisher(Odometry, "carrot", 10)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(fbl)
    ex.add_node(feeder)
    try:
        stamp = feeder.get_clock().now().to_msg()
        carrot_pub.publish(carrot_msg(stamp, "odom", CarrotPoint(0, 0.3, 0.1, 0.2, 0.05)))
        assert spin_until(ex, lambda: fbl.carrot is not None)
        odom = Odometry()
        odom.header.stamp = stamp
        odom.header.frame_id = "odom"
        odom.pose.pose.orientation = yaw_quaternion(0.0)
        odom_pub.publish(odom)
        assert spin_until(ex, lambda: refs.messages and cmds.messages)
        ref = WheelPair.from_joint_order(refs.messages[0].velocity)
        cmd = cmds.messages[0]
        assert cmd.header.stamp == stamp and cmd.header.frame_id == "base_link"
        assert cmd.twist.linear.x == pytest.approx(0.1 / 2 * (ref.right + ref.left))  # eq. 1
        assert cmd.twist.angular.z == pytest.approx(0.1 / 0.5 * (ref.right - ref.left))  # eq. 2
    finally:
        fbl.destroy_node()
        feeder.destroy_node()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGHUP])
def test_bringup_command_stops_cleanly_on_a_signal(signum, tmp_path, processes):
    """Ctrl-C, or the terminal closing: 0 V, the metrics and the CSV of what ran, exit 130."""
    csv = tmp_path / "run.csv"
    proc = processes.start("wmr", "bringup", "--lockstep", "--duration", "200", "--csv",
                           str(csv))
    progress = proc.stderr.readline()  # "bringup: ..." once the run is set up
    while progress and "%" not in progress:  # the first progress line: the graph is running
        progress = proc.stderr.readline()
    assert "%" in progress, "bringup ended before it ran"
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "interrupted after" in err and "Traceback" not in err and "FATAL" not in err
    ran = float(re.search(r"interrupted after ([0-9.]+) s", err).group(1))
    assert ran < 150.0, err  # stopped while running (a lockstep spin once missed it to the end)
    assert "cross_track_rms_m" in out
    assert len(csv.read_text().splitlines()) > 100


@pytest.mark.parametrize("delay", [0.1, 0.3, 0.5, 0.8, 1.5])
def test_an_early_ctrl_c_ends_quietly(delay, processes):
    """SIGINT while the modules load or the nodes start: exit 130 and no traceback."""
    proc = processes.start("wmr", "bringup", "--lockstep", "--duration", "5", "--quiet")
    time.sleep(delay)  # not synchronisation: the point is to interrupt at an arbitrary moment
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in err, err


@pytest.mark.parametrize("controller", ["kanayama", "pure_pursuit"])
def test_baselines_in_the_graph_match_the_batch_run(controller):
    """fbl_controller's `controller` parameter; Kanayama needs the carrot's heading rate, which
    travels in the carrot message (twist.angular.z)."""
    ros = run_bringup("mixed", 3.0, {}, lockstep=True, controller=controller).series
    batch = run_closed_loop(make_path("mixed"), loop_config({}, controller=controller),
                            3.0).series
    for column in ("x", "y", "omega_r_ref", "u_l"):
        assert ros[column] == pytest.approx(batch[column], abs=1e-6), column
