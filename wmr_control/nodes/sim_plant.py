"""``sim_plant``: the dynamic robot (eq. 1-6) as a ROS node.

Subscribes ``motor_voltage`` (sensor_msgs/JointState, effort = volts per wheel joint); publishes
``odom`` (nav_msgs/Odometry, ``odom`` -> ``base_link``, twist in ``base_link``) and
``joint_states`` (position, velocity, effort = wheel torque) at ``publish_rate``.

Time: by default the plant steps on a wall timer and stamps with ROS time: each state with
the ROS time of its instant, so stamps are monotonic and equal to when it is published (a stall
of the process makes simulated time slip, never the stamps; a stepped ROS clock re-anchors
them). The watchdog judges ``motor_voltage`` by when it arrived (steady clock), not by its
stamp. With
``publish_clock`` it owns ``/clock`` (simulated time, ``real_time_factor`` times wall speed);
with ``lockstep`` it advances one publish period only when the ``motor_voltage`` answering the
current step (stamped with its time) has arrived, as fast as the controllers allow.

``~/reset`` (std_srvs/Trigger) puts the robot back at its ``initial.*`` pose at rest; the
``slip.*`` parameters make the published wheel angles drift from the motion (wheel slip, for
wheel odometry); ``/diagnostics`` reports the publish rate, the watchdog, stalls and drops.

Wheels that slip (``contact.model: 1``): ``surface`` is the floor's friction map (patches of
``model.contact.parse_surface``, timed by the plant's own time), ``odom``'s twist is the
chassis' own (``linear.y`` its lateral velocity), so the wheels (``joint_states``) can turn
faster than the robot moves. ``publish_wheel_odom``: ``wheel_odom`` dead-reckoned from the
published wheel angles (``model.odometry.WheelOdometry``), for controllers closed on wheel
odometry alone (``wmr bringup --feedback wheel_odom``).
"""

from __future__ import annotations

import time
from types import SimpleNamespace

from geometry_msgs.msg import PoseWithCovarianceStamped, TransformStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from wmr_control.base.jit import load_blocks
from wmr_control.base.spec import ParameterError
from wmr_control.base.stop import as_process
from wmr_control.base.wheels import LEFT_JOINT, RIGHT_JOINT, WheelPair
from wmr_control.graph.health import WARN, Problem
from wmr_control.graph.node_settings import PlantRates, StartPose
from wmr_control.graph.validation import (
    InputChecks,
    Watchdog,
    frame_problem,
    stamp_problem,
    voltage_bound,
    wheel_values,
)
from wmr_control.model.contact import Patch, parse_surface, surface_text
from wmr_control.model.frames import Transform2D, map_to_odom
from wmr_control.model.odometry import OdometryParams, SlipParams, WheelOdometry, WheelSlip
from wmr_control.model.plant import DynamicPlant, Pose, slip_substeps
from wmr_control.model.robot import ContactParams, RobotParams
from wmr_control.model.sensors import NoiseParams, SensorNoise
from wmr_control.model.urdf import (
    JointOrigin,
    heading_rotation,
    joint_origins,
    robot_urdf,
    wheel_rotation,
)
from wmr_control.nodes.diagnostics import Diagnostics, dropped_values, watchdog_problem
from wmr_control.nodes.inputs import InputGuard, pose_msg_problem
from wmr_control.nodes.lifecycle import as_own, is_managed, managed, start
from wmr_control.nodes.messages import (
    DATA_QOS,
    LATCHED_QOS,
    WHEEL_JOINTS,
    light,
    light_reader,
    read_message,
    set_yaw,
    stamp_of,
    to_ns,
    yaw_of,
)
from wmr_control.nodes.parameters import (
    ROBOT_GROUPS,
    TF_FRAME_PREFIX,
    Extra,
    ParamBinding,
    frame_name,
    optional_frame_name,
    robot_of,
    tf_frame,
)
from wmr_control.nodes.spin import run_node
from wmr_control.storage.cdr import JointStateWriter, OdometryWriter, TFMessageWriter, clock_bytes

GROUPS = {**ROBOT_GROUPS, "contact": ContactParams, "rates": PlantRates, "initial": StartPose,
          "noise": NoiseParams, "slip": SlipParams, "odom": OdometryParams,
          "checks": InputChecks}
EXTRAS = {
    "surface": Extra("", "the floor's friction map, felt with contact.model 1: patches "
                     "'friction=MU [x=X0:X1] [y=Y0:Y1] [t=T0:T1]' separated by ';' (x, y in "
                     "odom_frame [m]; t in the plant's own time [s]: simulated seconds "
                     "integrated since the node started (or was configured), going on through "
                     "a reset; an end "
                     "left out is open), the last patch holding a wheel wins, contact.friction "
                     "elsewhere; '' none", parse_surface),
    "publish_wheel_odom": Extra(False, "publish wheel_odom: the pose dead-reckoned from the "
                                "published wheel angles (as diff_drive's, odom.* its "
                                "covariance), from initial.*, put where a reset or an "
                                "initialpose puts the robot (off where diff_drive runs: it "
                                "publishes wheel_odom); read at start", read_only=True),
    "publish_clock": Extra(False, "publish /clock (simulated time); read at start", read_only=True),
    "lockstep": Extra(False, "advance only when the controllers answered the step (implies "
                      "publish_clock); read at start", read_only=True),
    "odom_frame": Extra("odom", "frame of the odometry pose (REP-105)", frame_name),
    "base_frame": Extra("base_link", "robot body frame (REP-105)", frame_name),
    "tf_frame_prefix": TF_FRAME_PREFIX,
    "map_frame": Extra("", "with a name (map): broadcast map_frame -> odom_frame on "
                       "/tf_static, identity at start; an initialpose in map_frame moves it "
                       "so the robot is there in the map, its odometry going on (as "
                       "nav2_loopback_sim does); '' none; read at start", optional_frame_name,
                       read_only=True),
    "publish_tf": Extra(True, "broadcast odom_frame -> base_frame on /tf at every odom (as "
                        "diff_drive_controller's enable_odom_tf)"),
    "publish_robot_tf": Extra(True, "broadcast the wheel joints on /tf with every joint_states "
                              "and the fixed joints on /tf_static, from robot_description, so "
                              "the whole model has frames without robot_state_publisher (off "
                              "where one runs); read at start", read_only=True),
}
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)  # as tf2_ros's TransformBroadcaster
TF_STATIC_QOS = LATCHED_QOS  # as tf2_ros's StaticTransformBroadcaster: depth 1, latched
MAX_CATCH_UP = 50  # physics steps one timer tick may integrate; further behind, time slips
CLOCK_JUMP_NS = 50_000_000  # ROS time this far off the steady clock: the ROS clock was stepped
REPUBLISH_PERIOD = 0.25  # s of wall time between re-sends of an unanswered lockstep step
VARIANCE_FLOOR = 1e-12  # a simulated sensor is exact, but a zero covariance upsets filters
UNKNOWN_VARIANCE = 1e6  # z, roll, pitch of a planar robot


class SimPlant(Node):
    """The simulated robot: motor voltages in, odometry and wheel joint states out."""

    def __init__(self, held: bool = False, **kwargs) -> None:
        """``held``: wait for :meth:`release` before time starts (an in-process owner lets the
        rest of the graph connect first)."""
        load_blocks()  # the compiled blocks loaded now, not at the first sample
        super().__init__("sim_plant", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS, check=check_frames,
                                   on_apply=self._reconfigure, deferred=is_managed(self))
        self.owner_holds = held  # an owner releases time (held), else start or activate does
        start(self)

    def setup(self) -> None:
        """Publishers, subscriptions, timers and state from the parameters (a managed node's
        configure; ``nodes.lifecycle``)."""
        s = self.params.settings
        self.start = Pose(s.initial.x, s.initial.y, s.initial.theta)
        self.map_odom = Transform2D()  # map_frame -> odom_frame (with map_frame)
        self.plant = DynamicPlant(robot_of(s), 1.0 / s.rates.physics_rate, self.start,
                                  surface=s.surface)
        if s.surface:
            self._log_surface(s.surface, self.plant.robot)
        self.noise = SensorNoise(s.noise)
        self.slip = WheelSlip(s.slip)
        self.voltage = (0.0, 0.0)  # (right, left) [V], held until the next command
        self.guard = InputGuard(self)
        self.command_watch = Watchdog(s.checks.input_timeout)  # on arrival times
        self.stale_commands = 0  # ticks that applied 0 V because motor_voltage was stale
        self.slips = 0  # stalls after which simulated time slipped
        self.sim_ns = 0  # simulated time [ns]
        self.lockstep = s.lockstep
        self.owns_clock = s.publish_clock or s.lockstep
        self._ticks = 0
        held = self.owner_holds or is_managed(self)
        self.frozen = held  # hold() / release(): while frozen, time stands still
        self._hold_at: tuple[float, Future] | None = None  # hold_at()
        # the last step's clock, odom, joint_states (serialized) and wheel_odom, for re-sends
        self._last: tuple[bytes | None, bytes, bytes, Odometry | None] | None = None
        # The messages published at every step are written serialized (storage.cdr), their
        # frames, names and covariances laid out once (see _fix_fields), the numbers packed in.
        self._joint_writer = JointStateWriter(WHEEL_JOINTS, (True, True, True))
        self._fixed_for: tuple | None = None  # (settings, robot) the fixed fields are of
        self.odom_pub = self.create_publisher(Odometry, "odom", DATA_QOS)
        self.joint_pub = self.create_publisher(JointState, "joint_states", DATA_QOS)
        # publish_wheel_odom: the robot's own estimate, beside the truth
        self.wheel_odometry = WheelOdometry(*self._wheel_geometry(), _copy(self.start))
        self._wheel_odom_at: float | None = None  # plant time of its last increment
        self._wheel_odom_msg = Odometry()
        self.wheel_odom_pub = (self.create_publisher(Odometry, "wheel_odom", DATA_QOS)
                               if s.publish_wheel_odom else None)
        self.clock_pub = (self.create_publisher(Clock, "/clock", QoSProfile(depth=10))
                          if self.owns_clock else None)
        self.tf_pub = self.create_publisher(TFMessage, "/tf", TF_QOS)
        self.tf_static_pub = (self.create_publisher(TFMessage, "/tf_static", TF_STATIC_QOS)
                              if s.publish_robot_tf or s.map_frame else None)
        self.description_pub = self.create_publisher(String, "robot_description", LATCHED_QOS)
        self._publish_description()
        # In real time only the latest command counts: it is kept serialized as it arrives and
        # read at the next tick, so a flood of messages costs next to nothing (a validated,
        # deserialized message each would starve the integration). Lockstep reads each one.
        self._latest_command: tuple[bytes, int] | None = None  # (serialized, arrival)
        self._command_reader = light_reader(JointState)
        if self.lockstep:
            self.create_subscription(JointState, "motor_voltage",
                                     light(JointState, "motor_voltage", self._on_voltage,
                                           self.guard.reject, rclpy_stamp=False), DATA_QOS,
                                     raw=True)
        else:
            self.create_subscription(JointState, "motor_voltage", self._on_voltage_bytes,
                                     DATA_QOS, raw=True)
        self.create_subscription(PoseWithCovarianceStamped, "initialpose", self._on_initial_pose,
                                 DATA_QOS)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.resets = 0  # ~/reset calls served
        self._slips_reported = 0
        self.health = Diagnostics(self, "simulation", self._health, s.rates.publish_rate,
                                  now_ns=self._arrival_ns, rate_name="odom")
        self.timer = None
        if self.lockstep:
            self.create_timer(REPUBLISH_PERIOD, self._republish)
        if not held and not is_managed(self):
            self.release()
        mode = "lockstep" if self.lockstep else ("/clock" if self.owns_clock else "wall clock")
        self.get_logger().info(f"plant at {s.rates.physics_rate:g} Hz, publishing at "
                               f"{s.rates.publish_rate:g} Hz ({mode})")

    # Parameters -------------------------------------------------------------------------------

    @property
    def steps_per_publish(self) -> int:
        r = self.params.settings.rates
        return round(r.physics_rate / r.publish_rate)

    @property
    def sim_time(self) -> float:
        return self.sim_ns * 1e-9

    def _start_timer(self) -> None:
        r = self.params.settings.rates
        if self.timer is not None:
            self.destroy_timer(self.timer)
        self._speed = r.real_time_factor if self.owns_clock else 1.0
        # Simulated time follows the wall clock (times the speed) from here on, whatever the
        # timer's jitter: each tick integrates the steps that have ended, each with the latest
        # voltage, and publishes the state as soon as it reaches a publish instant.
        self._anchor()
        self.timer = self.create_timer(min(1.0 / r.physics_rate, 0.5 / r.publish_rate),
                                       self._tick)
        if not self.frozen:
            self._publish(self._stamp_ns())

    def _publish_description(self) -> None:
        """The URDF of the simulated robot (robot_state_publisher's robot_description), rooted
        at ``base_frame``, and its fixed joints on /tf_static."""
        s = self.params.settings
        self._chassis = s.chassis
        self._description_base = tf_frame(self, s.base_frame)  # a new prefix republishes too
        self._description_odom = tf_frame(self, s.odom_frame)  # map -> odom's child
        robot = robot_of(s)
        self.description_pub.publish(String(data=robot_urdf(robot, base=s.base_frame)))
        if self.tf_static_pub is not None:
            static = TFMessage()
            for joint in joint_origins(robot, s.base_frame) if s.publish_robot_tf else ():
                if not joint.axis_y:
                    static.transforms.append(self._joint_transform(joint))
            if s.map_frame:  # one static message holds all (a latched topic keeps the last)
                static.transforms.append(self._map_transform())
            stamp = (stamp_of(self.sim_ns) if self.owns_clock
                     else self.get_clock().now().to_msg())  # the graph's time, as every stamp
            for t in static.transforms:
                t.header.stamp = stamp
            self.tf_static_pub.publish(static)

    def _map_transform(self) -> TransformStamped:
        """``map_frame`` -> ``odom_frame``: ``map_odom``."""
        s = self.params.settings
        t = TransformStamped()
        t.header.frame_id = s.map_frame  # no prefix: one map for every robot (REP-105)
        t.child_frame_id = tf_frame(self, s.odom_frame)
        t.transform.translation.x, t.transform.translation.y = self.map_odom.x, self.map_odom.y
        set_yaw(t.transform.rotation, self.map_odom.yaw)
        return t

    def _joint_transform(self, joint: JointOrigin) -> TransformStamped:
        """A joint's transform, parent to child, at its origin (frames with the prefix)."""
        t = TransformStamped()
        t.header.frame_id = tf_frame(self, joint.parent)
        t.child_frame_id = tf_frame(self, joint.child)
        t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = (
            joint.xyz)
        t.transform.rotation.w = 1.0
        return t

    def _reconfigure(self, s: SimpleNamespace) -> None:
        """Apply accepted parameters: a new start pose resets the robot there."""
        if s.surface != self.plant.surface:
            self._log_surface(s.surface, robot_of(s))
        self.plant.reconfigure(robot_of(s), 1.0 / s.rates.physics_rate, surface=s.surface)
        self.wheel_odometry.r, self.wheel_odometry.b = self._wheel_geometry()
        if (s.chassis != self._chassis or tf_frame(self, s.base_frame) != self._description_base
                or tf_frame(self, s.odom_frame) != self._description_odom):
            self._publish_description()
        self.command_watch.timeout_ns = round(s.checks.input_timeout * 1e9)
        start = Pose(s.initial.x, s.initial.y, s.initial.theta)
        if start != self.start:
            self.start = start
            self._place(start)
        if s.noise != self.noise.params:
            self.noise = SensorNoise(s.noise)
        if s.slip != self.slip.params:
            self.slip = WheelSlip(s.slip)
        self.health.rate.configured = s.rates.publish_rate
        if not self.lockstep:
            self._start_timer()

    def _wheel_geometry(self) -> tuple[float, float]:
        """(wheel radius, track width) [m] of the wheel odometry: the robot's own."""
        c = self.params.settings.chassis
        return c.wheel_radius, c.track_width

    def _log_surface(self, surface: tuple[Patch, ...], robot: RobotParams) -> None:
        felt = "" if robot.contact.slips else " (felt only with contact.model 1)"
        count = f"{len(surface)} patch{'' if len(surface) == 1 else 'es'}"
        self.get_logger().info(f"surface: {count}{felt}"
                               + (f": {surface_text(surface)}" if surface else ""))

    def _place(self, pose: Pose, keep_angles: bool = False) -> None:
        """The robot put at ``pose`` at rest (a new start, a reset, an initialpose): a new
        plant on the same floor whose time goes on (the surface's timed patches), the wheel
        angles too with ``keep_angles``, and the wheel odometry put there."""
        old = self.plant
        self.plant = DynamicPlant(old.robot, old.dt, pose, surface=old.surface)
        st = self.plant.state
        st.time = old.state.time
        self._wheel_odom_at = None
        if keep_angles:  # the wheel odometry too: its next increment counts
            st.wheel_angle_r, st.wheel_angle_l = old.state.wheel_angle_r, old.state.wheel_angle_l
            self.wheel_odometry.pose = _copy(pose)
        else:  # new angles: it starts again from them
            self.wheel_odometry.reset(_copy(pose))

    def _anchor(self) -> None:
        """Simulated time now (``sim_ns``) is steady time now and, on the wall clock, ROS time
        now: the origin of the next instants and of their stamps."""
        self._wall_origin = time.monotonic_ns()
        self._ros_origin = self.get_clock().now().nanoseconds
        self._sim_origin = self.sim_ns

    def _arrival_ns(self) -> int:
        """When a message arrives: simulated time when this node owns /clock, else the steady
        clock (a stepped system clock cannot make an old command fresh)."""
        return self.sim_ns if self.owns_clock else time.monotonic_ns()

    # Data flow --------------------------------------------------------------------------------

    def hold(self) -> None:
        """Stop simulated time here (the owner of a run ends it; messages still flow)."""
        self.frozen = True

    def hold_at(self, end: float) -> Future:
        """Lockstep: hold time by itself once the state at ``end`` seconds (less 1 ns) is out;
        the future is done then (an in-process owner spins until it is)."""
        self._hold_at = (end - 1e-9, Future())
        if self.sim_time >= self._hold_at[0]:
            self.hold()
            self._hold_at[1].set_result(self.sim_ns)
        return self._hold_at[1]

    def release(self) -> None:
        """Start (or resume) simulated time and publish the current state (the owner that
        held it has let go: a managed plant's next activate resumes time by itself)."""
        self.owner_holds = False
        self.frozen = False
        if self.lockstep:
            self._publish(self.sim_ns)
        else:
            as_own(self, self._start_timer)

    def activated(self) -> None:
        """Managed: activate starts (or resumes) time, unless an owner holds it."""
        if not self.owner_holds:
            self.release()

    def halt(self) -> None:
        """Deactivate: 0 V on the motors, time held where it is (resumed by activate)."""
        self.voltage = (0.0, 0.0)
        self._latest_command = None
        self.hold()

    def _on_voltage_bytes(self, data: bytes) -> None:
        if not self.frozen:
            self._latest_command = (data, self._arrival_ns())

    def _take_command(self) -> None:
        """Real time: the latest command received since the last tick, if it is valid, is the
        voltage from now on; the watchdog counts from when it arrived."""
        if self._latest_command is None:
            return
        data, arrival = self._latest_command
        self._latest_command = None
        msg = read_message(data, JointState, rclpy_stamp=False, read=self._command_reader)
        if msg is None:  # bytes that are not a JointState (rmw checks the type, but still)
            self.guard.reject("motor_voltage", "not a sensor_msgs/JointState")
            return
        volts = self._valid_voltage(msg)
        if volts is not None:
            self.voltage = volts
            self.command_watch.feed(arrival)

    def _valid_voltage(self, msg: JointState) -> WheelPair | None:
        volts, problem = wheel_values(msg.name, msg.effort, "effort",
                                    voltage_bound(self.plant.robot), "V (the supply)")
        tolerance = self.params.settings.checks.stamp_tolerance
        if not self.guard.accept("motor_voltage", problem, stamp_problem(
                to_ns(msg.header.stamp), self._stamp_ns(), tolerance)):
            return None
        return volts

    def _on_voltage(self, msg: JointState) -> None:
        """Lockstep: the answer to the current step advances the simulation by one step."""
        if self.frozen:
            return
        volts = self._valid_voltage(msg)
        if volts is None:
            return
        if to_ns(msg.header.stamp) != self.sim_ns:
            return  # an answer to another (older) step
        self.voltage = volts
        span = self.steps_per_publish * self.plant.dt  # one publish period [s]
        self.plant.advance(*volts, span)
        self.sim_ns += round(span * 1e9)
        self._publish(self.sim_ns)
        if self._hold_at is not None and self.sim_time >= self._hold_at[0]:
            self.hold()  # the state at the end of the run is out
            self._hold_at[1].set_result(self.sim_ns)

    def _on_initial_pose(self, msg: PoseWithCovarianceStamped) -> None:
        """RViz's 2D Pose Estimate: the robot is put there at rest; the controllers carry on."""
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        problem = pose_msg_problem(msg.pose.pose)
        s = self.params.settings
        frame = tf_frame(self, s.odom_frame)
        in_map = bool(s.map_frame) and msg.header.frame_id == s.map_frame
        if not self.guard.accept("initialpose", problem, None if in_map else frame_problem(
                msg.header.frame_id, frame), stamp_problem(to_ns(msg.header.stamp),
                                                           self._stamp_ns(),
                                                           s.checks.stamp_tolerance)):
            return
        if in_map:  # the robot is there in the map: map -> odom moves, the robot does not
            st = self.plant.state.pose
            self.map_odom = map_to_odom((p.x, p.y, yaw_of(q)), (st.x, st.y, st.theta))
            self._publish_description()
            m = self.map_odom
            self.get_logger().info(f"initialpose in {msg.header.frame_id}: {s.map_frame} -> "
                                   f"{s.odom_frame} is now ({m.x:.3f}, {m.y:.3f}) m, "
                                   f"{m.yaw:.3f} rad")
            return
        try:  # within the bounds of initial.* (a pose the plant can integrate)
            start = StartPose(x=p.x, y=p.y, theta=yaw_of(q))
        except ParameterError as exc:
            self.guard.reject("initialpose", str(exc))
            return
        pose = Pose(start.x, start.y, start.theta)
        self._place(pose)
        self.get_logger().info(f"initialpose: robot placed at ({pose.x:.3f}, {pose.y:.3f}) m, "
                               f"{pose.theta:.3f} rad, at rest")

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        """``~/reset``: the robot back at its ``initial.*`` pose, at rest, no current, 0 V
        held until the next command; the wheel angles go on from where they are (an encoder
        does not reset when the robot is carried back)."""
        self._place(self.start, keep_angles=True)
        self.voltage = (0.0, 0.0)
        self.resets += 1
        p = self.start
        response.success = True
        response.message = (f"robot at ({p.x:g}, {p.y:g}) m, {p.theta:g} rad, at rest "
                            f"(reset {self.resets})")
        self.get_logger().info(f"~/reset: {response.message}")
        return response

    def _health(self, now_ns: int) -> tuple[list[Problem | None], dict[str, object]]:
        slipped = self.slips - self._slips_reported
        self._slips_reported = self.slips
        problems: list[Problem | None] = []
        if self.frozen:
            problems.append(Problem(WARN, "held: simulated time stands still"))
        elif self.lockstep:
            if not self.health.achieved:
                problems.append(Problem(WARN, "lockstep: waiting for motor_voltage"))
        else:
            problems.append(watchdog_problem("motor_voltage", self.command_watch, now_ns, WARN,
                                             "applying 0 V"))
            problems.append(self.health.rate_check())
        if slipped:
            problems.append(Problem(WARN, f"simulated time slipped {slipped} times (stalls)"))
        stale = not self.lockstep and self.command_watch.stale(now_ns)
        values = {"simulated time [s]": self.sim_time, "mode": (
            "lockstep" if self.lockstep else "/clock" if self.owns_clock else "wall clock"),
            "motor_voltage watchdog active": stale, "stale commands": self.stale_commands,
            "slips": self.slips, "resets": self.resets, **dropped_values(self.guard),
            **self._contact_values()}
        return problems, values

    def _contact_values(self) -> dict[str, object]:
        """The wheels on the floor: the slip energy, and where they slip each wheel's slip
        velocity (``DynamicPlant.wheel_slip``), the lateral velocity and the patches."""
        plant = self.plant
        values: dict[str, object] = {"slip energy [J]": plant.state.slip_energy}
        if plant.robot.contact.slips:
            slip = plant.wheel_slip
            values.update({"right wheel slip [m/s]": slip.right,
                           "left wheel slip [m/s]": slip.left,
                           "lateral velocity [m/s]": plant.body_twist[1],
                           "surface patches": len(plant.surface)})
        return values

    def _tick(self) -> None:
        if self.frozen:
            return
        self._take_command()
        step_ns = round(self.plant.dt * 1e9)
        if self.command_watch.stale(self._arrival_ns()) and self.voltage != (0.0, 0.0):
            # watchdog (cmd_vel_timeout of diff_drive_controller): no fresh command, no power
            self.voltage = (0.0, 0.0)
            self.stale_commands += 1
            self.get_logger().warn("motor_voltage is stale: applying 0 V until it returns",
                                   throttle_duration_sec=2.0)
        wall = time.monotonic_ns()
        if not self.owns_clock:
            jump = self.get_clock().now().nanoseconds - (self._ros_origin + wall
                                                         - self._wall_origin)
            if abs(jump) > CLOCK_JUMP_NS:
                self.get_logger().warn(f"the ROS clock was stepped by {jump * 1e-9:+.3f} s: "
                                       "stamps follow it from here on")
                self._anchor()
        target = self._sim_origin + (wall - self._wall_origin) * self._speed
        behind = target - self.sim_ns
        if behind > MAX_CATCH_UP * step_ns:
            # a stall (a frozen or starved process): simulated time slips by its length, and
            # the stamps go on from now, so the graph keeps trusting them
            self.slips += 1
            self.get_logger().warn(f"cannot keep up (stalled for {behind * 1e-9:.3g} s of "
                                   "simulated time): simulated time slips",
                                   throttle_duration_sec=5.0)
            self._anchor()
            return
        while self.sim_ns + step_ns <= target:
            self.plant.step(*self.voltage)
            self.sim_ns += step_ns
            self._ticks += 1
            if self._ticks % self.steps_per_publish == 0:
                self._publish(self._stamp_ns())

    def _stamp_ns(self) -> int:
        """The time the current state stands for: simulated time when this node owns /clock,
        else the ROS time of that instant."""
        if self.owns_clock:
            return self.sim_ns
        return self._ros_origin + round((self.sim_ns - self._sim_origin) / self._speed)

    def _publish(self, stamp_ns: int) -> None:
        """Publish the current state (and /clock when owned) stamped ``stamp_ns``."""
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        clock = None
        if self.clock_pub is not None:
            clock = clock_bytes(sec, nanosec)
            self.clock_pub.publish(clock)
        odom, joints, tf = self._messages(sec, nanosec)
        self.health.rate.count += 1
        self.odom_pub.publish(odom)
        self.joint_pub.publish(joints)
        wheel_odom = None
        if self.wheel_odom_pub is not None:
            wheel_odom = self._wheel_odom(stamp_ns, stamp_of(stamp_ns))
            self.wheel_odom_pub.publish(wheel_odom)
        if tf is not None:  # odom -> base_frame and the wheels, as switched on
            self.tf_pub.publish(tf)
        self._last = (clock, odom, joints, wheel_odom)

    def _republish(self) -> None:
        """Lockstep: re-send the unanswered step (late joiners, lost messages)."""
        if self._last is None or self.frozen:
            return
        clock, odom, joints, wheel_odom = self._last
        if clock is not None:
            self.clock_pub.publish(clock)
        self.odom_pub.publish(odom)
        self.joint_pub.publish(joints)
        if wheel_odom is not None:
            self.wheel_odom_pub.publish(wheel_odom)

    def _messages(self, sec: int, nanosec: int) -> tuple[bytes, bytes, bytes | None]:
        """The state as odom, joint_states and the transforms on /tf (None: none switched
        on), serialized and stamped (``sec``, ``nanosec``)."""
        s = self.params.settings
        st = self.plant.state
        x, y, theta = self.noise.pose(st.pose.x, st.pose.y, st.pose.theta)
        omega_r, omega_l = self.noise.wheel_speeds(self.plant.wheel_speeds)
        v, v_y, theta_dot = self.plant.sensed_twist(WheelPair(omega_r, omega_l))

        fixed = self._fixed_for
        if fixed is None or fixed[0] is not s or fixed[1] is not self.plant.robot:
            self._fix_fields(s)
        _, _, q_z, q_w = heading_rotation(theta)
        odom = self._odom_writer.pack(sec, nanosec, (x, y, 0.0, 0.0, 0.0, q_z, q_w),
                                      (v, v_y, 0.0, 0.0, 0.0, theta_dot))
        slip_r, slip_l = self.slip.sample()
        angles = self._angles = (st.wheel_angle_r + slip_r, st.wheel_angle_l + slip_l)
        torque_r, torque_l = self.plant.wheel_torques
        joints = self._joint_writer.pack(sec, nanosec, (angles[1], angles[0]),
                                         (omega_l, omega_r), (torque_l, torque_r))  # left first
        if self._tf_writer is None:
            return odom, joints, None
        transforms = [(sec, nanosec, x, y, 0.0, 0.0, 0.0, q_z, q_w)] * self._odom_tf
        for xyz, angle in zip(self._wheel_xyz, angles, strict=False):  # right, left
            transforms.append((sec, nanosec, *xyz, *wheel_rotation(angle)))
        return odom, joints, self._tf_writer.pack(transforms)

    def _fix_fields(self, s: SimpleNamespace) -> None:
        """The fields of the published messages that change only with the parameters: frames
        and covariances (laid out again whenever the settings or the robot are new objects: a
        comparison of their values at every step would cost more than it saves)."""
        odom_frame, base_frame = tf_frame(self, s.odom_frame), tf_frame(self, s.base_frame)
        n = s.noise
        c = self.plant.robot.chassis
        pos_var = max(n.position_std ** 2, VARIANCE_FLOOR)
        pose_covariance = _diagonal(pos_var, pos_var, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE,
                                    UNKNOWN_VARIANCE, max(n.heading_std ** 2, VARIANCE_FLOOR))
        wheel_var = 2 * n.wheel_speed_std ** 2
        # vy: a differential drive does not move sideways (the rigid plant: known to be 0,
        # not unknown; wheels that slip: the chassis' own, exact)
        twist_covariance = _diagonal(
            max((c.wheel_radius / 2) ** 2 * wheel_var, VARIANCE_FLOOR), VARIANCE_FLOOR,
            UNKNOWN_VARIANCE, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE,
            max((c.wheel_radius / c.track_width) ** 2 * wheel_var, VARIANCE_FLOOR))
        self._odom_writer = OdometryWriter(odom_frame, base_frame, pose_covariance,
                                           twist_covariance)
        # /tf: odom -> base_frame (odom's pose), then the wheels (right, left), turned at
        # every step (joint_states' positions)
        joints = {j.name: j for j in joint_origins(self.plant.robot, s.base_frame)}
        wheels = ([joints[name] for name in (RIGHT_JOINT, LEFT_JOINT)] if s.publish_robot_tf
                  else [])
        self._odom_tf = int(bool(s.publish_tf))
        self._wheel_xyz = [tuple(j.xyz) for j in wheels]
        frames = [(odom_frame, base_frame)] * self._odom_tf + [
            (tf_frame(self, j.parent), tf_frame(self, j.child)) for j in wheels]
        self._tf_writer = TFMessageWriter(frames) if frames else None
        wheel_odom = self._wheel_odom_msg
        wheel_odom.header.frame_id, wheel_odom.child_frame_id = odom_frame, base_frame
        wheel_odom.twist.covariance = twist_covariance  # the same wheels' speeds
        self._fixed_for = (s, self.plant.robot)

    def _wheel_odom(self, stamp_ns: int, stamp) -> Odometry:
        """``wheel_odom`` at ``stamp``: the wheel odometry moved by the wheel angles just
        published, its pose covariance from ``odom.*``; a re-send of the same state (after a
        parameter change) moves nothing and keeps the speeds it had."""
        o = self.wheel_odometry
        if self.plant.state.time != self._wheel_odom_at:
            o.update(stamp_ns, *self._angles)
            self._wheel_odom_at = self.plant.state.time
        msg = self._wheel_odom_msg
        msg.header.stamp = stamp
        pose = msg.pose.pose
        pose.position.x, pose.position.y = o.pose.x, o.pose.y
        set_yaw(pose.orientation, o.pose.theta)
        msg.pose.covariance = _diagonal(*o.pose_diagonal(self.params.settings.odom))
        msg.twist.twist.linear.x, msg.twist.twist.angular.z = o.v, o.omega
        return msg


def check_frames(s: SimpleNamespace) -> None:
    """The robot is whole (its groups agree: ``RobotParams``'s checks) and ``map_frame`` names
    no frame of the robot's own (no self-transform, no tf loop)."""
    robot = robot_of(s)
    if robot.contact.slips:  # its motors' sub-steps at this physics rate
        slip_substeps(robot, 1.0 / s.rates.physics_rate)
    if not s.map_frame:
        return
    own = {s.odom_frame, s.base_frame} | {j.child for j in joint_origins(robot_of(s),
                                                                         s.base_frame)}
    if s.map_frame in own:
        raise ParameterError(f"map_frame: '{s.map_frame}' is one of the robot's own frames "
                             f"({', '.join(sorted(own))})")


def odom_transform(odom: Odometry) -> TFMessage:
    """``odom_frame`` -> ``base_frame`` with the odometry's stamp and pose (tf2, REP-105): its
    header and rotation are odom's own (the same objects)."""
    t = TransformStamped()
    t.header = odom.header
    t.child_frame_id = odom.child_frame_id
    p = odom.pose.pose.position
    t.transform.translation.x, t.transform.translation.y = p.x, p.y
    t.transform.rotation = odom.pose.pose.orientation
    return TFMessage(transforms=[t])


def _copy(pose: Pose) -> Pose:
    return Pose(pose.x, pose.y, pose.theta)


def _diagonal(*values: float) -> list[float]:
    cov = [0.0] * 36
    for i, v in enumerate(values):
        cov[7 * i] = float(v)
    return cov


ManagedSimPlant = managed(SimPlant)


def main(args: list[str] | None = None) -> int:
    return run_node(SimPlant, args)


def main_managed(args: list[str] | None = None) -> int:
    return run_node(ManagedSimPlant, args)


if __name__ == "__main__":
    raise SystemExit(as_process(main))
