"""The graph stays safe through stalls, restarts, odd stamps and time going backwards (issue 9):
in-process nodes on an isolated domain, plain pytest."""

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from ros_helpers import Collector, Graph, let_go, spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from wmr_control.base.wheels import wheel_pair
from wmr_control.graph.sync import LockstepGate, due, due_realtime
from wmr_control.graph.validation import ClockWatch, Watchdog
from wmr_control.nodes.carrot import Carrot
from wmr_control.nodes.inputs import odometry_problem
from wmr_control.nodes.messages import DATA_QOS, stamp_of, to_ns, wheel_msg, yaw_quaternion
from wmr_control.nodes.pid_controller import PidController
from wmr_control.nodes.sim_plant import SimPlant
from wmr_control.paths.clock import PathClock, nearest_time
from wmr_control.paths.reference import make_path

SIM = [Parameter("use_sim_time", value=True)]
LOCKSTEP = [Parameter("lockstep", value=True)]


# The core -----------------------------------------------------------------------------------

def test_duplicate_joint_names_are_refused():
    values, problem = wheel_pair(["left_wheel_joint", "right_wheel_joint", "left_wheel_joint"],
                                 [1.0, 2.0, 3.0], "velocity")
    assert values is None and "repeat" in problem and "left_wheel_joint" in problem


def test_a_stamp_before_the_last_one_is_due():
    period = 5_000_000
    assert not due_realtime(10_001_000_000, 10_000_000_000, period)  # too soon
    assert due_realtime(10_000_000_000, 10_900_000_000, period)  # after a future one
    assert due(0, 100 * period, period)  # lockstep time went back
    assert not due(100 * period + 1, 100 * period, period)


def test_watchdog_judges_arrivals_and_a_clock_that_went_back():
    watch = Watchdog(0.25)
    watch.feed(10_000_000_000)
    assert not watch.stale(10_100_000_000)
    assert watch.stale(10_300_000_000)
    assert watch.stale(5_000_000_000)  # the clock went back: nothing is fresh
    watch.reset()
    assert watch.last_ns is None


def test_clock_watch_reports_each_jump_back_once():
    clock = ClockWatch()
    assert [clock.went_back(t) for t in (5, 6, 6, 2, 3, 1, 10)] == [
        False, False, False, True, False, True, False]


def test_lockstep_gate_notices_time_going_back():
    gate = LockstepGate()
    gate.answered(2_000, "answer")
    assert gate.went_back(1_000) and not gate.went_back(2_000)
    gate.reset()
    assert gate.answered_stamp is None and not gate.went_back(0)


def test_path_clock_resumes_and_shifts():
    clock = PathClock(start_time=1.0)
    clock.resume(12.5, 100_000_000_000)
    assert clock.tau(100_000_000_000) == pytest.approx(12.5)
    clock.shift(-3_000_000_000)  # the clock was stepped back 3 s: path time goes on
    assert clock.tau(97_000_000_000) == pytest.approx(12.5)


@pytest.mark.parametrize("tau", [3.0, 20.0, 33.0])
def test_nearest_time_finds_the_robot_on_a_self_crossing_path(tau):
    path = make_path("lemniscate")
    c = path.sample(tau)
    assert nearest_time(path, 45.0, c.x + 0.01, c.y, c.heading) == pytest.approx(tau, abs=0.1)


# Graphs -------------------------------------------------------------------------------------

@pytest.fixture
def graph(context):
    g = Graph(context, trajectory="line")  # the robot starts on it, heading along it
    yield g
    g.close()


@pytest.mark.realtime
def test_a_stalled_plant_keeps_its_stamps_and_the_graph_recovers(graph):
    """sim_plant frozen for 0.5 s: simulated time slips, stamps stay monotonic and equal to the
    publishing time, and the controllers answer again, closing the gap (the carrot went on: the
    robot is about 0.25 m behind). How fast the gap closes is the catch-up's, tested on the
    pure core (test_convergence: a restart far behind); that the loop then tracks within 1 cm
    holds while the graph answers within the delay margin (docs/tests.md), which a loaded
    machine does not promise."""
    received = []  # (stamp, arrival) of every odom
    errors = []  # (arrival, e_l) of every tracking_error
    graph.watcher.create_subscription(
        Odometry, "odom", lambda m: received.append((to_ns(m.header.stamp),
                                                     graph.watcher.get_clock().now().nanoseconds)),
        DATA_QOS)
    graph.watcher.create_subscription(
        Vector3Stamped, "tracking_error",
        lambda m: errors.append((time.monotonic(), m.vector.x)), DATA_QOS)
    graph.spin(2.0)
    assert errors and abs(errors[-1][1]) < 0.01  # tracking before the stall
    graph.frozen.set()
    graph.spin(0.5)
    graph.frozen.clear()
    stall_end = time.monotonic()
    graph.spin(4.0)
    assert graph.plant.slips >= 1
    stamps = [s for s, _ in received]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False)), "stamps went back"
    # stamped when published: no older than the steps one tick may catch up on (0.25 s)
    assert max(abs(s - r) for s, r in received[-200:]) < 250_000_000
    after = [e for t, e in errors if stall_end < t]
    assert len(after) > 400, "the controllers stopped answering after the stall"  # 4 s: ~800
    gap = max(abs(e) for e in after[:20])  # just after the stall
    assert gap > 0.1 and max(abs(e) for e in after[-100:]) < gap / 2, "the gap did not close"


def test_a_future_stamp_does_not_hold_back_the_samples_after_it(graph):
    refs, volts = Collector(graph.watcher, JointState, "wheel_speed_ref"), Collector(
        graph.watcher, JointState, "motor_voltage")
    odom_pub = graph.watcher.create_publisher(Odometry, "odom", DATA_QOS)
    ref_pub = graph.watcher.create_publisher(JointState, "wheel_speed_ref", DATA_QOS)
    assert graph.spin(until=lambda: len(volts.messages) > 100)
    refs.messages.clear()
    graph.spin(0.3)
    healthy = len(refs.messages)  # answers in 0.3 s before the odd sample
    now = graph.watcher.get_clock().now().nanoseconds
    future = stamp_of(now + 900_000_000)  # inside stamp_tolerance (1 s)
    odd = Odometry()
    odd.header.stamp, odd.header.frame_id, odd.child_frame_id = future, "odom", "base_link"
    pose = graph.plant.plant.state.pose
    odd.pose.pose.position.x, odd.pose.pose.position.y = pose.x, pose.y
    odd.pose.pose.orientation = yaw_quaternion(pose.theta)
    assert odometry_problem(odd) is None
    odom_pub.publish(odd)
    ref_pub.publish(wheel_msg(future, velocity=(1.0, 1.0)))
    refs.messages.clear()
    volts.messages.clear()
    stale_before = graph.pid.stale_count + graph.fbl.stale_count
    graph.spin(0.3)
    normal = lambda msgs: [m for m in msgs if to_ns(m.header.stamp) < now + 500_000_000]  # noqa
    assert len(normal(refs.messages)) > 0.7 * healthy, "wheel_speed_ref stalled"
    assert len(normal(volts.messages)) > 0.7 * healthy, "motor_voltage stalled"
    assert graph.pid.stale_count + graph.fbl.stale_count == stale_before  # no 0 V, no zero refs


def test_a_restarted_carrot_resumes_where_the_robot_is(graph):
    graph.spin(3.0)
    robot = graph.plant.plant.state.pose
    start = make_path("line").sample(0.0)
    assert math.hypot(robot.x - start.x, robot.y - start.y) > 0.5  # the robot is on its way
    carrots = Collector(graph.watcher, Odometry, "carrot")
    graph.restart("carrot", lambda: Carrot(context=graph.context, parameter_overrides=[
        Parameter("trajectory", value="line")]))
    assert graph.spin(until=lambda: carrots.messages, timeout=3.0)
    first = carrots.messages[0].pose.pose.position
    robot = graph.plant.plant.state.pose
    assert math.hypot(first.x - robot.x, first.y - robot.y) < 0.1


def test_a_restarted_lockstep_simulation_resets_every_controller(context):
    """sim_plant restarted: simulated time starts again at 0. The controllers drop what they
    kept from the old time, so the new run equals the first one exactly."""
    g = Graph(context, plant_params=LOCKSTEP, follower_params=LOCKSTEP + SIM)
    try:
        assert g.spin(until=lambda: g.plant.sim_time >= 1.0, timeout=20.0)
        with g.plant_lock:
            g.plant.hold()
        first = g.plant.plant.state.pose
        g.restart("plant", lambda: SimPlant(context=context, parameter_overrides=LOCKSTEP))
        assert g.spin(until=lambda: g.plant.sim_time >= 1.0, timeout=20.0)
        with g.plant_lock:
            g.plant.hold()
        assert g.fbl.resets >= 1 and g.pid.resets >= 1
        again = g.plant.plant.state.pose
        assert again.x == pytest.approx(first.x, abs=1e-9)
        assert again.y == pytest.approx(first.y, abs=1e-9)
        assert again.theta == pytest.approx(first.theta, abs=1e-9)
    finally:
        g.close()


class PidRig:
    """pid_controller with a feeder node: /clock, wheel_speed_ref and joint_states in,
    motor_voltage collected."""

    def __init__(self, context, params):
        self.pid = PidController(context=context, parameter_overrides=list(params))
        self.feeder = rclpy.create_node("feeder", context=context)
        self.clock = self.feeder.create_publisher(Clock, "/clock", 10)
        self.ref = self.feeder.create_publisher(JointState, "wheel_speed_ref", DATA_QOS)
        self.js = self.feeder.create_publisher(JointState, "joint_states", DATA_QOS)
        self.volts = Collector(self.feeder, JointState, "motor_voltage")
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.pid)
        self.ex.add_node(self.feeder)
        assert spin_until(self.ex, lambda: self.pid.count_publishers("joint_states") >= 1
                          and self.feeder.count_subscribers("motor_voltage") >= 1)

    def at(self, t):
        """Simulated time ``t`` [s] on /clock, once the controller's clock shows it."""
        self.clock.publish(Clock(clock=stamp_of(round(t * 1e9))))
        assert spin_until(self.ex, lambda: self.pid.get_clock().now().nanoseconds
                          == round(t * 1e9), timeout=2.0)

    def feed(self, stamp, reference=(1.0, 1.0)):
        self.js.publish(wheel_msg(stamp, velocity=(0.0, 0.0)))
        self.ref.publish(wheel_msg(stamp, velocity=reference))

    def close(self):
        self.pid.destroy_node()
        self.feeder.destroy_node()


def test_pid_sends_zero_volts_when_its_clock_goes_back(context):
    rig = PidRig(context, SIM)
    try:
        for k in range(10):
            t = 20.0 + 0.005 * k
            rig.at(t)
            rig.feed(stamp_of(round(t * 1e9)), (3.0, 3.0))
        volts = rig.volts.messages
        assert spin_until(rig.ex, lambda: volts and volts[-1].effort[0] > 0)
        volts.clear()
        rig.clock.publish(Clock(clock=stamp_of(1_000_000_000)))  # a restarted /clock
        assert spin_until(rig.ex, lambda: rig.pid.resets == 1)
        assert spin_until(rig.ex, lambda: any(m.effort[0] == m.effort[1] == 0.0
                                              for m in volts))
    finally:
        rig.close()


def test_a_shortened_input_timeout_takes_effect(context):
    """input_timeout lowered at run time: the watchdog checks at half the new value, so the
    motors get 0 V between 0.25 s and 1.5 x 0.25 s after the references stop, not after the
    old timeout. On simulated time: the test steps the clock 5 ms at a time."""
    rig = PidRig(context, [*SIM, Parameter("input_timeout", value=10.0)])
    try:
        assert rig.pid.set_parameters([Parameter("input_timeout", value=0.25)])[0].successful
        volts = rig.volts.messages

        t = 20.0
        for k in range(20):  # references flowing
            t = 20.0 + 0.005 * k
            rig.at(t)
            rig.feed(stamp_of(round(t * 1e9)), (3.0, 3.0))
        last_fed_ns = round(t * 1e9)
        assert spin_until(rig.ex, lambda: volts and to_ns(volts[-1].header.stamp)
                          == last_fed_ns)  # the last reference answered
        assert volts[-1].effort[0] > 0
        for k in range(1, 201):  # the references stop; the clock goes on for 1 s
            rig.at(t + 0.005 * k)
        zeros = [to_ns(m.header.stamp) for m in volts if m.effort[0] == m.effort[1] == 0.0]
        assert zeros, "no 0 V in the second after the references stopped"
        after = (zeros[0] - last_fed_ns) * 1e-9  # stamped at the watchdog's check
        assert 0.25 <= after <= 0.25 * 1.5 + 0.01, after
    finally:
        rig.close()


def test_a_large_joint_state_is_read_and_a_repeat_among_many_found():
    names = [f"j{k}" for k in range(100_000)] + ["left_wheel_joint", "right_wheel_joint"]
    values, problem = wheel_pair(names, [0.0] * len(names), "velocity")
    assert values is not None and problem is None
    values, problem = wheel_pair([*names, "j7"], [0.0] * (len(names) + 1), "velocity")
    assert values is None and "'j7'" in problem


def handles_stops(pid: int) -> bool:
    """Whether the process catches SIGHUP yet (/proc: SigCgt), as our entry does from its
    first line and the interpreter never does by itself: our code runs."""
    try:
        status = open(f"/proc/{pid}/status").read()
    except FileNotFoundError:
        return False
    caught = int(next(line.split()[1] for line in status.splitlines()
                      if line.startswith("SigCgt:")), 16)
    return bool(caught & (1 << (signal.SIGHUP - 1)))


@pytest.mark.parametrize("inherited", ["default", "ignored"])
@pytest.mark.parametrize("after", [0.0, 0.2, 0.6])
def test_a_node_stopped_while_it_starts_ends_quietly(inherited, after):
    """SIGINT as soon as the node executable's own code runs (and a little later, while rclpy
    and the node load), also when SIGINT was inherited as ignored (a background job): the
    node ends by itself, status 0, no traceback. (Before that, in the interpreter's own
    start-up of some 50 ms, a stop is Python's.)"""
    exe = str(Path(sys.executable).with_name("pid_controller"))
    preexec = ((lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if inherited == "ignored"
               else None)
    proc = subprocess.Popen([exe], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=preexec, start_new_session=True)
    try:
        end = time.monotonic() + 20
        while not handles_stops(proc.pid) and time.monotonic() < end and proc.poll() is None:
            time.sleep(0.001)  # polling the process's state, not synchronising on time
        time.sleep(after)  # an arbitrary moment of the start is the point
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err


FLOOD = """
import math, sys, time, rclpy
from sensor_msgs.msg import JointState
from wmr_control.nodes.messages import DATA_QOS, wheel_msg
rclpy.init()
node = rclpy.create_node("flood")
pub = node.create_publisher(JointState, "motor_voltage", DATA_QOS)
while pub.get_subscription_count() < 1:
    rclpy.spin_once(node, timeout_sec=0.01)
print("flooding", flush=True)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    pub.publish(wheel_msg(node.get_clock().now().to_msg(), effort=(math.nan, math.nan)))
"""


@pytest.mark.realtime
def test_a_flood_of_bad_commands_does_not_stall_the_plant(context):
    """Tens of thousands of NaN motor_voltage messages a second: sim_plant keeps integrating and
    publishing at its rate (it reads only the latest command per tick), refuses them, and
    its watchdog holds the motors at 0 V."""
    plant = SimPlant(context=context)
    probe = rclpy.create_node("probe", context=context)
    arrivals = []
    probe.create_subscription(Odometry, "odom", lambda m: arrivals.append(time.monotonic()),
                              DATA_QOS)
    ex = EventsExecutor(context=context)  # as run_node spins the node
    ex.add_node(plant)
    ex.add_node(probe)
    # flooding until killed (30 s at most): the plant's reader may be matched only seconds after
    # the flood started (seen after another graph in this process), so a flood of fixed length
    # could end before it reaches the plant
    flood = subprocess.Popen([sys.executable, "-c", FLOOD, "30.0"], stdout=subprocess.PIPE,
                             text=True)
    try:
        assert spin_until(ex, lambda: plant.guard.dropped.get("motor_voltage", 0) > 0,
                          timeout=20.0)
        arrivals.clear()
        refused = plant.guard.dropped["motor_voltage"]
        spin_until(ex, lambda: False, timeout=2.0)  # two seconds under the flood
        assert flood.poll() is None  # it flooded all along
        assert plant.guard.dropped["motor_voltage"] > refused  # and refused all along
        gaps = np.diff(arrivals)
        assert len(arrivals) > 100 and gaps.max() < 0.25  # never the 0.25 s of a stall
        assert plant.slips == 0 and plant.voltage == (0.0, 0.0)
    finally:
        flood.kill()
        flood.wait()
        # the last of the flood drained before the nodes go: a subscription destroyed while
        # DDS still hands it samples crashed the process once in 5 loaded runs (SIGSEGV in
        # destroy_node, rclpy's events executor; ros2/rclpy#1644's pattern)
        spin_until(ex, lambda: False, timeout=0.5)
        let_go(ex, plant, probe)


def test_pid_reports_a_period_that_is_not_the_lockstep_step(context):
    """A hand-started lockstep graph with pid period 10 ms against 5 ms steps: eq. 15 would
    use the wrong T; the node says so (log and diagnostics) as soon as two steps were answered."""
    rig = PidRig(context, [*LOCKSTEP, *SIM, Parameter("period", value=0.01)])
    try:
        for k, t in enumerate((1.000, 1.005)):
            rig.at(t)
            rig.feed(stamp_of(round(t * 1e9)))
            assert spin_until(rig.ex, lambda k=k: len(rig.volts.messages) == k + 1)
        assert rig.pid.period_mismatch_ns == 5_000_000
    finally:
        rig.close()
