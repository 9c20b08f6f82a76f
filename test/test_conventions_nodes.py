"""The conventions a Nav2 or diff_drive_controller user brings (issue 21), on the nodes: each
node in this process on a context of its own, parameters read back over the parameter
services as ``ros2 param`` does, messages checked as received."""

import glob
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterType
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from ros_helpers import BaseGraph, Graph, spin_until
from tf2_msgs.msg import TFMessage

from wmr_control.base.spec import ParameterError
from wmr_control.cli.main import main as wmr
from wmr_control.graph.health import ERROR, WARN
from wmr_control.nodes.carrot import Carrot
from wmr_control.nodes.diagnostics import DIAGNOSTICS_QOS
from wmr_control.nodes.diff_drive import DiffDrive, ManagedDiffDrive
from wmr_control.nodes.fbl_controller import FblController
from wmr_control.nodes.markers import Markers
from wmr_control.nodes.messages import DATA_QOS, pose_of, to_ns
from wmr_control.nodes.pid_controller import PidController
from wmr_control.nodes.record import Recorder
from wmr_control.nodes.sim_plant import TF_QOS, SimPlant

# ros2_controllers (Jazzy branch, ed360c9) diff_drive_controller/test/config/
# test_diff_drive_controller.yaml, the example file its user documentation shows, as it is but
# for the node's name (there test_diff_drive_controller)
ROS2_CONTROLLERS_EXAMPLE = """\
diff_drive:
  ros__parameters:
    left_wheel_names: ["left_wheels"]
    right_wheel_names: ["right_wheels"]

    wheel_separation: 0.40
    wheel_radius: 0.02

    wheel_separation_multiplier: 1.0
    left_wheel_radius_multiplier: 1.0
    right_wheel_radius_multiplier: 1.0

    odom_frame_id: odom
    base_frame_id: base_link
    pose_covariance_diagonal: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    twist_covariance_diagonal: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

    position_feedback: false
    open_loop: true
    enable_odom_tf: true

    cmd_vel_timeout: 0.5 # seconds
    publish_limited_velocity: true
    velocity_rolling_window_size: 10

    linear.x.max_velocity: .NAN
    linear.x.min_velocity: .NAN
    linear.x.max_acceleration: .NAN
    linear.x.max_deceleration: .NAN
    linear.x.max_acceleration_reverse: .NAN
    linear.x.max_deceleration_reverse: .NAN
    linear.x.max_jerk: .NAN
    linear.x.min_jerk: .NAN

    angular.z.max_velocity: .NAN
    angular.z.min_velocity: .NAN
    angular.z.max_acceleration: .NAN
    angular.z.max_deceleration: .NAN
    angular.z.max_acceleration_reverse: .NAN
    angular.z.max_deceleration_reverse: .NAN
    angular.z.max_jerk: .NAN
    angular.z.min_jerk: .NAN
"""


class Served:
    """A node and a parameter client reaching it over its services (``ros2 param``'s way)."""

    def __init__(self, context, node):
        self.node = node
        self.caller = rclpy.create_node("caller", context=context)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(node)
        self.ex.add_node(self.caller)
        self.client = AsyncParameterClient(self.caller, node.get_name())
        assert self.client.wait_for_services(timeout_sec=5.0)

    def call(self, future):
        assert spin_until(self.ex, future.done, timeout=5.0)
        return future.result()

    def get(self, *names):
        """``ros2 param get`` of each name."""
        values = self.call(self.client.get_parameters(list(names))).values
        return [parameter_value_to_python(v) for v in values]

    def set(self, *params, atomic=False):
        if atomic:
            return [self.call(self.client.set_parameters_atomically(list(params))).result]
        return self.call(self.client.set_parameters(list(params))).results

    def close(self):
        self.ex.shutdown()
        self.caller.destroy_node()
        self.node.destroy_node()


@pytest.fixture
def served(context):
    made = []

    def make(node):
        made.append(Served(context, node))
        return made[-1]

    yield make
    for s in made:
        s.close()


def example_file(tmp_path: Path) -> Path:
    path = tmp_path / "diff_drive_controller.yaml"
    path.write_text(ROS2_CONTROLLERS_EXAMPLE)
    return path


# 1. diff_drive_controller's parameter names ---------------------------------------------------

def test_the_ros2_controllers_example_file_is_what_the_node_uses(context, tmp_path, served):
    node = DiffDrive(context=context, cli_args=["--ros-args", "--params-file",
                                                str(example_file(tmp_path))])
    s = served(node)
    # the geometry, under both names, and in the kinematics and the odometry
    assert s.get("wheel_separation", "chassis.track_width") == [0.40, 0.40]
    assert s.get("wheel_radius", "chassis.wheel_radius") == [0.02, 0.02]
    assert (node.odometry.b, node.odometry.r) == (0.40, 0.02)
    assert (node.limiter.b, node.limiter.r) == (0.40, 0.02)
    # every limit .NAN: no limit (ours: 0 for acceleration and jerk, the widest velocity range)
    for axis, top in (("linear.x", 100.0), ("angular.z", 1000.0)):
        got = s.get(*(f"{axis}.{n}" for n in ("max_velocity", "min_velocity",
                                               "max_acceleration", "max_deceleration",
                                               "max_jerk")))
        assert got == [top, -top, 0.0, 0.0, 0.0]
    lin = node.limiter.linear.limits
    assert (lin.max_velocity, lin.min_velocity, lin.max_acceleration, lin.max_jerk) == (
        100.0, -100.0, 0.0, 0.0)
    assert node.cmd_watch.timeout_ns == 500_000_000
    assert s.get("odom_frame_id", "odom_frame", "base_frame_id", "base_frame") == [
        "odom", "odom", "base_link", "base_link"]
    assert s.get("enable_odom_tf", "publish_limited_velocity") == [True, True]
    assert node.out_pub is not None  # ~/cmd_vel_out, as publish_limited_velocity asks
    # the file's covariances, fixed (its pose covariance given: no growth with distance)
    assert s.get("pose_covariance_diagonal", "twist_covariance_diagonal") == [[0.0] * 6] * 2
    assert node.params.settings.pose_covariance_diagonal == (0.0,) * 6


def test_an_alias_and_ours_always_say_the_value_in_use(context, served):
    s = served(DiffDrive(context=context))
    assert s.get("wheel_separation") == s.get("chassis.track_width") == [0.5]
    assert all(r.successful for r in s.set(Parameter("wheel_separation", value=0.42)))
    assert s.get("wheel_separation", "chassis.track_width") == [0.42, 0.42]
    assert s.node.odometry.b == 0.42 and s.node.limiter.b == 0.42
    assert all(r.successful for r in s.set(Parameter("chassis.track_width", value=0.45)))
    assert s.get("wheel_separation", "chassis.track_width") == [0.45, 0.45]
    assert all(r.successful for r in s.set(Parameter("base_frame_id", value="base_footprint")))
    assert s.get("base_frame") == ["base_footprint"]
    # an integer for the alias of a double is stored as a double, as for ours
    assert all(r.successful for r in s.set(Parameter("wheel_radius", value=1)))
    assert s.node.get_parameter("wheel_radius").type_ == Parameter.Type.DOUBLE
    assert s.node.get_parameter("chassis.wheel_radius").value == 1.0


def test_a_request_with_both_names_at_different_values_changes_nothing(context, served):
    s = served(DiffDrive(context=context))
    result, = s.set(Parameter("wheel_separation", value=0.4),
                    Parameter("chassis.track_width", value=0.6), atomic=True)
    assert not result.successful
    assert "wheel_separation (0.4) and chassis.track_width (0.6) are one parameter" in (
        result.reason)
    assert s.get("wheel_separation", "chassis.track_width") == [0.5, 0.5]
    assert s.node.odometry.b == 0.5
    # a bad value under the alias is refused by ours' checks: its advertised range (rclpy's
    # check), then ours, naming the alias too
    result, = s.set(Parameter("wheel_separation", value=-1.0))
    assert not result.successful and "out of range" in result.reason
    result, = s.set(Parameter("wheel_separation", value="wide"))
    assert not result.successful
    assert result.reason == ("chassis.track_width: expected a number, got 'wide' (given as "
                             "wheel_separation, the same parameter)")
    assert s.get("wheel_separation", "chassis.track_width") == [0.5, 0.5]


def test_a_negative_deceleration_is_diff_drive_controllers_spelling(context, served):
    s = served(DiffDrive(context=context))
    assert all(r.successful for r in s.set(Parameter("linear.x.max_deceleration", value=-2.0)))
    assert s.get("linear.x.max_deceleration") == [2.0]
    assert s.node.limiter.linear.limits.max_deceleration == 2.0


@pytest.mark.parametrize(("overrides", "words"), [
    ({"wheel_separation": 0.4, "chassis.track_width": 0.6},
     "wheel_separation (0.4) and chassis.track_width (0.6) are one parameter"),
    ({"odom_frame_id": "odom", "odom_frame": "world"},
     "odom_frame_id ('odom') and odom_frame ('world') are one parameter"),
])
def test_a_file_giving_both_names_different_values_stops_the_node(context, overrides, words):
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    with pytest.raises(ParameterError) as err:
        DiffDrive(context=context, parameter_overrides=params).destroy_node()
    assert words in str(err.value)


def test_both_names_with_one_value_start(context):
    node = DiffDrive(context=context, parameter_overrides=[
        Parameter("wheel_separation", value=0.4), Parameter("chassis.track_width", value=0.4)])
    try:
        assert node.odometry.b == 0.4
    finally:
        node.destroy_node()


def lifecycle_state(node):
    return node._state_machine.current_state[1]  # rclpy keeps no public accessor


def test_a_managed_base_given_both_names_at_different_values_fails_configure(context):
    """Managed, the file's conflict is no error at construction: configure refuses it (the
    node stays unconfigured, nothing made); one name set then sets both and it configures.
    Valid again after cleanup, a request giving both at different values is refused."""
    node = ManagedDiffDrive(context=context, parameter_overrides=[
        Parameter("wheel_separation", value=0.4), Parameter("chassis.track_width", value=0.6)])
    try:
        assert lifecycle_state(node) == "unconfigured"
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert lifecycle_state(node) == "unconfigured"
        assert node.params.settings is None
        assert not hasattr(node, "odometry") and not list(node.timers)
        # unconfigured with values never valid: any value is taken, one name sets both
        assert node.set_parameters([Parameter("wheel_separation", value=0.6)])[0].successful
        assert [node.get_parameter(n).value for n in ("wheel_separation",
                                                      "chassis.track_width")] == [0.6, 0.6]
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert lifecycle_state(node) == "inactive"
        assert node.odometry.b == 0.6 and node.limiter.b == 0.6
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        result = node.set_parameters_atomically([Parameter("wheel_separation", value=0.4),
                                                 Parameter("chassis.track_width", value=0.5)])
        assert not result.successful
        assert "wheel_separation (0.4) and chassis.track_width (0.5) are one parameter" in (
            result.reason)
        assert [node.get_parameter(n).value for n in ("wheel_separation",
                                                      "chassis.track_width")] == [0.6, 0.6]
    finally:
        node.destroy_node()


class Commander:
    """TwistStamped on cmd_vel at every tick of the probe's (simulated) clock."""

    def __init__(self, node, v, omega):
        self.pub = node.create_publisher(TwistStamped, "cmd_vel", DATA_QOS)
        self.node, self.v, self.omega = node, v, omega
        node.create_timer(0.05, self.send)

    def send(self):
        msg = TwistStamped()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.twist.linear.x, msg.twist.angular.z = self.v, self.omega
        self.pub.publish(msg)


def tf_publishers(node, name):
    return [i for i in node.get_publishers_info_by_topic("/tf") if i.node_name == name]


def test_enable_odom_tf_broadcasts_the_wheel_odometry(context):
    """Off by default (sim_plant broadcasts odom -> base_link from the truth); on, every
    wheel_odom's pose is on /tf with its stamp and frames (tf2's odometry convention)."""
    g = BaseGraph(context, lockstep=True, plant_params=[Parameter("publish_tf", value=False)],
                  drive_params=[Parameter("enable_odom_tf", value=True)])
    try:
        odoms, tfs = [], []
        g.watcher.create_subscription(Odometry, "wheel_odom", odoms.append, DATA_QOS)
        g.watcher.create_subscription(TFMessage, "/tf", tfs.append, TF_QOS)
        Commander(g.watcher, 0.3, 0.5)
        assert g.spin(until=lambda: g.plant.sim_time >= 1.0, timeout=30)
        assert g.spin(until=lambda: len(tf_publishers(g.watcher, "diff_drive")) == 1)
        mine = {to_ns(t.header.stamp): t for m in tfs for t in m.transforms
                if t.child_frame_id == "base_link"}
        moving = [m for m in odoms if pose_of(m).x > 0.0]
        assert len(moving) > 100
        for m in moving[:-1]:  # the last /tf may still be on its way
            t = mine[to_ns(m.header.stamp)]
            assert (t.header.frame_id, t.child_frame_id) == ("odom", "base_link")
            p, q = m.pose.pose.position, m.pose.pose.orientation
            assert (t.transform.translation.x, t.transform.translation.y) == (p.x, p.y)
            assert (t.transform.rotation.z, t.transform.rotation.w) == (q.z, q.w)
    finally:
        g.close()


def test_diff_drive_broadcasts_no_tf_by_default(context):
    g = BaseGraph(context, lockstep=True)
    try:
        odoms = []
        g.watcher.create_subscription(Odometry, "wheel_odom", odoms.append, DATA_QOS)
        Commander(g.watcher, 0.3, 0.0)
        assert g.spin(until=lambda: len(odoms) > 20, timeout=30)
        assert g.spin(until=lambda: len(tf_publishers(g.watcher, "sim_plant")) == 1)
        assert tf_publishers(g.watcher, "diff_drive") == []
    finally:
        g.close()


def test_a_managed_base_cleanup_leaves_no_tf_publisher(context):
    """enable_odom_tf's /tf publisher is made by configure (setup) or by the parameter change
    that turns it on, and is gone after cleanup in both cases."""
    node = ManagedDiffDrive(context=context, parameter_overrides=[
        Parameter("enable_odom_tf", value=True)])
    probe = rclpy.create_node("probe", context=context)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    ex.add_node(probe)
    try:
        def count():
            return len(tf_publishers(probe, "diff_drive"))

        assert count() == 0  # unconfigured: nothing made
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert spin_until(ex, lambda: count() == 1, timeout=5.0)
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert spin_until(ex, lambda: count() == 0, timeout=5.0)
        # off at configure, turned on while active: made then, and destroyed by cleanup too
        assert node.set_parameters([Parameter("enable_odom_tf", value=False)])[0].successful
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert node.tf_pub is None
        assert node.set_parameters([Parameter("enable_odom_tf", value=True)])[0].successful
        assert spin_until(ex, lambda: count() == 1, timeout=5.0)
        assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert spin_until(ex, lambda: count() == 0, timeout=5.0)
        assert lifecycle_state(node) == "unconfigured"
    finally:
        ex.shutdown()
        probe.destroy_node()
        node.destroy_node()


# 3. wheel_odom's covariances -------------------------------------------------------------------

def diagonal(cov):
    return [cov[7 * i] for i in range(6)]


def drive_straight(context, drive_params, seconds=1.0):
    """The lockstep base driven straight ahead; (wheel_odom, odom) messages received."""
    g = BaseGraph(context, lockstep=True, drive_params=drive_params,
                  plant_params=[Parameter("slip.wheel_std", value=0.0)])
    try:
        wheel_odom, odom = [], []
        g.watcher.create_subscription(Odometry, "wheel_odom", wheel_odom.append, DATA_QOS)
        g.watcher.create_subscription(Odometry, "odom", odom.append, DATA_QOS)
        Commander(g.watcher, 0.4, 0.0)
        assert g.spin(until=lambda: g.plant.sim_time >= seconds, timeout=30)
        return wheel_odom, odom
    finally:
        g.close()


def test_wheel_odom_covariance_by_default(context):
    """Twist: diff_drive_controller's default, all 0 (vy = 0 is known: a differential drive
    does not move sideways). Pose: the growth with distance, x and y variance 1e-4 m^2 per
    metre driven, yaw 4e-4 rad^2 per metre (the odom.* defaults), z, roll, pitch unknown."""
    wheel_odom, odom = drive_straight(context, [])
    moved = [m for m in wheel_odom if m.pose.pose.position.x > 0.05]
    assert len(moved) > 50
    for m in moved:
        assert diagonal(m.twist.covariance) == [0.0] * 6
        x = m.pose.pose.position.x  # straight ahead from the origin: the distance driven
        pose = diagonal(m.pose.covariance)
        assert pose[0] == pose[1] == pytest.approx(1e-4 * x, rel=1e-3)
        assert pose[5] == pytest.approx(4e-4 * x, rel=1e-3)
        assert pose[2:5] == [1e6] * 3
    # sim_plant's truth says the same of vy: known to be 0, not unknown
    assert all(m.twist.covariance[7] <= 1e-12 for m in odom)


def test_wheel_odom_covariance_as_given(context):
    pose = [0.001, 0.001, 0.001, 0.001, 0.001, 0.01]  # its documentation's starting values
    twist = [0.002, 0.0, 0.0, 0.0, 0.0, 0.02]
    wheel_odom, _ = drive_straight(context, [
        Parameter("pose_covariance_diagonal", value=pose),
        Parameter("twist_covariance_diagonal", value=twist)], seconds=0.5)
    assert len(wheel_odom) > 20
    for m in wheel_odom:
        assert diagonal(m.pose.covariance) == pose
        assert diagonal(m.twist.covariance) == twist
        off = [c for i, c in enumerate(m.pose.covariance) if i % 7] + [
            c for i, c in enumerate(m.twist.covariance) if i % 7]
        assert off == [0.0] * 60


# 2. A publisher of another type on a subscribed topic -------------------------------------------

class Warnings:
    """A node's logger, keeping what it warns."""

    def __init__(self, logger):
        self.logger, self.lines = logger, []

    def warning(self, text, **kw):
        self.lines.append(text)
        return self.logger.warning(text, **kw)

    def __getattr__(self, name):
        return getattr(self.logger, name)


@pytest.mark.parametrize(("make", "topic", "wrong", "words", "level"), [
    (lambda ctx: DiffDrive(context=ctx, parameter_overrides=[
        Parameter("lockstep", value=True)]), "cmd_vel", Twist,
     "cmd_vel has a publisher of geometry_msgs/msg/Twist (/teleop), this node takes "
     "geometry_msgs/msg/TwistStamped: its messages never arrive; set use_stamped_cmd_vel:=false",
     WARN),
    (lambda ctx: DiffDrive(context=ctx, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("use_stamped_cmd_vel", value=False)]),
     "cmd_vel", TwistStamped, "set use_stamped_cmd_vel:=true", WARN),
    # ERROR already (no joint_states, no wheel_speed_ref): the WARN is in its values
    (lambda ctx: PidController(context=ctx), "joint_states", Odometry,
     "joint_states has a publisher of nav_msgs/msg/Odometry (/teleop), this node takes "
     "sensor_msgs/msg/JointState: its messages never arrive", ERROR),
])
def test_a_publisher_of_another_type_is_warned_once_and_on_diagnostics(context, make, topic,
                                                                       wrong, words, level):
    """The wrong publisher is a real rclpy publisher in a context of its own (one context is
    one DDS participant, and Fast DDS refuses a second type for a topic within one)."""
    other = rclpy.Context()
    rclpy.init(context=other)
    node = make(context)
    listener = rclpy.create_node("listener", context=context)
    ex = SingleThreadedExecutor(context=context)
    key = f"publisher of another type on /{topic}"
    try:
        warnings = Warnings(node.get_logger())
        node.get_logger = lambda: warnings
        statuses = []
        name = node.health.status().name
        listener.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.extend(
            s for s in m.status if s.name == name), DIAGNOSTICS_QOS)
        ex.add_node(node)
        ex.add_node(listener)
        assert spin_until(ex, lambda: statuses, timeout=5.0)
        assert all(key not in {kv.key for kv in s.values} for s in statuses)  # none yet
        teleop = rclpy.create_node("teleop", context=other)
        teleop.create_publisher(wrong, topic, DATA_QOS)

        def reported(status):
            return key in {kv.key for kv in status.values}

        assert spin_until(ex, lambda: reported(statuses[-1]), timeout=10.0)
        seen = len(statuses)
        assert spin_until(ex, lambda: len(statuses) >= seen + 2, timeout=5.0)  # two more
        theirs = f"{wrong.__module__.split('.')[0]}/msg/{wrong.__name__}"
        for status in statuses[seen - 1:]:
            assert status.level == bytes([level])
            assert (words in status.message) == (level == WARN)  # the worst level's messages
            values = {kv.key: kv.value for kv in status.values}
            assert values[key].startswith(f"{theirs} (/teleop), taken as ")
        told = [w for w in warnings.lines if "has a publisher of" in w]
        assert len(told) == 1 and words in told[0]  # once, though reported three times
        teleop.destroy_node()  # gone: so is the problem
        assert spin_until(ex, lambda: not reported(statuses[-1]), timeout=10.0)
    finally:
        ex.shutdown()
        listener.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=other)


# 4. Each lockstep step once in a recorded bag ----------------------------------------------------

def stamps_by_topic(bag: Path) -> dict[str, list[int]]:
    """Header stamps (and /clock's time) per topic, in the order recorded, read with mcap's own
    reader and ROS 2 decoder (nothing of wmr_control or rosbags)."""
    out: dict[str, list[int]] = {}
    path, = glob.glob(str(bag / "*.mcap"))
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
            t = getattr(msg, "header", None)
            t = t.stamp if t is not None else getattr(msg, "clock", None)
            if t is not None:
                out.setdefault(channel.topic, []).append(t.sec * 10**9 + t.nanosec)
    return out


STEPPED = ("/clock", "/odom", "/joint_states", "/carrot", "/wheel_speed_ref", "/tracking_error",
           "/motor_voltage")


def test_a_recorded_lockstep_run_holds_each_step_once(tmp_path):
    """wmr bringup --lockstep --record: the 601 steps of 3 s, each once on every stamped
    topic (before the rule, about 0.7 % of them twice: sim_plant's re-sends, answered)."""
    bag = tmp_path / "run"
    assert wmr(["bringup", "--lockstep", "--duration", "3", "--quiet", "--record",
                str(bag)]) == 0
    stamps = stamps_by_topic(bag)
    steps = [k * 5_000_000 for k in range(601)]
    for topic in STEPPED:
        assert stamps[topic] == steps, topic  # strictly increasing, one per step


def test_the_recorder_drops_what_sim_plant_re_sends(context, tmp_path):
    """The re-send itself forced (sim_plant's REPUBLISH_PERIOD timer's callback, called): the
    re-sent step reaches the recorder and is not written again; the lockstep graph goes on."""
    sim = [Parameter("lockstep", value=True)]
    follower = [*sim, Parameter("use_sim_time", value=True)]
    bag = tmp_path / "bag"
    recorder = Recorder(str(bag), list(STEPPED), context=context, parameter_overrides=[
        Parameter("use_sim_time", value=True)])
    g = Graph(context, plant_params=sim, follower_params=follower)
    try:
        g.ex.add_node(recorder)
        assert g.spin(until=lambda: g.plant.sim_time >= 0.5
                      and all(recorder.bag.has_topic(t) for t in STEPPED[:3])
                      and recorder.bag.counts["/odom"] > 10, timeout=30)
        for _ in range(3):
            skipped = recorder.resends.skipped.get("/odom", 0)
            with g.plant_lock:
                g.plant._republish()
            assert g.spin(until=lambda s=skipped: recorder.resends.skipped.get("/odom", 0) > s,
                          timeout=10)
        assert g.spin(until=lambda: g.plant.sim_time >= 1.0, timeout=30)
        assert all(recorder.resends.skipped.get(t, 0) >= 3 for t in STEPPED[:3])
    finally:
        g.ex.remove_node(recorder)
        recorder.destroy_node()  # closes the bag
        g.close()
    for topic, stamps in stamps_by_topic(bag).items():
        assert all(b - a == 5_000_000 for a, b in zip(stamps, stamps[1:], strict=False)), topic


# 5. Counts and seeds are integer parameters ---------------------------------------------------

NODES = {"sim_plant": SimPlant, "carrot": Carrot, "fbl_controller": FblController,
         "pid_controller": PidController, "markers": Markers, "diff_drive": DiffDrive}
#: every count-like parameter of the nodes: (lowest, highest) whole number
INTEGERS = {"sim_plant": {"noise.seed": (0, 2**32 - 1), "slip.seed": (0, 2**32 - 1),
                          "contact.model": (0, 1)},
            "markers": {"trail_length": (2, 100_000)},
            "fbl_controller": {"chord_goal": (0, 1)}}


@pytest.mark.parametrize("name", NODES)
def test_counts_and_seeds_are_integers_as_ros2_param_describe_shows(context, served, name):
    s = served(NODES[name](context=context))
    names = sorted(s.node.params.specs)
    integers = INTEGERS.get(name, {})
    assert {n for n in names if s.node.params.specs[n].integer} == set(integers)
    for d in s.call(s.client.describe_parameters(names)).descriptors:
        if d.name not in integers:
            assert d.type == ParameterType.PARAMETER_DOUBLE and not d.integer_range, d.name
            continue
        low, high = integers[d.name]
        assert d.type == ParameterType.PARAMETER_INTEGER, d.name  # Type: integer
        r, = d.integer_range
        assert (r.from_value, r.to_value, r.step) == (low, high, 1)
        assert not d.floating_point_range
        assert f">= {low}, <= {high}" in d.description
    for n, value in zip(integers, s.get(*integers), strict=True):
        assert type(value) is int, n  # ros2 param get: Integer value


def test_an_old_file_with_whole_doubles_gives_integers(context, tmp_path, served):
    """Files written before (config/wmr_control.yaml had noise.seed: 0.0): converted."""
    old = tmp_path / "old.yaml"
    old.write_text("sim_plant:\n  ros__parameters:\n    noise.seed: 3.0\n    slip.seed: 7.0\n"
                   "    noise.position_std: 0.01\n")
    s = served(SimPlant(context=context, cli_args=["--ros-args", "--params-file", str(old)]))
    assert s.get("noise.seed", "slip.seed") == [3, 7]
    assert [s.node.get_parameter(n).type_ for n in ("noise.seed", "slip.seed")] == [
        Parameter.Type.INTEGER] * 2
    assert (s.node.noise.params.seed, s.node.slip.params.seed) == (3, 7)  # in use
    # at run time too: a whole double is the integer, a string of one as well
    assert all(r.successful for r in s.set(Parameter("noise.seed", value=5.0),
                                           Parameter("slip.seed", value="9")))
    assert s.get("noise.seed", "slip.seed") == [5, 9]
    assert s.node.get_parameter("noise.seed").type_ == Parameter.Type.INTEGER
    result, = s.set(Parameter("noise.seed", value=2.5))
    assert not result.successful and result.reason == "noise.seed: must be a whole number, got 2.5"
    assert s.get("noise.seed") == [5]


def test_a_fraction_for_a_count_stops_the_node(context):
    with pytest.raises(ParameterError) as err:
        Markers(context=context, parameter_overrides=[
            Parameter("trail_length", value=99.5)]).destroy_node()
    assert str(err.value) == "trail_length: must be a whole number, got 99.5"
