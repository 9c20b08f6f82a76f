"""``follow_path`` (nav2_msgs/action/FollowPath, Jazzy) served by the carrot, driven by a real
rclpy ActionClient on the lockstep graph (deterministic in simulated time): success within the
goal checker's tolerances with monotone feedback, preemption by a new goal every 0.5 s, cancel,
every abort with Nav2's error code, and the pure replanning rule."""

import math

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from nav2_msgs.action import FollowPath
from nav_msgs.msg import Odometry
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from ros_helpers import Collector, spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from wmr_control.nodes.carrot import Carrot, ManagedCarrot
from wmr_control.nodes.fbl_controller import FblController
from wmr_control.nodes.messages import DATA_QOS, stamp_of, yaw_quaternion
from wmr_control.nodes.pid_controller import PidController
from wmr_control.nodes.sim_plant import SimPlant
from wmr_control.paths.clock import (
    CornerParams,
    CornerSchedule,
    ReplanBlend,
    blend_span,
    path_time_at,
    replan_offset,
    warp,
)
from wmr_control.paths.follow import FollowPathParams, GoalChecker, ProgressChecker, checked_points
from wmr_control.paths.reference import (
    CarrotPoint,
    make_path,
    path_from_points,
    tangent_headings,
)

SUCCESS = TransitionCallbackReturn.SUCCESS  # a lifecycle transition
Result = FollowPath.Result
SUCCEEDED, CANCELED, ABORTED = 4, 5, 6  # action_msgs/GoalStatus
LOCKSTEP = [Parameter("lockstep", value=True)]
FOLLOWER = [*LOCKSTEP, Parameter("use_sim_time", value=True)]


def path_poses(points, frame="odom"):
    """A nav_msgs/Path of ``points`` with their tangent headings (as a planner sends)."""
    points = np.asarray(points, dtype=float)
    msg = FollowPath.Goal()
    msg.path.header.frame_id = frame
    for (x, y), yaw in zip(points, tangent_headings(points), strict=True):
        pose = PoseStamped()
        pose.header.frame_id = frame
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        pose.pose.orientation = yaw_quaternion(float(yaw))
        msg.path.poses.append(pose)
    return msg


def mixed_points(shift=0.0, spacing=0.05):
    """The mixed path's polyline, moved ``shift`` metres sideways (left of travel)."""
    path = make_path("mixed", {})
    line = path.polyline(path.duration, spacing)
    heading = tangent_headings(line)
    return line + shift * np.column_stack([-np.sin(heading), np.cos(heading)])


class LockstepGraph:
    """The four nodes in lockstep, the robot at the mixed path's start, a probe with a
    FollowPath client; time starts once the server is ready."""

    def __init__(self, context, carrot_params=(), carrot_cls=Carrot, plant_params=()):
        start = make_path("mixed", {}).sample(0.0)
        self.plant = SimPlant(context=context, held=True, parameter_overrides=[
            *LOCKSTEP, Parameter("initial.x", value=0.0), Parameter("initial.y", value=0.0),
            Parameter("initial.theta", value=math.atan2(start.vy, start.vx)), *plant_params])
        self.carrot = carrot_cls(context=context, parameter_overrides=[
            *FOLLOWER, Parameter("trajectory", value="mixed"), *carrot_params])
        self.fbl = FblController(context=context, parameter_overrides=list(FOLLOWER))
        self.pid = PidController(context=context, parameter_overrides=list(FOLLOWER))
        self.probe = rclpy.create_node("probe", context=context)
        self.closed = False
        self.nodes = (self.plant, self.carrot, self.fbl, self.pid, self.probe)
        self.ex = EventsExecutor(context=context)
        for node in self.nodes:
            self.ex.add_node(node)
        self.client = ActionClient(self.probe, FollowPath, "follow_path")
        self.refs = Collector(self.probe, JointState, "wheel_speed_ref", DATA_QOS)
        self.volts = Collector(self.probe, JointState, "motor_voltage", DATA_QOS)
        assert spin_until(self.ex, self.client.server_is_ready, timeout=10.0)
        assert spin_until(self.ex, lambda: self.plant.count_subscribers("motor_voltage") >= 1
                          and self.pid.count_subscribers("joint_states") >= 1)

    def start(self):
        self.plant.release()

    def send(self, goal):
        """Send ``goal``; its handle once accepted, and the feedback list it fills."""
        feedback = []
        sent = self.client.send_goal_async(
            goal, feedback_callback=lambda m: feedback.append(m.feedback))
        assert spin_until(self.ex, sent.done, timeout=10.0)
        return sent.result(), feedback

    def result(self, handle, timeout=120.0):
        future = handle.get_result_async()
        assert spin_until(self.ex, future.done, timeout=timeout)
        return future.result()

    def run_to(self, t, timeout=120.0):
        assert spin_until(self.ex, lambda: self.plant.sim_time >= t, timeout=timeout)

    def close(self):
        if self.closed:
            return
        self.closed = True
        for node in self.nodes:
            self.ex.remove_node(node)
        self.ex.shutdown()
        for node in self.nodes:
            node.destroy_node()


@pytest.fixture
def graph(context):
    made = []

    def make(**kwargs):
        made.append(LockstepGraph(context, **kwargs))
        return made[-1]

    yield make
    for g in made:
        g.close()


def pose_error(plant, end):
    p = plant.plant.state.pose
    return math.hypot(p.x - end[0], p.y - end[1]), abs(math.remainder(p.theta - end[2], math.tau))


def saturated_share(volts, limit):
    """Share of the voltage messages with a wheel at ``limit`` (the PID's clamp)."""
    effort = np.array([m.effort for m in volts])
    return float(np.mean(np.any(np.abs(effort) >= limit - 1e-9, axis=1)))


def test_a_goal_on_the_mixed_path_succeeds_with_monotone_feedback(graph):
    g = graph()
    g.start()
    points = mixed_points()
    handle, feedback = g.send(path_poses(points))
    assert handle.accepted
    result = g.result(handle)
    assert result.status == SUCCEEDED and result.result.error_code == Result.NONE
    end_yaw = tangent_headings(points)[-1]
    xy, yaw = pose_error(g.plant, (*points[-1], end_yaw))
    assert xy <= 0.25 and yaw <= 0.25  # SimpleGoalChecker's defaults
    distance = [f.distance_to_goal for f in feedback]
    length = float(np.sum(np.hypot(*np.diff(points, axis=0).T)))
    assert len(distance) > 100 and distance[0] == pytest.approx(length, abs=0.05)
    assert all(a >= b for a, b in zip(distance, distance[1:], strict=False))  # monotone
    assert distance[-1] < 0.25
    speeds = [f.speed for f in feedback]
    assert np.median(speeds) == pytest.approx(0.5, abs=0.02)  # the carrot's speed, followed


HALF = 210  # poses of the mixed path's first half (10 m: its first two sharp turns)


def _follow_with_replans(g, shift_of, until, poses=HALF):
    """Goals every 0.5 s of simulated time (the k-th: the mixed path's first ``poses`` moved
    ``shift_of(k)`` sideways) until ``until`` s; the handles."""
    handles = [g.send(path_poses(mixed_points(shift_of(0))[:poses]))[0]]
    k = 0
    while g.plant.sim_time < until:
        k += 1
        g.run_to(0.5 * k)
        handles.append(g.send(path_poses(mixed_points(shift_of(k))[:poses]))[0])
    return handles


def _figures(g, after=4.0):
    """(lowest wheel-speed reference [rad/s], share of samples with a saturated voltage) after
    the first ``after`` seconds (the start, when the robot is put 0.2 m off a path)."""
    refs = [m.velocity for m in g.refs.messages if _t(m) > after]
    volts = [m for m in g.volts.messages if _t(m) > after]
    return float(np.min(refs)), saturated_share(volts, g.pid.voltage_bound)


def _t(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def test_a_carrot_waiting_for_a_path_holds_the_robot_until_a_goal(graph):
    """wait_for_path (a Nav2 controller): no motion until the goal, then the goal followed."""
    g = graph(carrot_params=[Parameter("wait_for_path", value=True)])
    g.start()
    g.run_to(2.0)
    p = g.plant.plant.state.pose
    assert math.hypot(p.x, p.y) < 0.01  # held still, lead ahead of the robot
    points = mixed_points()[:60]  # the first 3 m
    handle, _ = g.send(path_poses(points))
    assert g.result(handle).status == SUCCEEDED
    p = g.plant.plant.state.pose
    assert math.hypot(p.x - points[-1][0], p.y - points[-1][1]) <= 0.25


def test_preemption_every_half_second_asks_no_more_than_the_path_itself(graph):
    """A new goal every 0.5 s of simulated time on the mixed path's first half (its first two
    sharp turns), the first as it is, each after it moved 0.2 m sideways (a planner replanning
    at 2 Hz): the carrot carries on from the nearest point of each new path at its pace, every
    earlier goal is preempted (aborted, NONE, its reason), the last one succeeds within the
    checker's tolerances — and the wheels and voltages are asked no more than by that path
    followed alone: the same lowest wheel reference (the inner wheel reverses at the path's
    tightest corner either way) and saturation share."""
    alone = graph()
    alone.start()
    handle, _ = alone.send(path_poses(mixed_points(0.2)[:HALF]))
    assert alone.result(handle).status == SUCCEEDED
    base_min, base_share = _figures(alone)
    alone.close()  # one graph at a time on the domain

    g = graph()
    g.start()
    handles = _follow_with_replans(g, lambda k: 0.2 if k else 0.0, until=15.0)
    assert g.result(handles[-1]).status == SUCCEEDED
    for earlier in handles[:-1]:
        result = g.result(earlier, timeout=1.0)
        assert result.status == ABORTED and result.result.error_code == Result.NONE
        assert "preempted" in result.result.error_msg
    points = mixed_points(0.2)[:HALF]
    xy, yaw = pose_error(g.plant, (*points[-1], tangent_headings(points)[-1]))
    assert xy <= 0.25 and yaw <= 0.25
    low, share = _figures(g)
    print(f"{len(handles) - 1} preemptions: lowest wheel reference {low:.2f} rad/s (the path "
          f"alone {base_min:.2f}), saturated {share:.2%} (alone {base_share:.2%})")
    # when each goal lands in simulated time varies by a few steps from run to run: measured
    # 0.99-1.11 times the path's own saturation; the wheel reference within 2 %
    assert low >= 1.02 * base_min and share <= 1.25 * base_share


def test_a_replan_moves_the_reference_without_a_jump(graph):
    """Goals alternating every 0.5 s between the mixed path and a copy 0.2 m to its left: the
    carrot never jumps (each 5 ms step at most its speed's worth), never goes back along the
    path, and e_l and e_theta move by at most what the robot's own motion makes in a step."""
    from geometry_msgs.msg import Vector3Stamped
    from ros_helpers import Collector as Keep
    g = graph()
    carrots = Keep(g.probe, Odometry, "carrot", DATA_QOS)
    errors = Keep(g.probe, Vector3Stamped, "tracking_error", DATA_QOS)
    g.start()
    _follow_with_replans(g, lambda k: 0.2 * (k % 2), until=10.0)
    c = np.array([(m.pose.pose.position.x, m.pose.pose.position.y, m.twist.twist.linear.x,
                   m.twist.twist.linear.y) for m in carrots.messages])
    step = np.hypot(*np.diff(c[:, :2], axis=0).T)
    speed = np.hypot(c[:, 2], c[:, 3])
    assert step.max() <= 0.005 * speed.max() * 1.05 + 1e-9  # no jump
    heading = np.arctan2(c[:, 3], c[:, 2])
    turn = np.abs(np.remainder(np.diff(heading) + np.pi, 2 * np.pi) - np.pi)
    # no step in the carrot's heading but the polylines' own turns at their vertices
    vertex_turn = max(float(np.max(np.abs(np.diff(np.unwrap(tangent_headings(mixed_points(
        shift))))))) for shift in (0.0, 0.2))
    assert turn[speed[1:] > 0.1].max() <= 2 * vertex_turn
    e = np.array([(m.vector.x, m.vector.y) for m in errors.messages])
    assert np.abs(np.diff(e[:, 0])).max() < 0.005 and np.abs(np.diff(e[:, 1])).max() < 0.05


def test_cancel_brings_the_robot_to_rest(graph):
    g = graph()
    g.start()
    handle, _ = g.send(path_poses(mixed_points()))
    g.run_to(3.0)
    cancel = handle.cancel_goal_async()
    assert spin_until(g.ex, cancel.done)
    assert g.result(handle).status == CANCELED
    stopped = g.plant.sim_time
    g.run_to(stopped + 3.0)
    assert abs(g.plant.plant.wheel_speeds[0]) < 0.05 and abs(g.plant.plant.wheel_speeds[1]) < 0.05
    p = g.plant.plant.state.pose
    g.run_to(stopped + 4.0)
    q = g.plant.plant.state.pose
    assert math.hypot(q.x - p.x, q.y - p.y) < 0.01  # at rest


@pytest.mark.parametrize(("goal", "code", "words"), [
    (lambda: FollowPath.Goal(), Result.INVALID_PATH, "empty"),
    (lambda: _with(path_poses([(0, 0), (1, 0)]), 1, x=math.nan), Result.INVALID_PATH,
     "not finite"),
    (lambda: path_poses([(0, 0), (1, 0)], frame="base_link"), Result.TF_ERROR, "base_link"),
    (lambda: _zero_quaternion(path_poses([(0, 0), (1, 0)]), 1), Result.INVALID_PATH, "pose 1"),
], ids=["empty", "non-finite", "wrong-frame", "zero-quaternion"])
def test_an_invalid_path_is_aborted_with_its_error_code(graph, goal, code, words):
    g = graph()
    g.start()
    g.run_to(0.1)
    handle, _ = g.send(goal())
    result = g.result(handle)
    assert result.status == ABORTED and result.result.error_code == code
    assert words in result.result.error_msg


def _zero_quaternion(goal, k):
    goal.path.poses[k].pose.orientation.w = 0.0
    return goal


def _with(goal, k, x):
    goal.path.poses[k].pose.position.x = x
    return goal


def test_no_progress_within_the_patience_is_aborted(graph):
    """A carrot at 0.05 m/s moves the robot 0.1 m in 2 s: less than required_movement_radius
    (0.5 m) within movement_time_allowance (2 s) — FAILED_TO_MAKE_PROGRESS, at 2 s."""
    g = graph(carrot_params=[Parameter("speed", value=0.05),
                             Parameter("follow_path.movement_time_allowance", value=2.0)])
    g.start()
    handle, _ = g.send(path_poses(mixed_points()))
    sent = g.plant.sim_time
    result = g.result(handle)
    assert result.status == ABORTED
    assert result.result.error_code == Result.FAILED_TO_MAKE_PROGRESS
    assert 2.0 <= g.plant.sim_time - sent <= 2.2


def test_a_stale_odom_aborts_and_an_inactive_carrot_refuses_goals(context):
    """The carrot alone on the probe's /clock: odom once, then clock ticks past odom_timeout:
    NO_VALID_CONTROL. A managed carrot that is not active rejects the goal."""
    carrot = Carrot(context=context, parameter_overrides=[*FOLLOWER])
    managed = ManagedCarrot(context=context, parameter_overrides=[*FOLLOWER],
                            namespace="managed")
    probe = rclpy.create_node("probe", context=context)
    ex = SingleThreadedExecutor(context=context)
    for node in (carrot, managed, probe):
        ex.add_node(node)
    try:
        clock = probe.create_publisher(Clock, "/clock", 10)
        odom = probe.create_publisher(Odometry, "odom", DATA_QOS)
        client = ActionClient(probe, FollowPath, "follow_path")
        assert spin_until(ex, lambda: client.server_is_ready()
                          and carrot.count_publishers("odom") == 1)

        def tick(ns):
            clock.publish(Clock(clock=stamp_of(ns)))
            assert spin_until(ex, lambda: carrot.get_clock().now().nanoseconds == ns)

        tick(10_000_000)
        msg = Odometry()
        msg.header.frame_id, msg.header.stamp = "odom", stamp_of(10_000_000)
        msg.pose.pose.orientation.w = 1.0
        odom.publish(msg)
        assert spin_until(ex, lambda: carrot.robot is not None)
        sent = client.send_goal_async(path_poses([(0, 0), (1, 0)]))
        assert spin_until(ex, sent.done)
        handle = sent.result()
        assert handle.accepted
        for k in range(2, 200):  # 10 ms ticks: odom_timeout is 0.5 s
            tick(k * 10_000_000)
            if handle.status == ABORTED:
                break
        future = handle.get_result_async()
        assert spin_until(ex, future.done)
        result = future.result()
        assert result.status == ABORTED
        assert result.result.error_code == Result.NO_VALID_CONTROL
        assert 0.5 <= carrot.get_clock().now().nanoseconds * 1e-9 - 0.01 <= 0.52

        inactive = ActionClient(probe, FollowPath, "/managed/follow_path")
        managed.trigger_configure()
        assert spin_until(ex, inactive.server_is_ready)
        sent = inactive.send_goal_async(path_poses([(0, 0), (1, 0)]))
        assert spin_until(ex, sent.done)
        assert not sent.result().accepted
    finally:
        for node in (carrot, managed, probe):
            ex.remove_node(node)
        ex.shutdown()
        for node in (carrot, managed, probe):
            node.destroy_node()


# The pure rules ------------------------------------------------------------------------------

@pytest.mark.parametrize("corners", [False, True], ids=["no-corners", "corners"])
@pytest.mark.parametrize("tau", [0.3, 1.0, 7.5])
def test_a_replan_keeps_the_carrot_where_it_is_at_its_pace(tau, corners):
    """replan_offset: at the replan the carrot is at the target path time of the new path, and
    its path time runs on at the rate it had (the ramp's phase kept)."""
    old = make_path("mixed", {})
    new = path_from_points(mixed_points(0.2), 0.5)
    ramp = 1.0
    schedule = CornerSchedule(new, CornerParams(min_radius=1.0), new.duration) if corners \
        else None
    target = 6.0
    offset = replan_offset(tau, ramp, target, schedule)
    at, rate = path_time_at(tau, offset, ramp, schedule)
    assert at == pytest.approx(target, abs=1e-9)
    assert rate == pytest.approx(warp(tau, ramp)[1] * (schedule.path_time(
        schedule.nominal_time(target))[1] if corners else 1.0), rel=1e-6)
    del old


def test_a_blend_never_outlasts_the_path():
    """A replan 2 m before the end of a path with replan_blend 100 m: the blend spans the 4 s
    left (at 0.5 m/s), so the carrot is on the path's end when the path is done."""
    path = path_from_points([(0.0, 0.0), (10.0, 0.0)], 0.5)
    span = blend_span(100.0, path.peak_speed, 16.0, path.duration)
    assert span == pytest.approx(4.0)
    old = CarrotPoint(0.0, 8.0, 0.5, 0.5, 0.0)
    blend = ReplanBlend.start(old, path.sample(16.0), 16.0, 1.0, span)
    end = blend.apply(path.sample(20.0), 20.0, 1.0)
    assert (end.x, end.y) == pytest.approx((10.0, 0.0))
    assert blend_span(1.0, 0.5, 20.0, 20.0) == 0.0  # at the end: no blend, the end itself
    assert ReplanBlend.start(old, path.sample(20.0), 20.0, 1.0, 0.0) is None


def test_the_goal_and_progress_checkers_are_nav2s():
    params = FollowPathParams()
    checker = GoalChecker(params)
    goal = (1.0, 0.0, 0.0)
    assert not checker.reached((0.7, 0.0, 0.0), goal)  # 0.3 m away
    assert not checker.reached((0.8, 0.0, 0.3), goal)  # in xy, yaw 0.3 rad off
    assert checker.reached((0.6, 0.0, 0.2), goal)  # stateful: xy once reached, yaw only
    progress = ProgressChecker(params)
    assert progress.check(0.0, 0.0, 0.0)
    assert progress.check(0.4, 0.0, 9.9)  # not 0.5 m yet, within 10 s
    assert not progress.check(0.45, 0.0, 10.1)  # 10 s and still within 0.5 m
    assert progress.check(0.6, 0.0, 10.2)  # moved: a new baseline


def test_a_path_is_checked_as_nav2_checks_it():
    from wmr_control.base.spec import ParameterError
    with pytest.raises(ParameterError, match="empty"):
        checked_points([], None)
    with pytest.raises(ParameterError, match="not finite"):
        checked_points([(0, 0, 0), (math.inf, 0, 0)], None)
    assert checked_points([(0, 0, 0), (0, 0, 0), (1, 0, 0)], None) == [(0, 0), (1, 0)]
    assert checked_points([(1, 0, 0)], (0.0, 0.0)) == [(0.0, 0.0), (1.0, 0.0)]
    assert checked_points([(1, 0, 0)], (1.0, 0.0)) == [(1.0, 0.0)]


# What a hostile review found -----------------------------------------------------------------

def test_a_closed_path_is_driven_round_not_finished_at_its_start(graph):
    """A loop that ends where it starts: the carrot sets off from the start (the earliest of
    the nearest points), so success comes after the lap, not at once."""
    g = graph()
    g.start()
    g.run_to(0.05)
    start = g.plant.plant.state.pose
    angle = np.linspace(0.0, 2 * np.pi, 64)
    r = 0.5  # a circle of radius 0.5 m through the robot, leaving along its heading
    cx, cy = start.x - r * math.sin(start.theta), start.y + r * math.cos(start.theta)
    points = np.column_stack([cx + r * np.sin(start.theta + angle),
                              cy - r * np.cos(start.theta + angle)])
    sent = g.plant.sim_time
    handle, _ = g.send(path_poses(points))
    assert g.result(handle).status == SUCCEEDED
    assert g.plant.sim_time - sent > 0.9 * 2 * np.pi * r / 0.5  # the lap, at 0.5 m/s


def test_a_goal_aborted_by_deactivation_is_not_driven_after_reactivation(graph):
    g = graph(carrot_cls=ManagedCarrot)
    assert g.carrot.trigger_configure() == g.carrot.trigger_activate() == SUCCESS
    g.start()
    handle, _ = g.send(path_poses(mixed_points()[:120]))
    g.run_to(2.0)
    g.carrot.trigger_deactivate()
    result = g.result(handle)
    assert result.status == ABORTED and result.result.error_code == Result.UNKNOWN
    g.carrot.trigger_activate()
    p = g.plant.plant.state.pose
    g.run_to(g.plant.sim_time + 2.0)
    q = g.plant.plant.state.pose
    assert math.hypot(q.x - p.x, q.y - p.y) < 0.1  # it comes to rest: no path driven


def test_reset_is_refused_while_a_goal_runs(graph):
    from std_srvs.srv import Trigger
    g = graph()
    g.start()
    handle, _ = g.send(path_poses(mixed_points()[:120]))
    g.run_to(1.0)
    client = g.probe.create_client(Trigger, "/carrot/reset")
    assert spin_until(g.ex, client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert spin_until(g.ex, future.done)
    assert not future.result().success and "cancel" in future.result().message
    assert handle.status not in (ABORTED, SUCCEEDED)  # still being followed
