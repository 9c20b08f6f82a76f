"""Recording, replaying and analysing runs as rosbag2 bags (read back with rosbags directly)."""

import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from nav_msgs.msg import Odometry
from rclpy.experimental import EventsExecutor
from rclpy.serialization import serialize_message
from ros_helpers import let_go, spin_until
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from wmr_control.analysis.metrics import tracking_metrics
from wmr_control.analysis.series import bag_series
from wmr_control.cli.main import main as wmr
from wmr_control.control.fbl import FblParams, fbl_law
from wmr_control.model.plant import Pose
from wmr_control.model.robot import RobotParams
from wmr_control.nodes.messages import (
    DATA_QOS,
    carrot_msg,
    stamp_of,
    to_ns,
    wheel_msg,
    yaw_quaternion,
)
from wmr_control.nodes.record import Recorder
from wmr_control.nodes.replay import Player, check_fbl
from wmr_control.paths.reference import CarrotPoint, make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop
from wmr_control.storage.bag import BagError, BagRecorder, QosSpec
from wmr_control.storage.bag_storage import typestore


def odom_sample(k):
    msg = Odometry()
    msg.header.stamp = stamp_of(1_000_000_000 + k * 10_000_000)
    msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
    msg.pose.pose.position.x = 0.01 * k
    msg.pose.pose.orientation = yaw_quaternion(0.001 * k)
    msg.twist.twist.linear.x = float(k)
    return msg


def joint_sample(k):
    return wheel_msg(stamp_of(1_000_000_000 + k * 10_000_000), position=(k, -k),
                     velocity=(2.0 * k, 3.0 * k), effort=(0.5, -0.5))


def read_back(bag):
    """Every message of the bag, deserialised with rosbags (independent of our reader)."""
    store = typestore()
    out = {}
    with Reader(bag) as reader:
        for conn, t_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t_ns, store.deserialize_cdr(raw,
                                                                               conn.msgtype)))
    return out


# The recorder --------------------------------------------------------------------------------

@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_recorded_messages_read_back_equal(context, tmp_path, storage):
    bag = tmp_path / "bag"
    recorder = Recorder(str(bag), ["odom", "joint_states"], storage, context=context)
    source = rclpy.create_node("source", context=context)
    odom_pub = source.create_publisher(Odometry, "odom", DATA_QOS)
    joint_pub = source.create_publisher(JointState, "joint_states", DATA_QOS)
    ex = EventsExecutor(context=context)
    ex.add_node(recorder)
    ex.add_node(source)
    assert spin_until(ex, lambda: len(recorder.bag.counts) == 2
                      and odom_pub.get_subscription_count() > 0
                      and joint_pub.get_subscription_count() > 0, timeout=10.0)  # matched
    n = 200
    for k in range(n):
        odom_pub.publish(odom_sample(k))
        joint_pub.publish(joint_sample(k))
        ex.spin_once(timeout_sec=0.001)
    assert spin_until(ex, lambda: all(c == n for c in recorder.bag.counts.values()))
    expected_hash = source.get_publishers_info_by_topic("/odom")[0].topic_type_hash
    let_go(ex, recorder, source)  # destroying the recorder closes the bag

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == storage
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    odom_meta = topics["/odom"]["topic_metadata"]
    assert odom_meta["type_description_hash"] == "RIHS01_" + bytes(expected_hash.value).hex()
    assert odom_meta["offered_qos_profiles"][0]["reliability"] == "reliable"

    back = read_back(bag)
    assert [m.pose.pose.position.x for _, m in back["/odom"]] == pytest.approx(
        [odom_sample(k).pose.pose.position.x for k in range(n)])
    assert [tuple(m.velocity) for _, m in back["/joint_states"]] == [
        tuple(joint_sample(k).velocity) for k in range(n)]
    assert back["/odom"][7][1].header.stamp.nanosec == odom_sample(7).header.stamp.nanosec
    assert list(back["/joint_states"][0][1].name) == ["left_wheel_joint", "right_wheel_joint"]
    assert topics["/odom"]["message_count"] == topics["/joint_states"]["message_count"] == n


def test_recorder_never_overwrites_unless_told(tmp_path):
    bag = tmp_path / "bag"
    BagRecorder(bag).close()
    with pytest.raises(BagError, match="--overwrite"):
        BagRecorder(bag)
    BagRecorder(bag, overwrite=True).close()
    folder = tmp_path / "notes"
    folder.mkdir()
    (folder / "keep.txt").write_text("mine")
    with pytest.raises(BagError, match="not a bag"):
        BagRecorder(folder, overwrite=True)
    assert (folder / "keep.txt").exists()


def test_recorder_subprocess_stopped_by_sigint_loses_nothing(context, tmp_path, processes):
    bag = tmp_path / "interrupted"
    proc = processes.start("wmr", "record", "-o", str(bag), "joint_states")
    source = rclpy.create_node("source", context=context)
    pub = source.create_publisher(JointState, "joint_states", DATA_QOS)
    ex = EventsExecutor(context=context)
    ex.add_node(source)
    try:
        if not spin_until(ex, lambda: pub.get_subscription_count() == 1, timeout=20.0):
            # normally 3 s; once in about fifteen loaded runs it never came: say what the
            # recorder and the graph were doing, for the next time
            alive = proc.poll() is None
            proc.kill()
            out, err = proc.communicate()
            graph = source.get_topic_names_and_types()
            pytest.fail(f"the recorder never subscribed in 20 s (alive: {alive}, exit "
                        f"{proc.returncode}); graph seen: {graph}; its stderr: {err[-3000:]!r}; "
                        f"stdout: {out[-1000:]!r}")
        assert source.count_subscribers("joint_states") == 1
        sent = 0
        # SIGINT arrives while messages still flow: they go on until the recorder has exited
        # (a stream at about 500 Hz: the sleep paces it, it synchronises nothing)
        end = time.monotonic() + 30.0
        while proc.poll() is None and time.monotonic() < end:
            pub.publish(joint_sample(sent))
            sent += 1
            if sent == 800:
                proc.send_signal(signal.SIGINT)
            time.sleep(0.002)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()  # a failed test leaves no recorder behind
            proc.communicate()
        let_go(ex, source)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    seq = [int(m.velocity[1] / 2.0) for _, m in read_back(bag)["/joint_states"]]
    counts = re.findall(r"wmr record \S+: (\d+) messages, ", err)  # its progress lines
    assert counts and int(counts[-1]) == len(seq)  # the last: what the bag holds
    assert len(seq) > 300
    assert seq == list(range(seq[0], seq[0] + len(seq)))  # no gap: nothing received was lost


# A recorded run -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def lockstep_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp("run") / "lemniscate"
    csv = bag.with_suffix(".csv")
    assert wmr(["bringup", "--lockstep", "--duration", "4", "--quiet", "--record", str(bag),
                "--csv", str(csv), "--json", str(bag.with_suffix(".json"))]) == 0
    return bag


def test_recorded_run_holds_every_step(lockstep_bag):
    back = read_back(lockstep_bag)
    stamps = {to_ns(m.header.stamp) for _, m in back["/odom"]}
    assert stamps == {k * 5_000_000 for k in range(801)}  # 4 s at 5 ms, both ends
    assert {to_ns(m.header.stamp) for _, m in back["/motor_voltage"]} >= stamps
    assert "/clock" in back and "/path" in back  # the latched path too
    bag_times = [t for t, _ in back["/odom"]]
    assert bag_times == sorted(bag_times) and bag_times[-1] <= 4.1e9  # sim time, not wall


def test_analyze_matches_the_run_and_the_simulation(lockstep_bag, capsys):
    config = loop_config({})
    from_bag = tracking_metrics(bag_series(lockstep_bag, config.robot), config.robot,
                                config.fbl.wheel_speed_limit)
    import json

    live = json.loads(lockstep_bag.with_suffix(".json").read_text())["metrics"]
    assert from_bag == pytest.approx(live, rel=1e-9, abs=1e-12)
    batch = run_closed_loop(make_path("lemniscate"), config, 4.0).series
    simulated = tracking_metrics(batch, config.robot, config.fbl.wheel_speed_limit)
    assert from_bag == pytest.approx(simulated, rel=1e-6, abs=1e-9)
    assert wmr(["analyze", str(lockstep_bag.with_suffix(".csv"))]) == 0
    csv_out = capsys.readouterr().out
    assert wmr(["analyze", str(lockstep_bag)]) == 0
    bag_out = capsys.readouterr().out
    assert csv_out.splitlines()[1:] == bag_out.splitlines()[1:]


def test_check_fbl_reproduces_the_recorded_references(lockstep_bag):
    result = check_fbl(str(lockstep_bag), lockstep=True)
    assert result.compared == 801 and result.missing == 0 and result.max_error == 0.0
    changed = check_fbl(str(lockstep_bag), lockstep=True, values={"fbl.k_theta": -30.0})
    assert not changed.passed(1e-6)  # a changed controller is caught


# A wall-clock bag made by hand: what the controller must have answered is known without it.
T0 = 1_000_000_000_000  # bag time and stamps start at 1000 s
CARROT0 = CarrotPoint(0.0, 0.06, 0.0, 0.2, 0.0)  # 6 cm ahead of the robot, along x at 0.2 m/s
TIMEOUT_NS = 250_000_000  # input_timeout's default


def wall_clock_inputs():
    """``(bag time, kind, stamp)``: odom every 10 ms (the robot at rest at the origin), the
    carrot every 10 ms stamped 1 ms before it arrives, starting 5 ms after the first odom; no
    carrot from 0.4 to 0.8 s (stale from 0.65 s), no odom from 1.2 to 1.6 s (stale from
    1.45 s)."""
    ms = 1_000_000
    odom = [(T0 + k * 10 * ms, "odom") for k in range(200) if not 120 <= k < 160]
    carrot = [(T0 + 5 * ms + k * 10 * ms, "carrot") for k in range(200) if not 40 <= k < 80]
    return sorted(odom + carrot)


def carrot_sample(t_ns):
    """The carrot arriving at bag time ``t_ns``: stamped 1 ms before, where CARROT0 is then."""
    t = (t_ns - 1_000_000) * 1e-9
    return CarrotPoint(t, CARROT0.x + CARROT0.vx * (t - T0 * 1e-9), 0.0, CARROT0.vx, 0.0)


def expected_refs(inputs, ticks):
    """The references the documented controller sends, from the inputs alone: an odom sample
    is answered with eq. 13 on the latest carrot moved on to its stamp, with zero once the
    carrot arrived more than input_timeout ago; a watchdog tick with odom stale sends zero."""
    refs, carrot, last_carrot, last_odom = {}, None, None, None
    events = sorted([*inputs, *((t, "tick") for t in ticks)])
    robot = RobotParams()
    for t, kind in events:
        if kind == "carrot":
            carrot, last_carrot = carrot_sample(t), t
        elif kind == "odom":
            last_odom = t
            if carrot is None:
                continue
            if t - last_carrot > TIMEOUT_NS:
                refs[t] = (0.0, 0.0)
            else:
                out = fbl_law(FblParams(), robot.chassis.wheel_radius, robot.chassis.track_width,
                              Pose(), carrot.at(t * 1e-9))
                refs[t] = (out.omega_r_ref, out.omega_l_ref)
        elif t - last_odom > TIMEOUT_NS:
            refs[t] = (0.0, 0.0)
    return refs


def wall_clock_bag(path, refs, inputs, order=lambda items: items):
    """A run bag of ``inputs`` and the references ``refs`` (stamp -> pair, written at their
    stamp), stored in the order ``order`` gives (bag times unchanged)."""
    rec = BagRecorder(path)
    for topic, msgtype in (("/odom", "nav_msgs/msg/Odometry"),
                           ("/carrot", "nav_msgs/msg/Odometry"),
                           ("/wheel_speed_ref", "sensor_msgs/msg/JointState"),
                           ("/joint_states", "sensor_msgs/msg/JointState"),
                           ("/motor_voltage", "sensor_msgs/msg/JointState"),
                           ("/tracking_error", "geometry_msgs/msg/Vector3Stamped")):
        rec.add_topic(topic, msgtype, [QosSpec()])
    items = []
    for t, kind in inputs:
        if kind == "odom":
            msg = Odometry()
            msg.header.stamp, msg.header.frame_id = stamp_of(t), "odom"
            msg.child_frame_id = "base_link"
            msg.pose.pose.orientation = yaw_quaternion(0.0)
        else:
            msg = carrot_msg(stamp_of(t - 1_000_000), "odom", carrot_sample(t))
        items.append((f"/{kind}", t, serialize_message(msg)))
    for stamp, pair in refs.items():
        items.append(("/wheel_speed_ref", stamp + 100_000,
                      serialize_message(wheel_msg(stamp_of(stamp), velocity=pair))))
    for topic, t, raw in order(sorted(items, key=lambda i: i[1])):
        rec.write(topic, t, raw)
    rec.close()
    return path


WATCHDOG_TICKS = [T0 + 1_325_000_000 + k * 125_000_000 for k in range(4)]  # every 0.125 s


def test_check_fbl_on_a_wall_clock_bag_judges_stale_inputs_by_bag_time(tmp_path):
    """A run with a carrot gap (zero answers) and an odom gap (the watchdog's zeros, stamped
    with no odom's stamp): PASS, the same verdict however the bag stores its messages, and
    every kind of wrong reference is caught."""
    inputs = wall_clock_inputs()
    refs = expected_refs(inputs, WATCHDOG_TICKS)
    zeros = [s for s, pair in refs.items() if pair == (0.0, 0.0)]
    # odom 650-800 ms have a carrot older than 250 ms; ticks at 1450 and 1575 ms a stale odom
    assert len(zeros) == 16 + 2 and len(refs) == 160 - 1 + 2
    verdicts = [check_fbl(str(wall_clock_bag(tmp_path / name, refs, inputs, order)), False)
                for name, order in (("stored", lambda i: i), ("reversed", lambda i: i[::-1]),
                                    ("by_topic", lambda i: sorted(i, key=lambda m: m[0])))]
    assert verdicts[0] == verdicts[1] == verdicts[2]
    assert verdicts[0].compared == len(refs) and verdicts[0].missing == 0
    assert verdicts[0].max_error < 1e-9  # float rounding of stamps; the CLI accepts 1e-6
    again = check_fbl(str(tmp_path / "stored"), False)
    assert again == verdicts[0]
    t_fresh = T0 + 300_000_000  # carrot fresh at this odom: zero was not the controller's
    for name, wrong in (("zero_while_fresh", {**refs, t_fresh: (0.0, 0.0)}),
                        ("spurious_watchdog", {**refs, T0 + 305_000_000: (0.0, 0.0)}),
                        ("moving_while_stale", {**refs, zeros[5]: (1.0, 1.0)})):
        result = check_fbl(str(wall_clock_bag(tmp_path / name, wrong, inputs)), False)
        assert not result.passed(1e-6), name


# Replay -------------------------------------------------------------------------------------

def synthetic_bag(path, n=60, spacing_ns=20_000_000):
    rec = BagRecorder(path)
    rec.add_topic("/odom", "nav_msgs/msg/Odometry", [QosSpec()])
    rec.add_topic("/joint_states", "sensor_msgs/msg/JointState", [QosSpec()])
    from rclpy.serialization import serialize_message

    for k in range(n):
        t = 5_000_000_000 + k * spacing_ns
        rec.write("/odom", t, serialize_message(odom_sample(k)))
        if k % 3 == 0:
            rec.write("/joint_states", t + 1_000_000, serialize_message(joint_sample(k)))
    rec.close()
    return path


@pytest.mark.realtime
@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_replay_keeps_order_and_spacing(context, tmp_path, rate):
    bag = synthetic_bag(tmp_path / "synthetic")
    player = Player(str(bag), remap={"/odom": "/replayed_odom"}, clock=True, context=context)
    listener = rclpy.create_node("listener", context=context)
    got, clocks = [], []
    listener.create_subscription(Odometry, "/replayed_odom",
                                 lambda m: got.append((time.monotonic(), m)), 10)
    listener.create_subscription(JointState, "/joint_states",
                                 lambda m: got.append((time.monotonic(), m)), 10)
    listener.create_subscription(Clock, "/clock", lambda m: clocks.append(to_ns(m.clock)), 10)
    ex = EventsExecutor(context=context)
    ex.add_node(player)
    ex.add_node(listener)
    player.play(ex, rate=rate)
    assert spin_until(ex, lambda: len(got) == 80)  # 60 odom and 20 joint_states
    let_go(ex, player, listener)
    odoms = [(t, m) for t, m in got if isinstance(m, Odometry)]
    assert [m.twist.twist.linear.x for _, m in odoms] == [float(k) for k in range(60)]
    assert sum(isinstance(m, JointState) for _, m in got) == 20
    intervals = np.diff([t for t, _ in odoms])
    # the claim (docs/tests.md), for a loaded machine: the replayed intervals are the recorded
    # 20 ms / rate within 5 ms on average and 10 ms for nine in ten of them (received in this
    # process, so with its own jitter; measured with one core busy: up to 4.1 ms on average;
    # on an idle machine all are within 5 ms)
    error = np.abs(intervals - 0.020 / rate)
    assert np.mean(error) < 0.005 and np.percentile(error, 90) < 0.010, error
    span = odoms[-1][0] - odoms[0][0]
    assert span == pytest.approx(59 * 0.020 / rate, abs=0.02)  # no drift over the bag
    assert clocks[0] == 5_000_000_000 and clocks == sorted(clocks)


def test_replay_start_offset_and_topic_selection(context, tmp_path):
    bag = synthetic_bag(tmp_path / "synthetic")
    player = Player(str(bag), topics=["/joint_states"], context=context)
    assert [item[0] for item in player.messages(start_offset=0.5)] == ["/joint_states"] * 11
    with pytest.raises(BagError, match="no topic /scan"):
        Player(str(bag), topics=["/scan"], context=context)
    player.destroy_node()


# Bad bags ------------------------------------------------------------------------------------

def test_bad_bags_get_one_line_errors(tmp_path, capsys, lockstep_bag):
    foreign = synthetic_bag(tmp_path / "foreign")  # no carrot, no voltages: not a run
    truncated = tmp_path / "truncated"
    truncated.mkdir()
    (truncated / "metadata.yaml").write_text((lockstep_bag / "metadata.yaml").read_text())
    data = next(lockstep_bag.glob("*.mcap")).read_bytes()
    (truncated / f"{lockstep_bag.name}.mcap").write_bytes(data[: len(data) // 3])
    for source, words in ((tmp_path / "missing", "no such bag"),
                          (tmp_path, "not a rosbag2 bag"),
                          (foreign, "not a wmr_control run"),
                          (truncated, "no MCAP footer): run `wmr reindex")):
        assert wmr(["analyze", str(source)]) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1, err
    assert wmr(["replay", str(tmp_path / "missing")]) == 2
    assert "no such bag" in capsys.readouterr().err


def test_cli_record_refuses_to_overwrite(tmp_path, capsys):
    existing = tmp_path / "bag"
    BagRecorder(existing).close()
    assert wmr(["record", "-o", str(existing)]) == 2
    assert "exists already" in capsys.readouterr().err
    assert Path(existing / "metadata.yaml").exists()


def test_the_bag_knows_the_type_of_every_signal_topic():
    from wmr_control.analysis.series import SIGNAL_TOPICS
    from wmr_control.storage.bag import RUN_TOPICS

    assert tuple(RUN_TOPICS) == SIGNAL_TOPICS
