"""``carrot``: the moving reference point C_p (paper Section III-B) as a ROS node.

Publishes ``carrot`` (nav_msgs/Odometry in ``odom``: position, heading of travel and velocity,
``child_frame_id = odom`` so the twist is in ``odom`` too) at ``rate``, and the whole geometric
path on ``path`` (nav_msgs/Path, transient local, for RViz). A nav_msgs/Path received on
``plan`` replaces the trajectory: the carrot then runs along it at ``speed`` (a planner can
drive the robot, the paper's future work); one in another frame than ``frame`` is refused. A
``goal_pose`` (geometry_msgs/PoseStamped, RViz's 2D Goal Pose) gives a path from the robot's
pose (``odom``) to it, arriving with the goal's heading (``goal.py``). In lockstep it answers
every ``/clock`` tick.

The start: the carrot starts ``lead`` (default 5 cm, ``fbl.rho``'s default: set them together)
ahead of the robot along the path, at rest, and reaches the path's timing over ``ramp``
(``paths.clock.CarrotStart``): a robot on the path's start heading at it starts with ``e_l = 0``,
``e_theta = 0``, no reverse and no saturation. ``lead = 0``, ``ramp = 0`` is the paper's start.
A plan, a goal, a reset and a resumed path start the same way, ``lead`` ahead of the point of
the path nearest the robot. ``corner.min_radius > 0`` slows the carrot where the path turns
fast (``paths.clock.CornerSchedule``, as ``wmr simulate``'s ``corner.*``).

Path time: in simulated time the path starts at time 0, so a restarted carrot carries on where
the path's clock is. In real time a (re)started carrot waits for the robot's first ``odom``
(``RESUME_WAIT_S``, or up to ``PLANT_WAIT_S`` while odom has a publisher not yet running): a
robot at the path's start starts the path; a robot elsewhere on it resumes the path at the
point nearest to it, with a log line. A clock that goes back restarts the path
in simulated time (a restarted simulation) and keeps path time going in real time.

``follow_path`` (nav2_msgs/action/FollowPath, Jazzy's) is Nav2's controller-server action:
its path followed from the robot, feedback, Nav2's goal and progress checkers and error codes,
cancel; a new goal or plan while one runs replans without a jump (``_replan``; docs/nav2.md).
Paths and goals may be in ``map_frame`` (``map -> odom`` from /tf_static). ``wait_for_path``:
no path of its own, the carrot waits ``lead`` ahead of the robot until one arrives.

``~/reset`` (std_srvs/Trigger) restarts the current path (``start_time`` waited again).
``goal_reached`` (std_msgs/Bool, transient local) turns true once the path is done and the
robot (``odom``) is within ``goal.xy_tolerance`` of its end and at rest (``goal.*``), false
again with a new path or a reset; ``/diagnostics`` reports the progress (share of the path's
duration done), the publishing rate and drops.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

try:  # Nav2's interface: no wheel, built at set-up in the venv (tools/build_interfaces.sh)
    from nav2_msgs.action import FollowPath
except ImportError:  # a ROS install without nav2_msgs: no follow_path server
    FollowPath = None

from wmr_control.base.jit import load_blocks
from wmr_control.base.numerics import finite
from wmr_control.base.spec import ParameterError
from wmr_control.base.stop import as_process
from wmr_control.graph.health import WARN, Problem
from wmr_control.graph.node_settings import CarrotTiming
from wmr_control.graph.validation import ClockWatch, frame_problem
from wmr_control.model.frames import Transform2D
from wmr_control.model.plant import Pose
from wmr_control.nodes.diagnostics import Diagnostics, dropped_values
from wmr_control.nodes.inputs import InputGuard, node_time_ns, odometry_problem, pose_msg_problem
from wmr_control.nodes.lifecycle import as_own, is_active, is_managed, managed, start
from wmr_control.nodes.messages import (
    DATA_QOS,
    LATCHED_QOS,
    carrot_bytes,
    light,
    pose_of,
    to_ns,
    yaw_of,
    yaw_quaternion,
)
from wmr_control.nodes.parameters import (
    TF_FRAME_PREFIX,
    Extra,
    FrameNames,
    ParamBinding,
    frame_name,
    one_of,
    optional_frame_name,
)
from wmr_control.nodes.spin import run_node
from wmr_control.paths.clock import (
    CarrotStart,
    CornerParams,
    CornerSchedule,
    PathClock,
    ReplanBlend,
    blend_span,
    carrot_at,
    nearest_time,
    nearest_time_between,
    path_time_at,
    replan_offset,
    resume_time,
    time_ahead,
)
from wmr_control.paths.follow import FollowPathParams, GoalChecker, ProgressChecker, checked_points
from wmr_control.paths.goal import goal_path
from wmr_control.paths.progress import GoalTolerance, goal_reached, progress
from wmr_control.paths.reference import PATHS, CarrotPoint, Path, path_from_points, tangent_headings
from wmr_control.storage.cdr import OdometryWriter

GROUPS = {"timing": CarrotTiming, "start": CarrotStart, "corner": CornerParams,
          "goal": GoalTolerance, "follow_path": FollowPathParams, **PATHS}
EXTRAS = {
    "trajectory": Extra("lemniscate", f"reference path: {', '.join(PATHS)}", one_of(*PATHS)),
    "frame": Extra("odom", "frame of the carrot and the path", frame_name),
    "map_frame": Extra("map", "a plan, goal_pose or follow_path goal in this frame is "
                       "transformed into frame with map_frame -> frame from /tf_static (as "
                       "sim_plant's map_frame publishes it); '' none", optional_frame_name),
    "tf_frame_prefix": TF_FRAME_PREFIX,
    "lockstep": Extra(False, "publish once per /clock tick instead of on a timer; read at start",
                      read_only=True),
    "wait_for_path": Extra(False, "no path of its own: the carrot waits lead ahead of the robot, "
                           "at rest, until a plan, a goal_pose or a follow_path goal arrives "
                           "(a Nav2 controller); read at start", read_only=True),
}
PATH_SPACING = 0.02  # m between the poses of the published nav_msgs/Path
MAX_PATH_POSES = 5000  # RViz needs no more; building 20 000 took 0.7 s of the carrot's time
RESUME_WAIT_S = 0.5  # wall seconds a real-time carrot waits for odom before starting anyway
PLANT_WAIT_S = 20.0  # ... or while odom has a publisher that has not started yet (held)


def _check_frames(s: SimpleNamespace) -> None:
    if s.map_frame and s.map_frame == s.frame:
        raise ParameterError(f"map_frame: '{s.map_frame}' is frame itself")


class FollowPathError(Exception):
    """A follow_path goal that cannot be followed: its result's error code and message."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


@dataclass
class PathGoal:
    """The follow_path goal being followed: its handle, the future its execution waits on
    ((status, error code, message)), its end pose in the carrot's frame and its checkers."""

    handle: Any
    done: Future
    end: Pose
    checker: GoalChecker
    progress: ProgressChecker
    robot_tau: float = 0.0  # path time of the robot's progress (never goes back)
    feedback_ns: int | None = None

    def finish(self, status: str, code: int, message: str) -> None:
        if not self.done.done():
            self.done.set_result((status, code, message))


class Carrot(Node):
    """Publishes the carrot point of the chosen (or received) path at the node's time."""

    def __init__(self, **kwargs) -> None:
        load_blocks()  # the compiled blocks loaded now, not at the first sample
        super().__init__("carrot", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS, check=_check_frames,
                                   on_apply=self._reconfigure, deferred=is_managed(self))
        self.frames = FrameNames(self)
        self.follow_server = None  # made once: a managed carrot's cleanup keeps it
        if FollowPath is not None:
            self.follow_server = ActionServer(
                self, FollowPath, "follow_path", self._execute,
                goal_callback=self._on_goal_request, cancel_callback=self._on_cancel_request)
        start(self)

    def setup(self) -> None:
        """Publishers, subscriptions, timers and state from the parameters (a managed node's
        configure; ``nodes.lifecycle``)."""
        s = self.params.settings
        self.configured: Path = self._configured_path(s)
        self.path: Path = self.configured  # the configured path, or a received plan
        self.clock = PathClock(s.timing.start_time)
        self.offset = self._lead_from(0.0)  # path time of the carrot when it sets off
        self.clock_watch = ClockWatch()
        self.guard = InputGuard(self)
        self.simulated = bool(self.get_parameter("use_sim_time").value) or s.lockstep
        self._created = time.monotonic()
        self._awaiting_robot = not self.simulated  # real time: start where the robot is
        self.carrot_pub = self.create_publisher(Odometry, "carrot", DATA_QOS)
        # every sample written serialized (carrot_bytes): (frame, its writer)
        self._carrot_writer: tuple[str, OdometryWriter] | None = None
        self.path_pub = self.create_publisher(PathMsg, "path", LATCHED_QOS)
        self.create_subscription(PathMsg, "plan", self._on_plan, DATA_QOS)
        self.robot: Pose | None = None  # the latest odom pose (for a goal)
        self.create_subscription(Odometry, "odom",
                                 light(Odometry, "odom", self._on_odom, self.guard.reject,
                                       rclpy_stamp=False),
                                 DATA_QOS, raw=True)
        self.create_subscription(PoseStamped, "goal_pose", self._on_goal, DATA_QOS)
        self.map_odom: tuple[tuple[str, str], Transform2D] | None = None  # from /tf_static
        self._tf_static_sub = None
        if not is_managed(self):
            self._subscribe_tf_static()
        self.goal_pub = self.create_publisher(Bool, "goal_reached", LATCHED_QOS)
        self.reached: bool | None = None
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.resets = 0  # ~/reset calls served
        self.timer = None
        if s.lockstep:  # serialized, as the other inputs: the stamp read from the bytes
            self.create_subscription(Clock, "/clock",
                                     light(Clock, "/clock", self._on_clock, self.guard.reject,
                                           rclpy_stamp=False), DATA_QOS, raw=True)
        else:
            self._start_timer()
        self.health = Diagnostics(self, "path", self._health, s.timing.rate,
                                  rate_name="carrot")
        self.held: CarrotPoint | None = None  # a canceled goal's carrot, at rest
        self.waiting = s.wait_for_path  # until the first received path
        self.blend: ReplanBlend | None = None  # the last replan's move onto its path
        self.goal: PathGoal | None = None  # the follow_path goal being followed
        self.odom_ns: int | None = None  # node time of the latest odom
        self.speed = 0.0  # |v| of the latest odom [m/s]
        self.source: tuple[str, list[tuple[float, float, float]]] | None = None  # the
        # received path's poses in their own frame (a map path follows map -> odom's moves)
        self._set_reached(False)
        self._publish_path()

    def teardown(self) -> None:
        """Managed cleanup: a goal being followed is aborted."""
        self.halt("cleaned up")

    def halt(self, why: str = "deactivated") -> None:
        """Deactivate: a goal being followed is aborted (Nav2's servers end theirs) and its
        path is not driven again: the carrot holds (a reactivation holds it by the robot)."""
        if getattr(self, "goal", None) is not None:
            self._end_goal("aborted", FollowPath.Result.UNKNOWN, f"the carrot was {why}")
            self.held = self._ahead_of_robot() or self.held
            self.source = None

    def activated(self) -> None:
        """Managed: /tf_static read again (its latched transforms), and a carrot on its way
        sets off again ``lead`` ahead of the robot, at rest (while it was inactive the path's
        time went on without the robot: no jump ahead); a held one holds by the robot."""
        self._subscribe_tf_static()
        if not self.clock.started or self.robot is None:
            return
        if self.held is not None:
            self.held = self._ahead_of_robot()
        elif not self.waiting:
            self._follow(self.path, "the path again (reactivated)")

    def _ahead_of_robot(self) -> CarrotPoint | None:
        """The carrot at rest ``lead`` ahead of the robot (None before the first odom)."""
        robot = self.robot
        if robot is None:
            return None
        lead = self.params.settings.start.lead
        return CarrotPoint(self.get_clock().now().nanoseconds * 1e-9,
                           robot.x + lead * math.cos(robot.theta),
                           robot.y + lead * math.sin(robot.theta), 0.0, 0.0)

    def _subscribe_tf_static(self) -> None:
        if self._tf_static_sub is not None:
            self.destroy_subscription(self._tf_static_sub)
        self._tf_static_sub = as_own(self, self.create_subscription, TFMessage, "/tf_static",
                                     self._on_tf_static, LATCHED_QOS)

    @property
    def frame(self) -> str:
        """The frame of the carrot and the paths, with the tf frame prefix."""
        return self.frames(self.params.settings.frame)

    def _lead_from(self, tau: float) -> float:
        """Path time ``lead`` ahead of path time ``tau`` on the current path."""
        return time_ahead(self.path, tau, self.params.settings.start.lead, self._duration())

    def _path_time(self, now_ns: int) -> float:
        """Path time of the carrot now (the lead, the start ramp and the corners included)."""
        return path_time_at(self.clock.tau(now_ns), self.offset,
                            self.params.settings.start.ramp, self._corners())[0]

    def _corners(self) -> CornerSchedule | None:
        """The corner slowdown of the current path (``corner.*``), built once per path."""
        corner = self.params.settings.corner
        if corner.min_radius <= 0:
            return None
        built = getattr(self, "_corner_built", None)
        if built is None or built[0] is not self.path or built[1] != corner:
            built = self._corner_built = (self.path, corner,
                                          CornerSchedule(self.path, corner, self._duration()))
        return built[2]

    def _configured_path(self, s: SimpleNamespace) -> Path:
        return getattr(s, s.trajectory)

    def _start_timer(self) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
        self.timer = self.create_timer(1.0 / self.params.settings.timing.rate, self._on_timer)

    def _reconfigure(self, s: SimpleNamespace) -> None:
        self.clock.start_time = s.timing.start_time
        configured = self._configured_path(s)
        if configured != self.configured:  # only the trajectory's own parameters replace a plan
            self.configured = self.path = configured
            self.held = self.blend = self.source = None
            self.clock.origin_ns = None  # restart the new path now
            self.offset = self._lead_from(0.0)
            self._set_reached(False)
            self._publish_path()
        if not s.lockstep:
            self._start_timer()
        self.health.rate.configured = s.timing.rate

    # Progress ---------------------------------------------------------------------------------

    def progress(self) -> float:
        """Share of the path done now (path time over the path's duration)."""
        return progress(self._path_time(node_time_ns(self)), self._duration())

    def _set_reached(self, reached: bool) -> None:
        if reached != self.reached:
            self.reached = reached
            self.goal_pub.publish(Bool(data=reached))
            if reached:
                self.get_logger().info("goal reached: the robot is at the end of the path")

    def _check_goal(self, msg: Odometry) -> None:
        done = self.progress() if self.clock.started and not self.waiting else 0.0
        if done < 1.0:  # cheap on every odom sample until the path is done
            self._set_reached(False)
            return
        end = self.path.sample(self._duration())
        twist = msg.twist.twist
        self._set_reached(goal_reached(self.params.settings.goal, done, (end.x, end.y),
                                       (self.robot.x, self.robot.y), twist.linear.x,
                                       twist.angular.z))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        """``~/reset``: the current path starts again now (``start_time`` waited again);
        refused while a follow_path goal runs (cancel it first)."""
        if self.goal is not None:
            response.success = False
            response.message = "a follow_path goal is running: cancel it first"
            return response
        self._awaiting_robot = False
        self.held = self.blend = None
        self.waiting = self.params.settings.wait_for_path and self.path is self.configured
        self.offset = self._lead_from(0.0)
        self.clock.resume(-self.params.settings.timing.start_time,
                          self.get_clock().now().nanoseconds)
        self.resets += 1
        self._set_reached(False)
        response.success = True
        response.message = f"path restarted ({self._duration():.1f} s)"
        self.get_logger().info(f"~/reset: {response.message}")
        return response

    def _health(self, now_ns: int) -> tuple[list[Problem | None], dict[str, object]]:
        s = self.params.settings
        problems: list[Problem | None] = []
        if self._awaiting_robot:
            problems.append(Problem(WARN, "waiting for odom before starting the path"))
        elif not s.lockstep:
            problems.append(self.health.rate_check())
        elif not self.health.achieved:
            problems.append(Problem(WARN, "lockstep: no /clock tick"))
        done = self.progress() if self.clock.started else 0.0
        values = {"path": s.trajectory if self.path is self.configured else "received",
                  "progress": done, "path duration [s]": self._duration(),
                  "goal reached": bool(self.reached), "resets": self.resets,
                  **dropped_values(self.guard)}
        return problems, values

    # Data flow --------------------------------------------------------------------------------

    def sample(self, now_ns: int) -> CarrotPoint:
        """The carrot at node time ``now_ns``: path time counts from the origin + start_time."""
        if self.clock_watch.went_back(now_ns):
            self._clock_went_back(now_ns)
        if not self.clock.started:
            # In simulated time the path starts at time 0; in wall time when the node starts.
            self.clock.start(0 if self.simulated else now_ns)
        if self.held is not None:
            return self.held._replace(t=now_ns * 1e-9)
        tau = self.clock.tau(now_ns)
        carrot = carrot_at(self.path, tau, now_ns * 1e-9, self.offset,
                           self.params.settings.start.ramp, self._corners())
        if self.blend is None:
            return carrot
        return self.blend.apply(carrot, *path_time_at(tau, self.offset,
                                                      self.params.settings.start.ramp,
                                                      self._corners()))

    def _clock_went_back(self, now_ns: int) -> None:
        latest = self.clock_watch.latest_ns
        self.blend = None
        if self.odom_ns is not None:
            self.odom_ns = now_ns  # the odom watch starts again from the new time
        if self.goal is not None:
            self.goal.feedback_ns = None
            self.goal.progress.reset()
        if self.simulated:  # a restarted simulation: the path starts again with its time
            self.clock.origin_ns = None if self.path is self.configured else now_ns
            if self.path is self.configured:
                self.offset = self._lead_from(0.0)
            what = "restarting the path"
        else:
            self.clock.shift(now_ns - (latest if latest is not None else now_ns))
            what = "path time carries on"
        self.get_logger().warn(f"the clock went back to {now_ns * 1e-9:.3f} s: {what}")

    def _emit(self, stamp) -> None:
        now_ns = to_ns(stamp)
        carrot = self.sample(now_ns)
        frame = self.frame
        if self._carrot_writer is None or self._carrot_writer[0] != frame:
            self._carrot_writer = (frame, OdometryWriter(frame, frame))
        self.carrot_pub.publish(carrot_bytes(self._carrot_writer[1], stamp.sec, stamp.nanosec,
                                             carrot))
        self.health.rate.count += 1
        if self.goal is not None:
            self._goal_tick(now_ns)

    def _on_timer(self) -> None:
        if self._awaiting_robot:
            waited = time.monotonic() - self._created
            if waited < RESUME_WAIT_S or (waited < PLANT_WAIT_S and self.count_publishers(
                    self.resolve_topic_name("odom"))):
                return  # no carrot yet: where the robot is decides where the path starts
            self._awaiting_robot = False
            self.get_logger().info("no odom yet: starting the path from its beginning")
        self._emit(self.get_clock().now().to_msg())

    def _on_clock(self, msg: Clock) -> None:
        self._emit(msg.clock)

    def _on_odom(self, msg: Odometry) -> None:
        """The robot's pose (for a goal); in real time, the first one starts the path, or
        resumes it where the robot is."""
        if not self.guard.accept("odom", odometry_problem(msg),
                                 frame_problem(msg.header.frame_id, self.frame)):
            return
        self.robot = robot = pose_of(msg)
        self.odom_ns = node_time_ns(self)
        self.speed = abs(msg.twist.twist.linear.x)
        if self.waiting and self.held is None:  # lead ahead of the robot, where it stays
            self.held = self._ahead_of_robot()
            self._awaiting_robot = False
        self._check_goal(msg)
        if self.goal is not None:
            self._check_follow(self.odom_ns)
        if not self._awaiting_robot:
            return
        self._awaiting_robot = False
        now_ns = self.get_clock().now().nanoseconds
        tau = resume_time(self.path, self._duration(), robot)
        if tau is None:  # at the path's start: start it
            self.clock.start(now_ns)
            return
        self.offset = self._lead_from(tau)
        self.clock.resume(0.0, now_ns)  # sets off now, lead ahead of the robot
        c = self.path.sample(tau)
        self.get_logger().info(
            f"robot at ({robot.x:.2f}, {robot.y:.2f}) m, away from the path's start: resuming "
            f"{self.params.settings.trajectory} at path time {tau:.2f} s, ({c.x:.2f}, "
            f"{c.y:.2f}) m")

    def _on_goal(self, msg: PoseStamped) -> None:
        """RViz's 2D Goal Pose: a path from the robot's pose to the goal (goal.py), followed at
        ``speed`` like a plan."""
        p, q = msg.pose.position, msg.pose.orientation
        try:
            if (problem := pose_msg_problem(msg.pose)) is not None:
                raise ParameterError(problem)
            to_odom = self._transform_from(msg.header.frame_id)
            if self.robot is None:
                raise ParameterError("no odom yet: the robot's pose is unknown")
            goal = Pose(*to_odom.apply(p.x, p.y, yaw_of(q)))
            path = goal_path(self.robot, goal, self.params.settings.timing.speed)
        except ParameterError as exc:
            self.get_logger().warn(f"goal_pose rejected: {exc}")
            return
        self._preempt("a goal_pose")
        self._follow(path, f"a path to the goal ({goal.x:.2f}, {goal.y:.2f}) m, "
                     f"{goal.theta:.2f} rad")
        self.source = None  # a path from where the robot was: it does not move with the map

    def _follow(self, path: Path, what: str) -> None:
        """Run ``path`` from now: the carrot sets off ``lead`` ahead of the point nearest the
        robot (the start of a goal's path, which begins at the robot), at rest, as at a start."""
        self.path = path
        self.held = self.blend = None
        self.waiting = False
        self._awaiting_robot = False
        robot = self.robot
        tau = 0.0 if robot is None else nearest_time(path, self._duration(), robot.x, robot.y,
                                                     robot.theta)
        self.offset = self._lead_from(tau)
        self.clock.resume(0.0, self.get_clock().now().nanoseconds)
        self._set_reached(False)
        self.get_logger().info(f"following {what} ({path.duration:.1f} s at "
                               f"{self.params.settings.timing.speed:g} m/s)")
        self._publish_path()

    def _on_plan(self, msg: PathMsg) -> None:
        raw = [(p.pose.position.x, p.pose.position.y, 0.0) for p in msg.poses]
        try:
            frame = self._path_frame(msg)
            to_odom = self._transform_from(frame)
            if not all(finite(x, y) for x, y, _ in raw):
                raise ParameterError("a pose is not finite")
            points = [to_odom.apply(*p)[:2] for p in raw]
            path = path_from_points(points, self.params.settings.timing.speed)
        except ParameterError as exc:
            self.get_logger().warn(f"plan rejected: {exc}")
            return
        self._preempt("a plan")
        self._replan(path, f"a plan of {len(points)} poses")
        self.source = (frame, raw)

    def _moving(self) -> bool:
        """Whether the carrot is on its way along the path (not waiting, held or done)."""
        return (self.clock.started and not self._awaiting_robot and self.held is None
                and self.clock.tau(self.get_clock().now().nanoseconds) >= 0.0
                and self.progress() < 1.0)

    def _replan(self, path: Path, what: str) -> None:
        """A new path for a carrot on its way along a received one: it goes on from the point
        of the new path nearest to it, at its pace (``replan_offset``: no stop, no reversing),
        and onto it along a :class:`ReplanBlend` over ``replan_blend`` metres (no jump); a first
        plan, or a carrot at rest, starts the new path as at a start (:meth:`_follow`)."""
        if self.path is self.configured or not self._moving():
            self._follow(path, what)  # a first plan starts from the robot, at rest
            return
        now_ns = self.get_clock().now().nanoseconds
        carrot = self.sample(now_ns)
        tau = self.clock.tau(now_ns)
        self.path = path
        path_time = nearest_time(path, self._duration(), carrot.x, carrot.y, carrot.heading)
        start = self.params.settings.start
        self.offset = replan_offset(tau, start.ramp, path_time, self._corners())
        self.blend = None
        on_new = self.sample(now_ns)  # the new path's point, at the carrot's pace
        rate = path_time_at(tau, self.offset, start.ramp, self._corners())[1]
        self.blend = ReplanBlend.start(carrot, on_new, path_time, rate, blend_span(
            start.replan_blend, path.peak_speed, path_time, self._duration()))
        self._set_reached(False)
        self.get_logger().info(f"replanned: following {what} from path time {path_time:.2f} "
                               f"s of {path.duration:.1f} s", throttle_duration_sec=2.0)
        self._publish_path()

    # follow_path (nav2_msgs/action/FollowPath) ------------------------------------------------

    def _on_goal_request(self, request: Any) -> GoalResponse:
        active = is_active(self) and self.params.settings is not None
        return GoalResponse.ACCEPT if active else GoalResponse.REJECT

    def _on_cancel_request(self, handle: Any) -> CancelResponse:
        """Cancel: the carrot stops where it is (the robot comes to rest behind it)."""
        goal = self.goal
        if goal is None or goal.handle is not handle:
            return CancelResponse.REJECT
        now_ns = self.get_clock().now().nanoseconds
        self._stop_here(now_ns)
        self._end_goal("canceled", FollowPath.Result.NONE, "canceled")
        self.get_logger().info("follow_path canceled: the carrot stops here")
        return CancelResponse.ACCEPT

    async def _execute(self, handle: Any) -> Any:
        """Follow the goal's path from where the carrot is (a replan), until the goal checker
        holds at its end, or abort with Nav2's error code; a newer goal preempts this one."""
        result = FollowPath.Result()
        if not is_active(self) or self.params.settings is None:  # deactivated meanwhile
            handle.abort()
            result.error_code = FollowPath.Result.UNKNOWN
            result.error_msg = "the carrot is not active"
            return result
        try:
            path, end = self._goal_path(handle.request.path)
        except FollowPathError as exc:
            self.get_logger().warn(f"follow_path aborted: {exc.message}")
            handle.abort()
            result.error_code, result.error_msg = exc.code, exc.message
            return result
        s = self.params.settings.follow_path
        goal = PathGoal(handle, Future(), end, GoalChecker(s), ProgressChecker(s))
        self._preempt("a newer goal")
        self.goal = goal
        self.source = None if path is None else self._goal_source
        if path is None:  # one pose, where the robot is: the carrot stops there
            now_ns = self.get_clock().now().nanoseconds
            self.held = CarrotPoint(now_ns * 1e-9, end.x, end.y, 0.0, 0.0)
            self._check_follow(now_ns)
        else:
            self._replan(path, f"a follow_path goal of {len(handle.request.path.poses)} poses")
        status, code, message = await goal.done
        if handle.is_active:
            {"succeeded": handle.succeed, "canceled": handle.canceled,
             "aborted": handle.abort}[status]()
        result.error_code, result.error_msg = code, message
        return result

    def _goal_path(self, msg: PathMsg) -> tuple[Path | None, Pose]:
        """The goal's path in the carrot's frame and its last pose; FollowPathError (Nav2's
        code) for a path that cannot be followed."""
        codes = FollowPath.Result
        if not msg.poses:
            raise FollowPathError(codes.INVALID_PATH, "invalid path: the path is empty")
        try:
            frame = self._path_frame(msg)
            to_odom = self._transform_from(frame)
        except ParameterError as exc:
            raise FollowPathError(codes.TF_ERROR, str(exc)) from None
        if self.robot is None or self._odom_stale(self.get_clock().now().nanoseconds):
            raise FollowPathError(codes.NO_VALID_CONTROL, "no fresh odom: the robot's pose "
                                  "is unknown")
        for k, p in enumerate(msg.poses):
            if (problem := pose_msg_problem(p.pose)) is not None:
                raise FollowPathError(codes.INVALID_PATH, f"invalid path: pose {k}: {problem}")
        raw = [(p.pose.position.x, p.pose.position.y, yaw_of(p.pose.orientation))
               for p in msg.poses]
        poses = [to_odom.apply(*p) for p in raw]
        try:
            points = checked_points(poses, (self.robot.x, self.robot.y))
            end = Pose(points[-1][0], points[-1][1], poses[-1][2])
            self._goal_source = (frame, raw)
            if len(points) == 1:  # the robot is at the only pose
                return None, end
            return path_from_points(points, self.params.settings.timing.speed), end
        except ParameterError as exc:
            raise FollowPathError(codes.INVALID_PATH, f"invalid path: {exc}") from None

    def _odom_stale(self, now_ns: int) -> bool:
        timeout = self.params.settings.follow_path.odom_timeout
        return self.odom_ns is None or now_ns - self.odom_ns > timeout * 1e9

    def _stop_here(self, now_ns: int) -> None:
        """The carrot holds where it is now, at rest (the robot comes to rest behind it)."""
        self.held = self.sample(now_ns)._replace(vx=0.0, vy=0.0, omega=0.0)

    def _preempt(self, by: str) -> None:
        """A goal being followed gives way to a newer path (NONE, as Nav2's simple action
        server aborts a preempted goal)."""
        if self.goal is not None:
            self._end_goal("aborted", FollowPath.Result.NONE, f"preempted by {by}")

    def _end_goal(self, status: str, code: int, message: str) -> None:
        goal, self.goal = self.goal, None
        if goal is not None:
            goal.finish(status, code, message)

    def _abort(self, code: int, message: str) -> None:
        """The goal cannot go on: the carrot stops where it is, the goal is aborted."""
        self.get_logger().warn(f"follow_path aborted: {message}")
        self._stop_here(self.get_clock().now().nanoseconds)
        self._end_goal("aborted", code, message)

    def _check_follow(self, now_ns: int) -> None:
        """At each odom: the progress checker, then the goal checker at the path's end."""
        goal, robot = self.goal, self.robot
        if not goal.progress.check(robot.x, robot.y, now_ns * 1e-9):
            p = goal.progress.params
            self._abort(FollowPath.Result.FAILED_TO_MAKE_PROGRESS,
                        f"no progress: moved less than {p.required_movement_radius:g} m in "
                        f"{p.movement_time_allowance:g} s")
            return
        done = self.progress() >= 1.0 or self.held is not None
        if done and goal.checker.reached((robot.x, robot.y, robot.theta),
                                         (goal.end.x, goal.end.y, goal.end.theta)):
            self.get_logger().info("follow_path succeeded: the robot is at the path's end")
            self._end_goal("succeeded", FollowPath.Result.NONE, "")

    def _goal_tick(self, now_ns: int) -> None:
        """At each carrot sample: a stale odom aborts; feedback every ``feedback_period``."""
        goal = self.goal
        if self._odom_stale(now_ns):
            self._abort(FollowPath.Result.NO_VALID_CONTROL,
                        "odom is stale: the robot cannot be controlled")
            return
        period_ns = self.params.settings.follow_path.feedback_period * 1e9
        if goal.feedback_ns is not None and now_ns - goal.feedback_ns < period_ns:
            return
        goal.feedback_ns = now_ns
        path, robot = self.path, self.robot
        reach = min(self._path_time(now_ns), path.duration)
        goal.robot_tau = max(goal.robot_tau, nearest_time_between(
            path, goal.robot_tau, max(reach, goal.robot_tau), robot.x, robot.y))
        feedback = FollowPath.Feedback()
        feedback.distance_to_goal = float(path.speed * max(path.duration - goal.robot_tau, 0.0))
        feedback.speed = float(self.speed)
        goal.handle.publish_feedback(feedback)

    # Frames -----------------------------------------------------------------------------------

    def _on_tf_static(self, msg: TFMessage) -> None:
        """Keep ``map_frame`` -> ``frame`` (a planar transform) when /tf_static has it; a path
        received in ``map_frame`` moves with it (as Nav2 transforms its plan every cycle)."""
        s = self.params.settings
        if not s.map_frame:
            return
        key = (s.map_frame, self.frame)  # map_frame unprefixed: one map for every robot
        for t in msg.transforms:
            if (t.header.frame_id, t.child_frame_id) == key:
                tr = t.transform.translation
                moved = Transform2D(tr.x, tr.y, yaw_of(t.transform.rotation))
                if not all(map(finite, moved)) or (self.map_odom is not None
                                                   and self.map_odom == (key, moved)):
                    continue
                self.map_odom = (key, moved)
                if self.source is not None and self.source[0] == s.map_frame:
                    self._follow_source("the path again, map -> odom moved")

    def _path_frame(self, msg: PathMsg) -> str:
        """The one frame of a nav_msgs/Path (its header's, and every pose's that names one);
        ParameterError for a path in two frames."""
        frames = {msg.header.frame_id} | {p.header.frame_id for p in msg.poses
                                          if p.header.frame_id}
        if len(frames) > 1:
            raise ParameterError(f"the path's poses are in frames {', '.join(sorted(frames))}")
        return msg.header.frame_id

    def _transform_from(self, frame_id: str) -> Transform2D:
        """``frame_id`` -> the carrot's frame: identity for the carrot's own, ``map_frame`` ->
        ``frame`` inverted for the map; ParameterError for any other frame or an unknown map."""
        if frame_id == self.frame:
            return Transform2D()
        s = self.params.settings
        if s.map_frame and frame_id == s.map_frame:
            key = (s.map_frame, self.frame)
            if self.map_odom is None or self.map_odom[0] != key:
                raise ParameterError(f"frame '{frame_id}': no {frame_id} -> {self.frame} "
                                     "transform on /tf_static yet")
            return self.map_odom[1].inverse()
        raise ParameterError(f"frame '{frame_id}' is not '{self.frame}'"
                             + (f" or '{s.map_frame}'" if s.map_frame else ""))

    def _follow_source(self, what: str) -> None:
        """The received path again from its own poses (its frame's transform has moved)."""
        frame, poses = self.source
        try:
            to_odom = self._transform_from(frame)
            points = checked_points([to_odom.apply(*p) for p in poses], None)
            path = path_from_points(points, self.params.settings.timing.speed)
        except ParameterError as exc:
            self.get_logger().warn(f"{what}: {exc}")
            return
        if self.goal is not None:
            self.goal.end = Pose(*to_odom.apply(*poses[-1]))
            self.goal.robot_tau = 0.0
        self._replan(path, what)

    def _duration(self) -> float:
        return getattr(self.path, "duration", None) or self.path.default_duration

    def _publish_path(self) -> None:
        line = self.path.polyline(self._duration(), PATH_SPACING, max_points=MAX_PATH_POSES)
        msg = PathMsg()
        msg.header.frame_id = self.frame
        msg.header.stamp = self.get_clock().now().to_msg()
        for (x, y), heading in zip(line, tangent_headings(line), strict=True):
            pose = PoseStamped()
            pose.header = msg.header
            pose.pose.position.x, pose.pose.position.y = float(x), float(y)
            pose.pose.orientation = yaw_quaternion(float(heading))
            msg.poses.append(pose)
        self.path_pub.publish(msg)


ManagedCarrot = managed(Carrot)


def main(args: list[str] | None = None) -> int:
    return run_node(Carrot, args)


def main_managed(args: list[str] | None = None) -> int:
    return run_node(ManagedCarrot, args)


if __name__ == "__main__":
    raise SystemExit(as_process(main))
