"""Bad input, stale data and faults: drops with a reason, zero commands, recovery, no NaN."""


import signal

import numpy as np
import pytest
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from ros_helpers import Graph, spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from wmr_control.analysis.metrics import tracking_metrics
from wmr_control.base.spec import ParameterError
from wmr_control.model.sensors import NoiseParams
from wmr_control.nodes.fbl_controller import FblController
from wmr_control.nodes.messages import carrot_msg, stamp_of, to_ns, wheel_msg, yaw_quaternion
from wmr_control.nodes.pid_controller import PidController
from wmr_control.paths.reference import CarrotPoint, make_path
from wmr_control.sim.config import Faults, loop_config
from wmr_control.sim.loop import run_closed_loop
from wmr_control.storage.params_files import read_ros_params

# Batch fault runs ---------------------------------------------------------------------------

NOMINAL = loop_config({}).robot


@pytest.mark.parametrize("faults, bound_m", [
    (Faults(drop_share=0.1, seed=3), 1.1e-3),
    (Faults(noise=NoiseParams(position_std=0.005, heading_std=0.01, wheel_speed_std=0.05,
                              seed=4)), 2.3e-3),
    (Faults(plant={"chassis.mass": 1.5 * NOMINAL.chassis.mass,
                   "chassis.inertia": 1.5 * NOMINAL.chassis.inertia}), 1.1e-3),
])
def test_disturbed_runs_keep_tracking(faults, bound_m):
    """RMS cross-track over 12 s of the mixed path within ~25 % of what each measures (0.89,
    1.80, 0.88 mm; healthy 0.88 mm; README over 40 s). The noisy run was 2.61 mm with the
    references scaled as one: the catch-up's bound clips the noise on e_l both ways alike."""
    config = loop_config({})
    s = run_closed_loop(make_path("mixed"), config, 12.0, faults=faults).series
    assert all(np.all(np.isfinite(v)) for v in s.values())
    m = tracking_metrics(s, config.robot, config.fbl.wheel_speed_limit)
    assert m["cross_track_rms_m"] < bound_m


def test_a_dead_motor_gives_no_nan_and_stays_in_limits():
    config = loop_config({})
    s = run_closed_loop(make_path("mixed"), config, 12.0, faults=Faults(dead_motor="right")).series
    assert all(np.all(np.isfinite(v)) for v in s.values())
    # the controller asks for all it may of the dead wheel (its reference on the 8 rad/s
    # limit), which is only dragged along by the healthy one
    assert np.max(np.abs(s["omega_r_ref"])) == pytest.approx(8.0)
    assert np.max(np.abs(s["omega_l_ref"])) <= 8.0
    assert np.max(np.abs(s["omega_r"])) < 0.5
    # the dead side gets 0 V: its current is only what its back-EMF drives through R_a
    m = NOMINAL.motor
    generated = -m.back_emf_constant * m.gear_ratio * s["omega_r"] / m.armature_resistance
    assert np.max(np.abs(s["i_r"] - generated)[s["t"] > 0.1]) < 0.05


def test_fault_settings_are_checked():
    with pytest.raises(ParameterError, match="dead_motor"):
        Faults(dead_motor="both")
    with pytest.raises(ParameterError, match="drop_share"):
        Faults(drop_share=1.5)
    for latency in (-1, 1.5, 1001):  # whole periods, bounded
        with pytest.raises(ParameterError, match="latency"):
            Faults(latency=latency)


def test_malformed_params_file_names_the_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    chassis:\n      mass: [80\n")
    with pytest.raises(ParameterError, match="line"):
        read_ros_params(bad)


# Bad messages -------------------------------------------------------------------------------

def pid_rig(context, **overrides):
    pid = PidController(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in overrides.items()])
    feeder = rclpy.create_node("feeder", context=context)
    volts = []
    feeder.create_subscription(JointState, "motor_voltage", volts.append, 10)
    ref_pub = feeder.create_publisher(JointState, "wheel_speed_ref", 10)
    js_pub = feeder.create_publisher(JointState, "joint_states", 10)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(pid)
    ex.add_node(feeder)
    assert spin_until(ex, lambda: ref_pub.get_subscription_count() > 0
                      and js_pub.get_subscription_count() > 0
                      and pid.voltage_pub.get_subscription_count() > 0)  # discovered
    return pid, feeder, ex, volts, ref_pub, js_pub


def test_pid_drops_bad_samples_and_says_why(context):
    pid, feeder, ex, volts, ref_pub, js_pub = pid_rig(context)
    try:
        now = feeder.get_clock().now()
        js_pub.publish(wheel_msg(now.to_msg(), velocity=(1.0, 1.0)))
        assert spin_until(ex, lambda: pid.measured is not None)
        bad = [
            wheel_msg(now.to_msg(), velocity=(float("nan"), 1.0)),  # NaN
            wheel_msg(now.to_msg(), velocity=(float("inf"), 1.0)),  # infinite
            JointState(name=["left_wheel_joint"], velocity=[1.0]),  # a joint missing
            JointState(name=["left_wheel_joint", "right_wheel_joint"], velocity=[1.0]),  # length
            wheel_msg(stamp_of(now.nanoseconds + 5_000_000_000), velocity=(2.0, 2.0)),  # future
            wheel_msg(stamp_of(now.nanoseconds - 5_000_000_000), velocity=(2.0, 2.0)),  # past
        ]
        for msg in bad:
            ref_pub.publish(msg)
        assert spin_until(ex, lambda: pid.guard.dropped.get("wheel_speed_ref", 0) == len(bad))
        good = feeder.get_clock().now().to_msg()
        ref_pub.publish(wheel_msg(good, velocity=(2.0, 2.0)))
        # answers come in order: had a bad sample been answered, its command would come first
        assert spin_until(ex, lambda: len(volts) >= 1)
        assert [v.header.stamp for v in volts] == [good]  # nothing computed from the bad ones
        assert all(np.isfinite(volts[0].effort)) and volts[0].effort[0] > 0
    finally:
        pid.destroy_node()
        feeder.destroy_node()


def test_fbl_drops_wrong_frames_and_broken_poses(context):
    fbl = FblController(context=context)
    feeder = rclpy.create_node("feeder", context=context)
    refs = []
    feeder.create_subscription(JointState, "wheel_speed_ref", refs.append, 10)
    odom_pub = feeder.create_publisher(Odometry, "odom", 10)
    carrot_pub = feeder.create_publisher(Odometry, "carrot", 10)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(fbl)
    ex.add_node(feeder)
    try:
        assert spin_until(ex, lambda: odom_pub.get_subscription_count() > 0
                          and carrot_pub.get_subscription_count() > 0)
        stamp = feeder.get_clock().now().to_msg()
        carrot_pub.publish(carrot_msg(stamp, "map", CarrotPoint(0, 1.0, 0.0, 0.3, 0.0)))
        odd = Odometry()
        odd.header.stamp, odd.header.frame_id = stamp, "odom"
        odd.pose.pose.orientation.w = 2.0  # not a unit quaternion
        nan = Odometry()
        nan.header.stamp, nan.header.frame_id = stamp, "odom"
        nan.pose.pose.position.x = float("nan")
        nan.pose.pose.orientation = yaw_quaternion(0.0)
        odom_pub.publish(odd)
        odom_pub.publish(nan)
        assert spin_until(ex, lambda: fbl.guard.dropped.get("odom", 0) == 2
                          and fbl.guard.dropped.get("carrot", 0) == 1)
        assert fbl.carrot is None and refs == []
    finally:
        fbl.destroy_node()
        feeder.destroy_node()


# Watchdogs in simulated time ----------------------------------------------------------------

def test_pid_watchdog_zeroes_and_recovers_in_simulated_time(context):
    pid, feeder, ex, volts, ref_pub, js_pub = pid_rig(context, use_sim_time=True)
    clock_pub = feeder.create_publisher(Clock, "/clock", 10)
    try:
        def at(t):  # simulated time t, once the PID's clock has it
            clock_pub.publish(Clock(clock=stamp_of(round(t * 1e9))))
            assert spin_until(ex, lambda: pid.get_clock().now().nanoseconds >= round(t * 1e9))

        t = 10.0
        for _ in range(20):  # a healthy stream: 100 ms of simulated time
            at(t)
            js_pub.publish(wheel_msg(stamp_of(round(t * 1e9)), velocity=(0.0, 0.0)))
            ref_pub.publish(wheel_msg(stamp_of(round(t * 1e9)), velocity=(3.0, 3.0)))
            t += 0.005
        assert spin_until(ex, lambda: volts and volts[-1].effort[0] > 0)
        last_good = t
        while t < last_good + 0.5:  # references stop; simulated time goes on
            at(t)
            t += 0.02
        zero = [v for v in volts if v.effort[0] == 0.0 and v.effort[1] == 0.0]
        assert zero, "no 0 V command after the references went stale"
        first_zero = zero[0].header.stamp.sec + zero[0].header.stamp.nanosec * 1e-9
        timeout = pid.params.settings.checks.input_timeout
        assert last_good < first_zero <= last_good + timeout + 0.5 * timeout + 0.03
        assert pid.stale_count > 0
        volts.clear()
        for _ in range(5):  # fresh data: it recovers by itself
            at(t)
            js_pub.publish(wheel_msg(stamp_of(round(t * 1e9)), velocity=(0.0, 0.0)))
            ref_pub.publish(wheel_msg(stamp_of(round(t * 1e9)), velocity=(3.0, 3.0)))
            t += 0.005
        assert spin_until(ex, lambda: any(v.effort[0] > 0 for v in volts))
    finally:
        pid.destroy_node()
        feeder.destroy_node()


@pytest.mark.realtime
def test_killed_controller_cuts_the_motors_and_the_loop_recovers(context):
    """In real time: pid_controller disappears, sim_plant's watchdog applies 0 V and the robot
    falls behind; a new one takes over and the robot is back within 6 cm of the carrot (it
    tracks 5 cm = rho behind it; README: back within 6 cm after a 2 s kill). sim_plant spins
    on its own thread, as in its own process (ros_helpers.Graph)."""
    graph = Graph(context, trajectory="circle")
    plant = graph.plant

    def behind() -> float:
        c = graph.carrot.sample(graph.carrot.get_clock().now().nanoseconds)
        p = plant.plant.state.pose
        return float(np.hypot(c.x - p.x, c.y - p.y))

    try:
        assert graph.spin(until=lambda: plant.voltage != (0.0, 0.0) and behind() < 0.06,
                          timeout=10.0)
        old = graph.pid
        graph.ex.remove_node(old)
        old.destroy_node()  # killed
        assert graph.spin(until=lambda: plant.voltage == (0.0, 0.0), timeout=1.0)
        assert plant.stale_commands > 0
        assert graph.spin(until=lambda: behind() > 0.2)  # it fell behind the carrot
        graph.pid = PidController(context=context)
        graph.ex.add_node(graph.pid)
        # caught up again: the gap closes at the catch-up rate, half the headroom the circle's
        # outer wheel leaves (0.12 m/s)
        assert graph.spin(until=lambda: behind() < 0.06, timeout=20.0)
    finally:
        graph.close()


def test_sim_plant_refuses_a_bad_voltage_and_warns(context, processes):
    """In a subprocess, so the warning it logs can be read: the bad command is dropped with its
    reason and the plant keeps applying the last good one. The command watchdog is set to 5 s:
    it is not what is tested, and a stalled process (a loaded machine) must not fire it."""

    proc = processes.start("sim_plant", "--ros-args", "-p", "input_timeout:=5.0")
    node = rclpy.create_node("driver", context=context)
    odom = []
    node.create_subscription(Odometry, "odom", odom.append, 10)
    pub = node.create_publisher(JointState, "motor_voltage", 10)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    try:
        assert spin_until(ex, lambda: len(odom) > 5 and pub.get_subscription_count() > 0,
                          timeout=20.0)

        def driven() -> bool:  # a good command, kept fresh, until the robot is at speed
            pub.publish(wheel_msg(node.get_clock().now().to_msg(), effort=(20.0, 20.0)))
            return odom[-1].twist.twist.linear.x > 0.3

        assert spin_until(ex, driven, timeout=10.0)
        bad = wheel_msg(node.get_clock().now().to_msg(), effort=(float("nan"), 20.0))
        pub.publish(bad)
        sent = to_ns(bad.header.stamp)
        before = odom[-1].twist.twist.linear.x
        # 0.15 s of odom after it: at 0 V the motors' back-EMF would brake the robot to a
        # fraction of its speed in that time (~25 ms)
        assert spin_until(ex, lambda: to_ns(odom[-1].header.stamp) > sent + 150_000_000)
        speeds = [m.twist.twist.linear.x for m in odom if to_ns(m.header.stamp) > sent]
        assert speeds and all(np.isfinite(speeds)) and min(speeds) > 0.95 * before
    finally:
        node.destroy_node()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    assert "motor_voltage: dropped (effort is not finite" in err
    assert "Traceback" not in err
