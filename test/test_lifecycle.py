"""Managed (lifecycle) nodes: transitions through the standard services with plain rclpy
service clients, silence while inactive, 0 V on deactivate, resume on activate, cleanup, and
the managed bring-up equal to the plain one (all in lockstep: deterministic)."""

import numpy as np
import pytest
import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from ros_helpers import Collector, spin_for, spin_until
from sensor_msgs.msg import JointState

from wmr_control.graph import launch_plan
from wmr_control.nodes.carrot import ManagedCarrot
from wmr_control.nodes.diff_drive import ManagedDiffDrive
from wmr_control.nodes.fbl_controller import ManagedFblController
from wmr_control.nodes.harness import run_bringup
from wmr_control.nodes.messages import DATA_QOS, wheel_msg
from wmr_control.nodes.pid_controller import ManagedPidController
from wmr_control.nodes.sim_plant import ManagedSimPlant

SUCCESS = TransitionCallbackReturn.SUCCESS  # a lifecycle transition
MANAGED = (ManagedSimPlant, ManagedCarrot, ManagedFblController, ManagedPidController,
           ManagedDiffDrive)
LOCKSTEP = [Parameter("lockstep", value=True)]
FOLLOWER = [*LOCKSTEP, Parameter("use_sim_time", value=True)]
PERIOD_NS = 5_000_000  # sim_plant's publish period = pid's period (200 Hz)


class Lifecycle:
    """A probe's clients of one node's standard lifecycle services (as ``ros2 lifecycle``)."""

    def __init__(self, probe, executor, name):
        self.executor = executor
        self.change = probe.create_client(ChangeState, f"/{name}/change_state")
        self.get = probe.create_client(GetState, f"/{name}/get_state")
        self.transitions = probe.create_client(GetAvailableTransitions,
                                               f"/{name}/get_available_transitions")

    def _call(self, client, request):
        assert spin_until(self.executor, client.service_is_ready, timeout=10.0)
        future = client.call_async(request)
        assert spin_until(self.executor, future.done, timeout=10.0)
        return future.result()

    def state(self):
        return self._call(self.get, GetState.Request()).current_state.label

    def available(self):
        reply = self._call(self.transitions, GetAvailableTransitions.Request())
        return {t.transition.label for t in reply.available_transitions}

    def set(self, transition_id):
        return self._call(self.change, ChangeState.Request(
            transition=Transition(id=transition_id))).success


@pytest.fixture
def spun(context):
    ex = SingleThreadedExecutor(context=context)
    probe = rclpy.create_node("probe", context=context)
    ex.add_node(probe)
    nodes = []

    def add(node):
        nodes.append(node)
        ex.add_node(node)
        return node

    yield ex, probe, add
    for node in (*nodes, probe):
        ex.remove_node(node)
        node.destroy_node()
    ex.shutdown()


@pytest.mark.parametrize("cls", MANAGED, ids=lambda c: c.__name__)
def test_a_managed_node_starts_unconfigured_and_goes_through_every_state(context, spun, cls):
    ex, probe, add = spun
    params = LOCKSTEP if cls is ManagedSimPlant else FOLLOWER
    node = add(cls(context=context, parameter_overrides=list(params)))
    name = node.get_name()
    life = Lifecycle(probe, ex, name)
    assert life.state() == "unconfigured"
    assert life.available() == {"configure", "shutdown"}
    assert node.params.settings is None  # nothing loaded, nothing made
    assert not node.get_publisher_names_and_types_by_node(name, "/") or all(
        t in ("/parameter_events", "/rosout", f"/{name}/transition_event")
        or t.startswith("/follow_path/_action/")  # the carrot's action server: always there
        for t, _ in node.get_publisher_names_and_types_by_node(name, "/"))

    assert life.set(Transition.TRANSITION_CONFIGURE)
    assert life.state() == "inactive"
    assert life.available() == {"activate", "cleanup", "shutdown"}
    made = {t for t, _ in node.get_publisher_names_and_types_by_node(name, "/")}
    assert "/diagnostics" in made  # what setup() made exists (silent until active)

    assert life.set(Transition.TRANSITION_ACTIVATE)
    assert life.state() == "active"
    assert life.set(Transition.TRANSITION_DEACTIVATE)
    assert life.state() == "inactive"

    assert life.set(Transition.TRANSITION_CLEANUP)
    assert life.state() == "unconfigured"
    assert node.params.settings is None
    left = {t for t, _ in node.get_publisher_names_and_types_by_node(name, "/")}
    assert "/diagnostics" not in left and not list(node.timers)  # every timer and publisher gone

    assert life.set(Transition.TRANSITION_CONFIGURE)  # configured again from scratch
    assert life.state() == "inactive"
    assert life.set(Transition.TRANSITION_INACTIVE_SHUTDOWN)
    assert life.state() == "finalized"


def test_configure_refuses_invalid_parameters_and_nothing_is_made(context, spun):
    ex, probe, add = spun
    pid = add(ManagedPidController(context=context, parameter_overrides=[
        *FOLLOWER, Parameter("kp", value=-1.0)]))
    life = Lifecycle(probe, ex, "pid_controller")
    assert not life.set(Transition.TRANSITION_CONFIGURE)
    assert life.state() == "unconfigured"
    assert not list(pid.timers) and not hasattr(pid, "pid")
    # unconfigured: a value may be fixed, and a "read at start" one changed
    assert pid.set_parameters([Parameter("kp", value=12.0)])[0].successful
    assert pid.set_parameters([Parameter("lockstep", value=False)])[0].successful
    assert life.set(Transition.TRANSITION_CONFIGURE)
    assert pid.params.settings.pid.kp == 12.0 and pid.params.settings.lockstep is False
    # configured: read at start again, and a bad value refused with its reason
    refused = pid.set_parameters([Parameter("lockstep", value=True)])[0]
    assert not refused.successful and "read at start" in refused.reason
    refused = pid.set_parameters([Parameter("kp", value=-1.0)])[0]
    assert not refused.successful and refused.reason
    # unconfigured with valid values: a change that makes them invalid is refused too
    assert life.set(Transition.TRANSITION_CLEANUP)
    assert not pid.set_parameters([Parameter("kp", value=-1.0)])[0].successful


def test_autostart_brings_a_managed_node_up_by_itself(context, spun):
    ex, probe, add = spun
    add(ManagedPidController(context=context, parameter_overrides=[
        *FOLLOWER, Parameter("autostart", value=True)]))
    assert Lifecycle(probe, ex, "pid_controller").state() == "active"


def test_an_inactive_node_is_silent_and_a_deactivated_pid_sends_0_v_once(context, spun):
    """pid_controller on its own, fed by the probe: inactive, its inputs arrive and nothing
    comes out; active, it answers; deactivated, it sends 0 V at once and then nothing."""
    ex, probe, add = spun
    pid = add(ManagedPidController(context=context, parameter_overrides=list(FOLLOWER)))
    life = Lifecycle(probe, ex, "pid_controller")
    assert life.set(Transition.TRANSITION_CONFIGURE)
    volts = Collector(probe, JointState, "motor_voltage", DATA_QOS)
    seen = Collector(probe, JointState, "joint_states", DATA_QOS)  # beside pid's own
    ref_pub = probe.create_publisher(JointState, "wheel_speed_ref", DATA_QOS)
    joint_pub = probe.create_publisher(JointState, "joint_states", DATA_QOS)
    assert spin_until(ex, lambda: pid.voltage_pub.get_subscription_count() == 1
                      and joint_pub.get_subscription_count() == 2)

    def step(k):
        stamp = k * PERIOD_NS
        joint = wheel_msg(_stamp(stamp), position=(0.0, 0.0), velocity=(0.0, 0.0),
                          effort=(0.0, 0.0))
        joint_pub.publish(joint)
        ref_pub.publish(wheel_msg(_stamp(stamp), velocity=(5.0, 5.0)))
        n = len(seen.messages)
        assert spin_until(ex, lambda: len(seen.messages) > n)
        spin_for(ex, 0.05)  # the pid's callbacks run in the same spins as the probe's

    step(1)
    assert volts.messages == []  # inactive: its inputs came, nothing went out
    assert life.set(Transition.TRANSITION_ACTIVATE)
    step(2)
    assert spin_until(ex, lambda: len(volts.messages) == 1)
    assert volts.messages[0].effort[0] > 0.5  # it drives towards 5 rad/s
    assert life.set(Transition.TRANSITION_DEACTIVATE)
    assert spin_until(ex, lambda: len(volts.messages) == 2)
    assert list(volts.messages[1].effort) == [0.0, 0.0]  # 0 V at once, within the period
    step(3)
    assert len(volts.messages) == 2  # then silent


def _stamp(ns):
    from wmr_control.nodes.messages import stamp_of
    return stamp_of(ns)


def test_deactivating_a_driving_node_stops_the_motors_and_activating_resumes(context, spun):
    """The lockstep graph, managed: deactivating pid_controller puts 0 V on the motors at once
    and holds the graph's time (the plant waits for an answer); deactivating sim_plant applies
    0 V and holds time; fbl_controller lets go of the wheels and pid_controller answers that
    with 0 V in the same step; each reactivated, tracking goes on and converges again."""
    ex, probe, add = spun
    plant = add(ManagedSimPlant(context=context, parameter_overrides=list(LOCKSTEP)))
    carrot = add(ManagedCarrot(context=context, parameter_overrides=[
        *FOLLOWER, Parameter("trajectory", value="circle")]))
    fbl = add(ManagedFblController(context=context, parameter_overrides=list(FOLLOWER)))
    pid = add(ManagedPidController(context=context, parameter_overrides=list(FOLLOWER)))
    nodes = (plant, carrot, fbl, pid)
    lives = {n.get_name(): Lifecycle(probe, ex, n.get_name()) for n in nodes}
    volts = Collector(probe, JointState, "motor_voltage", DATA_QOS)
    refs = Collector(probe, JointState, "wheel_speed_ref", DATA_QOS)
    odom = Collector(probe, Odometry, "odom", DATA_QOS)
    for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
        for life in lives.values():
            assert life.set(transition)

    def run_to(t):
        assert spin_until(ex, lambda: plant.sim_time >= t, timeout=60.0)

    def tracking_error():
        c = carrot.sample(plant.sim_ns)
        p = plant.plant.state.pose
        return float(np.hypot(c.x - p.x, c.y - p.y))

    run_to(2.0)
    assert tracking_error() < 0.1
    # pid_controller: 0 V at once, and time stands (no answer: the plant waits)
    assert lives["pid_controller"].set(Transition.TRANSITION_DEACTIVATE)
    assert spin_until(ex, lambda: list(volts.messages[-1].effort) == [0.0, 0.0])
    zero = volts.messages[-1].header.stamp
    # the 0 V answers the current step: the plant applies it for the next period, then waits
    assert spin_until(ex, lambda: plant.sim_ns == zero.sec * 10**9 + zero.nanosec + PERIOD_NS)
    assert plant.voltage == (0.0, 0.0)
    held = plant.sim_ns
    spin_for(ex, 0.6)  # two of the plant's re-sends (0.25 s): unanswered
    assert plant.sim_ns == held
    assert lives["pid_controller"].set(Transition.TRANSITION_ACTIVATE)
    run_to(held * 1e-9 + 1.0)
    assert tracking_error() < 0.1

    # fbl_controller: it lets go of the wheels at once, and pid_controller answers with 0 V
    n = len(volts.messages)
    assert lives["fbl_controller"].set(Transition.TRANSITION_DEACTIVATE)
    assert spin_until(ex, lambda: refs.messages and not len(refs.messages[-1].velocity))
    release = refs.messages[-1].header.stamp
    assert spin_until(ex, lambda: any(m.header.stamp == release and list(m.effort) == [0.0, 0.0]
                                      for m in volts.messages[n:]))
    assert lives["fbl_controller"].set(Transition.TRANSITION_ACTIVATE)
    run_to(plant.sim_time + 1.0)
    assert tracking_error() < 0.1

    # sim_plant: 0 V applied and time held, nothing published; activate resumes
    assert lives["sim_plant"].set(Transition.TRANSITION_DEACTIVATE)
    held, count = plant.sim_ns, len(odom.messages)
    assert plant.voltage == (0.0, 0.0) and plant.frozen
    spin_for(ex, 0.6)
    assert plant.sim_ns == held and len(odom.messages) == count
    assert lives["sim_plant"].set(Transition.TRANSITION_ACTIVATE)
    run_to(held * 1e-9 + 2.0)
    assert tracking_error() < 0.1


def test_managed_bringup_runs_as_the_plain_one():
    plain = run_bringup("mixed", 3.0, lockstep=True).series
    managed = run_bringup("mixed", 3.0, lockstep=True, managed=True).series
    assert all(np.array_equal(plain[k], managed[k]) for k in plain)


def test_the_launch_plan_starts_the_managed_variants_with_autostart():
    plan = {n.name: n for n in launch_plan.plan({"lifecycle": "true"}, "/share")}
    for name in launch_plan.CONTROL_NODES:
        if name in plan:
            assert plan[name].executable == f"{name}_managed"
            assert plan[name].parameters[-1]["autostart"] is True
    assert plan["markers"].executable == "markers"
    plain = {n.name: n for n in launch_plan.plan({}, "/share")}
    assert all(n.executable == n.name for n in plain.values())
    off = launch_plan.plan({"lifecycle": "true", "autostart": "false"}, "/share")
    assert all(n.parameters[-1].get("autostart", False) is False for n in off)


def test_a_deactivated_base_sends_a_zero_reference_and_forgets_its_command(context, spun):
    """diff_drive halts as diff_drive_controller does on deactivate: it lets go of the wheels
    at once (pid_controller's 0 V: test_pid_answers_a_release_with_0_v), the limiter and the
    last command dropped."""
    from geometry_msgs.msg import TwistStamped
    ex, probe, add = spun
    drive = add(ManagedDiffDrive(context=context, parameter_overrides=list(FOLLOWER)))
    life = Lifecycle(probe, ex, "diff_drive")
    assert life.set(Transition.TRANSITION_CONFIGURE) and life.set(Transition.TRANSITION_ACTIVATE)
    refs = Collector(probe, JointState, "wheel_speed_ref", DATA_QOS)
    cmd = probe.create_publisher(TwistStamped, "cmd_vel", DATA_QOS)
    assert spin_until(ex, lambda: cmd.get_subscription_count() == 1
                      and drive.ref_pub.get_subscription_count() == 1)
    msg = TwistStamped()
    msg.twist.linear.x = 0.5
    cmd.publish(msg)
    assert spin_until(ex, lambda: drive.command == (0.5, 0.0))
    assert life.set(Transition.TRANSITION_DEACTIVATE)
    assert spin_until(ex, lambda: len(refs.messages) >= 1)
    assert not len(refs.messages[-1].velocity)  # the wheels let go (messages.release_msg)
    assert list(refs.messages[-1].name) and drive.command == (0.0, 0.0)


def test_autostart_with_a_bad_value_is_a_parameter_error(context):
    from wmr_control.base.spec import ParameterError
    with pytest.raises(ParameterError, match="autostart: configure failed"):
        ManagedPidController(context=context, parameter_overrides=[
            *FOLLOWER, Parameter("autostart", value=True), Parameter("kp", value=-1.0)])


def test_an_owners_timer_keeps_running_and_time_resumes_after_a_release(context, spun):
    """What an owner makes on a managed node (a spin's steady ticker) is not the node's: it
    runs while the node is inactive. A plant its owner held and released resumes time by
    itself at the next activate."""
    from rclpy.clock import Clock as RosClock
    from rclpy.clock import ClockType
    ex, probe, add = spun
    plant = add(ManagedSimPlant(context=context, held=True))
    assert plant.trigger_configure() == plant.trigger_activate() == SUCCESS
    ticks = []
    plant.create_timer(0.01, lambda: ticks.append(1),
                       clock=RosClock(clock_type=ClockType.STEADY_TIME))
    assert plant.frozen  # the owner holds it
    plant.release()
    assert spin_until(ex, lambda: plant.sim_time > 0.05)
    plant.trigger_deactivate()
    assert plant.frozen
    n = len(ticks)
    assert spin_until(ex, lambda: len(ticks) > n + 2)  # inactive: the owner's timer runs
    plant.trigger_activate()
    held = plant.sim_time
    assert spin_until(ex, lambda: plant.sim_time > held + 0.05)  # time resumed by itself
    plant.trigger_deactivate()
    plant.trigger_cleanup()
    assert spin_until(ex, lambda: len(ticks) > n + 10)  # still the owner's, still running


def test_a_tf_static_latched_before_activation_is_read(context, spun):
    """configure, then the latched map -> odom is published (an inactive carrot does not take
    it), then activate: the carrot reads /tf_static then and knows the transform."""
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    from wmr_control.nodes.messages import LATCHED_QOS
    ex, probe, add = spun
    carrot = add(ManagedCarrot(context=context))
    assert carrot.trigger_configure() == SUCCESS
    pub = probe.create_publisher(TFMessage, "/tf_static", LATCHED_QOS)
    t = TransformStamped()
    t.header.frame_id, t.child_frame_id = "map", "odom"
    t.transform.translation.x, t.transform.rotation.w = 2.0, 1.0
    pub.publish(TFMessage(transforms=[t]))  # before the carrot listens: latched for later
    spin_for(ex, 0.2)
    assert carrot.map_odom is None  # inactive: not taken
    assert carrot.trigger_activate() == SUCCESS
    assert spin_until(ex, lambda: carrot.map_odom is not None)
    assert carrot.map_odom[1].x == 2.0


def test_parameter_changes_do_not_pile_up_destroyed_timers(context, spun):
    ex, probe, add = spun
    pid = add(ManagedPidController(context=context))
    assert pid.trigger_configure() == SUCCESS
    for k in range(300):
        assert pid.set_parameters([Parameter("input_timeout", value=0.2 + 0.001 * (k % 2))])[
            0].successful
    assert len(pid._owned) < 2 * 64 + 16 and len(list(pid.timers)) <= 3


def test_pid_answers_a_release_with_0_v(context, spun):
    """A reference naming the wheels with no velocities (messages.release_msg): 0 V at once,
    stamped as it (lockstep: the answer to its step), and the PID's memory reset."""
    from wmr_control.nodes.messages import release_msg
    ex, probe, add = spun
    pid = add(ManagedPidController(context=context, parameter_overrides=list(FOLLOWER)))
    assert pid.trigger_configure() == pid.trigger_activate() == SUCCESS
    volts = Collector(probe, JointState, "motor_voltage", DATA_QOS)
    refs = probe.create_publisher(JointState, "wheel_speed_ref", DATA_QOS)
    assert spin_until(ex, lambda: refs.get_subscription_count() == 1
                      and pid.voltage_pub.get_subscription_count() == 1)
    refs.publish(release_msg(_stamp(7 * PERIOD_NS)))
    assert spin_until(ex, lambda: len(volts.messages) == 1)
    assert list(volts.messages[0].effort) == [0.0, 0.0]
    assert volts.messages[0].header.stamp == _stamp(7 * PERIOD_NS) and pid.released == 1
