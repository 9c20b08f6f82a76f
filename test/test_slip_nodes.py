"""Wheels that slip on the ROS side: sim_plant's ``surface``, its odom twist from the chassis
and its ``wheel_odom``, and the tracking graph closed on wheel odometry
(``--feedback wheel_odom``). Everything in lockstep: deterministic, no sleeps."""

import math

import pytest
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from ros_helpers import spin_until
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from wmr_control.analysis.drift import bag_drift
from wmr_control.cli.main import main as wmr
from wmr_control.graph import launch_plan
from wmr_control.model.contact import parse_surface
from wmr_control.model.plant import P_PATCHES, DynamicPlant
from wmr_control.model.robot import RobotParams
from wmr_control.nodes.harness import run_bringup
from wmr_control.nodes.messages import DATA_QOS, pose_of, to_ns, wheel_msg
from wmr_control.nodes.sim_plant import ManagedSimPlant, SimPlant
from wmr_control.storage.bag import MessageStream

SLIP = RobotParams().replace({"contact.model": 1})
SLIPPING = [Parameter("contact.model", value=1)]
ICE = "friction=0 x=-1:1 y=-1:1"  # under the robot at the origin
STEP = 0.005  # sim_plant's default step and publish period [s]


class Driven:
    """sim_plant in lockstep, each of its steps before :meth:`run_until`'s end answered by a
    probe with ``volts`` (right, left), so time stops there; the probe keeps every ``odom``,
    ``joint_states`` and ``wheel_odom``."""

    def __init__(self, context, params=(), volts=(12.0, 12.0), cls=SimPlant):
        self.volts = volts
        self.until_ns = 0
        self.plant = cls(context=context, parameter_overrides=[
            Parameter("lockstep", value=True), *params])
        self.probe = rclpy.create_node("probe", context=context)
        self.odom, self.joints, self.wheel_odom = [], [], []
        self._voltage = self.probe.create_publisher(JointState, "motor_voltage", DATA_QOS)
        self.probe.create_subscription(Odometry, "odom", self._answer, DATA_QOS)
        self.probe.create_subscription(JointState, "joint_states", self.joints.append, DATA_QOS)
        self.probe.create_subscription(Odometry, "wheel_odom", self.wheel_odom.append, DATA_QOS)
        self.ex = SingleThreadedExecutor(context=context)
        self.ex.add_node(self.plant)
        self.ex.add_node(self.probe)

    def _answer(self, msg):
        self.odom.append(msg)
        if to_ns(msg.header.stamp) < self.until_ns:
            self._voltage.publish(wheel_msg(msg.header.stamp, effort=self.volts))

    def run_until(self, t):
        """Spin until the state at ``t`` [s] has reached the probe (unanswered)."""
        self.until_ns = round(t * 1e9)
        if self.odom:  # the step time stopped at
            self._answer(self.odom.pop())
        assert spin_until(self.ex, self._arrived, timeout=60.0)

    def _arrived(self):
        """Every message of the step time stopped at is here."""
        lists = [self.odom, self.joints] + [self.wheel_odom] * bool(self.plant.wheel_odom_pub)
        return self.plant.sim_ns == self.until_ns and all(
            got and to_ns(got[-1].header.stamp) == self.until_ns for got in lists)

    def close(self):
        for node in (self.plant, self.probe):
            self.ex.remove_node(node)
            node.destroy_node()
        self.ex.shutdown()


def no_load_wheel_speed(robot, volts):
    """Steady speed [rad/s] of a wheel that drives nothing: K_t i = b_m w + tau_c, R i = u_a -
    K_e w (u_a: the command less the dead zone), at the wheel (/ N)."""
    m = robot.motor
    drive = m.torque_constant * (volts - m.dead_zone) / m.armature_resistance
    damping = m.viscous_friction + m.torque_constant * m.back_emf_constant / m.armature_resistance
    return (drive - m.coulomb_friction) / damping / m.gear_ratio


# sim_plant's surface -----------------------------------------------------------------------

def test_on_ice_the_wheels_spin_while_the_robot_stays_and_the_wheel_odometry_runs_off(context):
    run = Driven(context, [*SLIPPING, Parameter("surface", value=ICE),
                           Parameter("publish_wheel_odom", value=True)])
    try:
        run.run_until(0.5)
        odom, joints, wheel = run.odom[-1], run.joints[-1], run.wheel_odom[-1]
        speed = no_load_wheel_speed(SLIP, 12.0)  # 2.10 rad/s
        assert list(joints.velocity) == pytest.approx([speed, speed], rel=1e-3)
        p = odom.pose.pose.position
        assert math.hypot(p.x, p.y) < 1e-9 and abs(odom.twist.twist.linear.x) < 1e-9
        # the dead reckoning believes the wheels: r times the angle turned, straight on
        r = SLIP.chassis.wheel_radius
        assert to_ns(wheel.header.stamp) == to_ns(odom.header.stamp)
        assert wheel.pose.pose.position.x == pytest.approx(r * joints.position[0], rel=1e-9)
        assert wheel.pose.pose.position.x > 0.09 and abs(wheel.pose.pose.position.y) < 1e-12
        assert (wheel.header.frame_id, wheel.child_frame_id) == ("odom", "base_link")
        values = {kv.key: kv.value for kv in run.plant.health.status().values}
        assert float(values["right wheel slip [m/s]"]) == pytest.approx(r * speed, rel=1e-3)
        assert float(values["slip energy [J]"]) == 0.0  # no friction, no work against it
        assert values["surface patches"] == "1"
    finally:
        run.close()


def test_the_same_voltages_on_the_default_floor_move_the_robot(context):
    run = Driven(context, SLIPPING)
    try:
        run.run_until(0.5)
        p = run.odom[-1].pose.pose.position
        # it drives off, its wheels rolling (the slip of traction: a few per mille)
        assert p.x > 0.05
        assert p.x == pytest.approx(SLIP.chassis.wheel_radius * run.joints[-1].position[0],
                                    rel=0.01)
        values = {kv.key: kv.value for kv in run.plant.health.status().values}
        assert float(values["slip energy [J]"]) > 0.0
        assert run.wheel_odom == []  # publish_wheel_odom is off by default
    finally:
        run.close()


def test_a_timed_patch_follows_the_plants_own_time_through_a_reset(context):
    """Ice from 0.2 s of plant time on: the robot drives, then coasts at the speed it had
    (no force), its wheels spinning up; a reset puts it back but not its time: still ice. The
    wheel odometry is put back with it and counts the wheels' turns from there."""
    run = Driven(context, [*SLIPPING, Parameter("surface", value="friction=0 t=0.2:"),
                           Parameter("publish_wheel_odom", value=True)])
    try:
        run.run_until(0.2)
        v = run.odom[-1].twist.twist.linear.x
        assert v > 0.05
        run.run_until(0.4)
        assert run.odom[-1].twist.twist.linear.x == pytest.approx(v, rel=1e-9)
        assert run.joints[-1].velocity[0] == pytest.approx(no_load_wheel_speed(SLIP, 12.0),
                                                           rel=1e-3)
        reset = run.probe.create_client(Trigger, "/sim_plant/reset")
        assert spin_until(run.ex, reset.service_is_ready)
        future = reset.call_async(Trigger.Request())
        assert spin_until(run.ex, future.done) and future.result().success
        assert run.plant.plant.state.time == pytest.approx(0.4)
        turned = run.joints[-1].position[0]
        run.run_until(0.6)
        p = run.odom[-1].pose.pose.position
        assert math.hypot(p.x, p.y) < 1e-9  # back at the start, and it stays on the ice
        wheel = run.wheel_odom[-1].pose.pose.position
        r = SLIP.chassis.wheel_radius
        assert (wheel.x, wheel.y) == pytest.approx(
            (r * (run.joints[-1].position[0] - turned), 0.0), abs=1e-12)
    finally:
        run.close()


def test_a_bad_surface_is_refused_with_the_parsers_reason_and_nothing_changes(context):
    plant = SimPlant(context=context, parameter_overrides=[*SLIPPING,
                                                           Parameter("surface", value=ICE)])
    try:
        before = plant.plant.surface
        assert before == parse_surface(ICE)
        result = plant.set_parameters_atomically([
            Parameter("contact.friction", value=0.3),
            Parameter("surface", value="friction=0.2 x=1")])
        assert not result.successful
        assert result.reason == ("surface: surface patch 'friction=0.2 x=1': x is a range "
                                 "LOW:HIGH, got '1'")
        assert plant.plant.surface is before and plant.plant.robot.contact.friction == 0.8
        assert plant.get_parameter("surface").value == ICE
        assert plant.get_parameter("contact.friction").value == 0.8
        for bad, words in (("friction=5", "from 0 to 3"), ("x=0:1", "friction=MU is required"),
                           ("friction=0.1 x=2:1", "non-empty")):
            result = plant.set_parameters([Parameter("surface", value=bad)])[0]
            assert not result.successful and words in result.reason, result.reason
        assert plant.plant.surface is before
        # a good one applies at once, to the plant's parameters
        assert plant.set_parameters([Parameter("surface", value="friction=0.3; friction=0.1 "
                                               "t=5:6")])[0].successful
        assert len(plant.plant.surface) == 2 and plant.plant.params[P_PATCHES] == 2
        assert plant.set_parameters([Parameter("surface", value="")])[0].successful
        assert plant.plant.surface == () and plant.plant.params[P_PATCHES] == 0
    finally:
        plant.destroy_node()


def test_a_managed_plant_takes_a_surface_in_every_state(context):
    plant = ManagedSimPlant(context=context, parameter_overrides=SLIPPING)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(plant)
    try:
        assert plant.set_parameters([Parameter("surface", value=ICE)])[0].successful
        assert plant.trigger_configure() == TransitionCallbackReturn.SUCCESS  # setup() reads it
        assert plant.plant.surface == parse_surface(ICE)
        assert plant.set_parameters([Parameter("surface", value="friction=0.5")])[0].successful
        assert plant.plant.surface == parse_surface("friction=0.5")  # inactive
        assert plant.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert plant.set_parameters([Parameter("surface", value=ICE)])[0].successful
        assert plant.plant.surface == parse_surface(ICE)  # active
        refused = plant.set_parameters([Parameter("surface", value="ice")])[0]
        assert not refused.successful and "expected friction=MU" in refused.reason
        assert plant.trigger_deactivate() == plant.trigger_cleanup() == (
            TransitionCallbackReturn.SUCCESS)
    finally:
        ex.remove_node(plant)
        plant.destroy_node()
        ex.shutdown()


# The odom twist ------------------------------------------------------------------------------

def test_in_a_slipping_left_turn_the_axle_slides_outward(context):
    """Constant 36 V right, 18 V left: the odom twist is the core plant's body twist, step for
    step, and its v_y (negative: to the right, out of the turn) is what the linear tyres need
    for the centripetal force at steady state: M omega v_x = C_a (-v_y) sum_j 1 / v_xj."""
    volts = (36.0, 18.0)
    run = Driven(context, SLIPPING, volts)
    try:
        run.run_until(2.0)
        odom = run.odom[-1]
        core = DynamicPlant(SLIP, STEP)
        for _ in range(round(to_ns(odom.header.stamp) * 1e-9 / STEP)):
            core.step(*volts)
        v_x, v_y, omega = core.body_twist
        t = odom.twist.twist
        assert (t.linear.x, t.linear.y, t.angular.z) == pytest.approx((v_x, v_y, omega),
                                                                      abs=1e-12)
        pose = pose_of(odom)
        assert (pose.x, pose.y) == pytest.approx((core.state.pose.x, core.state.pose.y),
                                                 abs=1e-12)
        half = SLIP.chassis.track_width / 2
        c_a = SLIP.contact.cornering_stiffness * SLIP.wheel_load()
        steady = -SLIP.chassis.mass * omega * v_x / (
            c_a * (1 / (v_x + half * omega) + 1 / (v_x - half * omega)))
        assert omega > 0.5 and v_y < -5e-4
        assert v_y == pytest.approx(steady, rel=0.01)
        values = {kv.key: kv.value for kv in run.plant.health.status().values}
        assert float(values["lateral velocity [m/s]"]) == pytest.approx(v_y, rel=1e-3)
        assert float(values["right wheel slip [m/s]"]) > 0  # driving: the wheels lead
    finally:
        run.close()


def test_the_rigid_odom_has_no_lateral_velocity_and_no_slip_values(context):
    run = Driven(context, (), (36.0, 18.0))
    try:
        run.run_until(0.5)
        assert run.odom[-1].twist.twist.linear.y == 0.0
        assert run.odom[-1].twist.twist.angular.z > 0.1
        values = {kv.key: kv.value for kv in run.plant.health.status().values}
        assert values["slip energy [J]"] == "0" and "right wheel slip [m/s]" not in values
    finally:
        run.close()


def test_the_wheel_slip_of_the_core_plant():
    """``DynamicPlant.wheel_slip``: 0 when rigid; on ice, the whole surface speed."""
    rigid = DynamicPlant(RobotParams(), STEP)
    ice = DynamicPlant(SLIP, STEP, surface=parse_surface("friction=0"))
    for _ in range(100):
        rigid.step(24.0, 12.0)
        ice.step(24.0, 12.0)
    assert rigid.wheel_slip == (0.0, 0.0)
    r = SLIP.chassis.wheel_radius
    assert ice.wheel_slip == pytest.approx((r * ice.wheel_speeds.right,
                                            r * ice.wheel_speeds.left), abs=1e-12)


# The loop closed on wheel odometry -----------------------------------------------------------

def _final_poses(bag):
    """The last pose of ``odom`` and of ``wheel_odom`` in ``bag``."""
    last = {}
    for topic, _, _, _, msg in MessageStream(bag, ["/odom", "/wheel_odom"]):
        last[topic] = msg.pose.pose.position
    return last["/odom"], last["/wheel_odom"]


@pytest.fixture(scope="module")
def closed_on_wheel_odom(tmp_path_factory):
    """6 s of the lemniscate closed on wheel_odom, rigid and with 1 s of ice from 2 s on
    (``surface`` from a params file, as a user gives it), each recorded."""
    d = tmp_path_factory.mktemp("wheel_odom")
    params = d / "ice.yaml"
    params.write_text('sim_plant:\n  ros__parameters:\n    surface: "friction=0 t=2:3"\n')
    runs = {}
    for name, values in (("rigid", {}), ("slip", {"contact.model": 1})):
        bag = d / name
        result = run_bringup("lemniscate", 6.0, values, lockstep=True, feedback="wheel_odom",
                             record={"output": str(bag)},
                             args=["--ros-args", "--params-file", str(params)])
        runs[name] = (result, bag)
    return runs


def test_a_lockstep_loop_closed_on_wheel_odometry_drifts_only_where_the_wheels_slip(
        closed_on_wheel_odom):
    drift = {}
    for name, (result, bag) in closed_on_wheel_odom.items():
        assert len(result.series["t"]) == 1201 and not result.interrupted  # the run completed
        drift[name] = bag_drift(bag)
        assert drift[name]["wheel_odom_samples"] == 1201
    # rigid: the dead reckoning is the plant's own arc (measured 8e-14 m); on ice it runs
    # off with the wheels (measured 0.043 m)
    assert drift["rigid"]["wheel_odom_drift_max_m"] < 1e-9
    assert drift["slip"]["wheel_odom_drift_max_m"] > 0.02
    # the controllers followed wheel_odom: where it believes the robot is at the end, the
    # rigid run's robot really is (measured 1e-7 m); the truth is off by the drift (0.04 m)
    rigid_truth, _ = _final_poses(closed_on_wheel_odom["rigid"][1])
    slip_truth, slip_wheel = _final_poses(closed_on_wheel_odom["slip"][1])
    believed = math.hypot(slip_wheel.x - rigid_truth.x, slip_wheel.y - rigid_truth.y)
    real = math.hypot(slip_truth.x - rigid_truth.x, slip_truth.y - rigid_truth.y)
    assert believed < 1e-3 and real > 0.02
    # and its errors (fbl's, against wheel_odom) stayed small while the truth left the path
    slip = closed_on_wheel_odom["slip"][0].series
    assert max(abs(slip["e_l"])) < 1e-3


# Launch plan and command line -------------------------------------------------------------------

def test_the_launch_plan_remaps_the_controllers_odom_to_wheel_odom():
    plan = {n.name: n for n in launch_plan.plan({"feedback": "wheel_odom",
                                                 "namespace": "robot1", "lockstep": "true"},
                                                "/share")}
    for name in ("carrot", "fbl_controller"):
        assert plan[name].remappings == (("/clock", "/robot1/clock"), ("odom", "wheel_odom"))
    for name in ("sim_plant", "pid_controller", "markers"):
        assert plan[name].remappings == (("/clock", "/robot1/clock"),)
    assert plan["sim_plant"].parameters[-1]["publish_wheel_odom"] is True
    default = {n.name: n for n in launch_plan.plan({}, "/share")}
    assert all(n.remappings == () for n in default.values())
    assert "publish_wheel_odom" not in default["sim_plant"].parameters[-1]
    with pytest.raises(launch_plan.LaunchArgumentError, match="feedback: expected one of"):
        launch_plan.plan({"feedback": "odom"}, "/share")  # the topic's name is not the choice
    with pytest.raises(launch_plan.LaunchArgumentError, match="needs the tracking graph"):
        launch_plan.plan({"feedback": "wheel_odom", "base": "true"}, "/share")


def test_the_launch_file_hands_them_to_its_nodes(monkeypatch):
    from test_ros_way import launched_nodes

    _, nodes = launched_nodes(monkeypatch, {"feedback": "wheel_odom"})
    assert {name: kw["remappings"] for name, kw in nodes.items()} == {
        name: [["odom", "wheel_odom"]] if name in ("carrot", "fbl_controller") else []
        for name in launch_plan.NODES}
    assert nodes["sim_plant"]["parameters"][-1]["publish_wheel_odom"] is True


def test_bringup_refuses_feedback_with_the_base(capsys):
    assert wmr(["bringup", "--base", "--feedback", "wheel_odom"]) == 2
    assert "--feedback would do nothing with --base" in capsys.readouterr().err


def test_the_lockstep_graph_on_a_slipping_floor_is_the_batch_run(capsys):
    """One implementation: ``wmr bringup --lockstep --surface`` (sim_plant's ``surface`` from
    the command line) and the compiled batch loop on the same floor (``--surface``, a timed
    fault at mu 0 from 1 s to 1.5 s) give the same run, column by column: the pose to 1e-9, the
    wheel speeds to 1e-7 rad/s and the voltages to 1e-5 V (the carrot's samples differ in their
    last bits between the node and the batch's vectorised sampling, and the wheels ringing on
    the ice amplify that)."""
    from wmr_control.paths.reference import make_path
    from wmr_control.sim.config import loop_config
    from wmr_control.sim.loop import run_closed_loop

    values = {"contact.model": 1, "contact.friction": 0.3}
    fault = "friction=0 t=1:1.5"
    graph = run_bringup("mixed", 3.0, values, lockstep=True, surface=fault).series
    batch = run_closed_loop(make_path("mixed"), loop_config(values, surface=parse_surface(fault)),
                            3.0).series
    assert len(graph["t"]) == len(batch["t"]) == 601
    bounds = {"x": 1e-9, "y": 1e-9, "theta": 1e-9, "omega_r": 1e-7, "omega_l": 1e-7,
              "u_r": 1e-5, "u_l": 1e-5}  # measured 7e-11 m, 1.4e-10 rad, 2.7e-8 rad/s, 6.8e-7 V
    for column, bound in bounds.items():
        assert max(abs(graph[column] - batch[column])) < bound, column
    # the fault was felt: the wheels ran away from the robot on the ice
    rigid = run_closed_loop(make_path("mixed"), loop_config(values), 3.0).series
    assert max(abs(rigid["omega_r"] - batch["omega_r"])) > 0.1
    # and the command line routes it to sim_plant, refusing it on wheels that do not slip
    assert wmr(["bringup", "--lockstep", "--duration", "0.5", "--surface", fault]) == 2
    assert "--surface would do nothing" in capsys.readouterr().err
    assert wmr(["bringup", "--base", "--lockstep", "--duration", "0.5", "--surface", fault]) == 2
    assert "--surface would do nothing" in capsys.readouterr().err
