"""Bags under faults: a recorder killed with SIGKILL, a full or read-only disk, damaged bags,
bad options, and simulated time before /clock. Read back with rosbags and, for MCAP, with the
independent ``mcap`` reader."""

import os
import shutil
import signal
import sqlite3
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
import yaml
from geometry_msgs.msg import Twist
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from ros_helpers import let_go, spin_until
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from wmr_control.cli.main import main as wmr
from wmr_control.nodes.messages import DATA_QOS, stamp_of
from wmr_control.nodes.record import Recorder
from wmr_control.storage.bag import (
    PARAMETERS_KEY,
    BagError,
    BagRecorder,
    QosSpec,
    bag_topics,
    custom_data,
    raw_messages,
    topic_qos,
)
from wmr_control.storage.bag_storage import reindex

ROOT = os.geteuid() == 0


def joints(k):
    return JointState(name=["left_wheel_joint", "right_wheel_joint"], position=[float(k), 0.0])


def numbers_rosbags(bag, topic="/joint_states"):
    """The numbers a bag holds on ``topic``, read with rosbags."""
    from wmr_control.storage.bag import deserialize

    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return [int(deserialize(raw, c.msgtype).position[0])
                for c, _, raw in reader.messages(connections=conns)]


def numbers_mcap(path):
    """The same, read with the mcap library (its own parser and ROS 2 decoder)."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [int(m.position[0]) for *_, m in reader.iter_decoded_messages()]


def numbers_sqlite(path):
    """The same, read with sqlite3 and rclpy's deserializer."""
    from rclpy.serialization import deserialize_message

    with sqlite3.connect(path) as conn:
        rows = conn.execute("SELECT data FROM messages ORDER BY id").fetchall()
    return [int(deserialize_message(r[0], JointState).position[0]) for r in rows]


def small_bag(path, storage="mcap", n=3000, spacing_ns=1_000_000, close=True):
    """A bag of n numbered JointStates, flushed every 1000; as a killed recorder leaves it
    unless ``close``."""
    rec = BagRecorder(path, storage)
    rec.add_topic("/joint_states", "sensor_msgs/msg/JointState", [QosSpec()])
    for k in range(n):
        rec.write("/joint_states", 10**9 + k * spacing_ns, serialize_message(joints(k)))
        if k % 1000 == 999:
            rec.flush()
    if close:
        rec.close()
    else:  # what a killed recorder leaves: its files as they are, the lock released
        rec._writer.abort()
        rec._unlock()
    return Path(path)


@pytest.fixture
def tmpfs(tmp_path):
    """A 2 MB tmpfs (root only), unmounted after the test."""
    if not ROOT:
        pytest.skip("mounting a tmpfs needs root")
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if proc.returncode:
        pytest.skip(f"cannot mount a tmpfs: {proc.stderr.strip()}")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


# SIGKILL ------------------------------------------------------------------------------------

@pytest.mark.realtime
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_recorder_killed_with_sigkill_loses_at_most_a_second(context, tmp_path, capfd, storage,
                                                             processes):
    rate, seconds = 1000.0, 2.0
    bag = tmp_path / "killed"
    topic = f"/killed_{storage}"  # its own: a killed reader stays matched for a while
    proc = processes.start("wmr", "record", "-o", str(bag), "-s", storage, topic,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    source = rclpy.create_node("source", context=context)
    pub = source.create_publisher(JointState, topic, DATA_QOS)
    ex = EventsExecutor(context=context)
    ex.add_node(source)
    try:
        assert spin_until(ex, lambda: pub.get_subscription_count() == 1, timeout=20)
        spin_until(ex, lambda: False, timeout=0.3)  # matched both ways
        start, sent = time.monotonic(), 0
        while sent < rate * seconds:
            while sent < min(rate * seconds, (time.monotonic() - start) * rate):
                pub.publish(joints(sent))
                sent += 1
            time.sleep(0.0005)
        os.kill(proc.pid, signal.SIGKILL)  # right after the last message: nothing drains
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        let_go(ex, source)
    assert not (bag / "metadata.yaml").exists()
    capfd.readouterr()
    assert wmr(["analyze", str(bag)]) == 2
    err = capfd.readouterr().err
    assert f"run `wmr reindex {bag}`" in err and err.count("\n") == 1, err
    assert wmr(["reindex", str(bag)]) == 0
    kept = numbers_rosbags(bag, topic)
    assert kept == list(range(len(kept)))  # what is kept is the start, without a gap
    assert sent - len(kept) <= rate * 1.0, f"lost {sent - len(kept)} of {sent}"
    files = list(bag.glob("*.mcap")) + list(bag.glob("*.db3"))
    independent = numbers_mcap(files[0]) if storage == "mcap" else numbers_sqlite(files[0])
    assert independent == kept
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == len(kept)
    topic = meta["topics_with_message_count"][0]["topic_metadata"]
    assert topic["type_description_hash"].startswith("RIHS01_")
    assert topic["offered_qos_profiles"][0]["reliability"] == "reliable"


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_reindex_of_a_closed_bag_rebuilds_its_metadata_exactly(tmp_path, storage):
    bag = tmp_path / "closed"
    rec = BagRecorder(bag, storage, custom_data={PARAMETERS_KEY: "fbl.k_l: -2.0\n"})
    rec.add_topic("/joint_states", "sensor_msgs/msg/JointState", [QosSpec(depth=7)])
    rec.add_topic("/odom", "nav_msgs/msg/Odometry", [QosSpec(reliability="best_effort")])
    rec.add_topic("/empty", "geometry_msgs/msg/Twist", [])
    for k in range(50):
        rec.write("/joint_states", 5 * 10**9 + k * 10**7, serialize_message(joints(k)))
        rec.write("/odom", 5 * 10**9 + k * 10**7 + 3, serialize_message(Odometry()))
    rec.close()
    written = (bag / "metadata.yaml").read_text()
    (bag / "metadata.yaml").unlink()
    assert wmr(["reindex", str(bag)]) == 0
    assert yaml.safe_load((bag / "metadata.yaml").read_text()) == yaml.safe_load(written)
    assert numbers_rosbags(bag) == list(range(50))


def test_reindex_finishes_an_mcap_file_cut_anywhere(tmp_path):
    """Cut at any byte, the file is finished with every whole chunk before the cut (its
    message indexes written again where they were cut off)."""
    whole = next(small_bag(tmp_path / "whole", n=3000).glob("*.mcap")).read_bytes()
    chunk_ends, index_ends = [], []
    with open(next((tmp_path / "whole").glob("*.mcap")), "rb") as f:
        for chunk in make_reader(f).get_summary().chunk_indexes:
            chunk_ends.append(chunk.chunk_start_offset + chunk.chunk_length)
            index_ends.append(chunk_ends[-1] + chunk.message_index_length)
    assert len(chunk_ends) == 3  # one per flush
    for cut in (8, 30, chunk_ends[0] - 1, chunk_ends[0], index_ends[0] - 1, index_ends[0],
                chunk_ends[1] + 100, len(whole) - 20):
        bag = tmp_path / f"cut{cut}"
        bag.mkdir()
        (bag / "cut.mcap").write_bytes(whole[:cut])
        reindex(bag)
        expected = 1000 * sum(end <= cut for end in chunk_ends)
        assert numbers_rosbags(bag) == list(range(expected)), cut
        assert numbers_mcap(bag / "cut.mcap") == list(range(expected)), cut


# Full and read-only disks -------------------------------------------------------------------

@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_full_disk_keeps_what_was_written_readable(tmpfs, storage):
    bag = tmpfs / "bag"
    rec = BagRecorder(bag, storage)
    rec.add_topic("/joint_states", "sensor_msgs/msg/JointState", [QosSpec()])
    payload = serialize_message(JointState(name=["x" * 500]))
    written = 0
    reason = "No space left on device" if storage == "mcap" else "disk is full"
    with pytest.raises(BagError, match=reason) as info:
        for k in range(100_000):
            rec.write("/joint_states", 10**9 + k, payload)
            written += 1
            if k % 300 == 299:
                rec.flush()
    assert str(info.value).count("\n") == 0
    with Reader(bag) as reader:
        kept = reader.message_count
        assert sum(1 for _ in reader.messages()) == kept
    assert written - 300 <= kept <= written  # all but what waited for the next flush


def test_record_cli_on_a_full_tmpfs_stops_with_one_line(context, tmpfs, processes):
    bag = tmpfs / "bag"
    proc = processes.start("wmr", "record", "-o", str(bag), "/full_disk",
                           stdout=subprocess.DEVNULL)
    source = rclpy.create_node("source", context=context)
    pub = source.create_publisher(JointState, "/full_disk", DATA_QOS)
    ex = EventsExecutor(context=context)
    ex.add_node(source)
    big = JointState(name=["x" * 2000])
    try:
        assert spin_until(ex, lambda: pub.get_subscription_count() == 1, timeout=20)
        spin_until(ex, lambda: False, timeout=0.3)
        end = time.monotonic() + 30
        while proc.poll() is None and time.monotonic() < end:
            for _ in range(20):
                pub.publish(big)
            time.sleep(0.002)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        let_go(ex, source)
    assert proc.returncode == 2
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and "No space left on device" in errors[0], err
    assert "Traceback" not in err
    with Reader(bag) as reader:
        assert reader.message_count > 100
        assert sum(1 for _ in reader.messages()) == reader.message_count


def test_read_only_disk_is_one_line(tmpfs, capfd):
    subprocess.run(["mount", "-o", "remount,ro", str(tmpfs)], check=True)
    assert wmr(["record", "-o", str(tmpfs / "bag"), "odom"]) == 2
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "Read-only file system" in err and "bag" in err, err


# Damaged bags -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def run_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp("run") / "run"
    assert wmr(["bringup", "--lockstep", "--duration", "1", "--quiet", "--record",
                str(bag)]) == 0
    return bag


def copy_bag(src, dst, damage=lambda k, topic, raw: raw, custom=None, empty=()):
    """``src`` written again into ``dst``, message ``k`` as ``damage`` makes it, with the
    topics ``empty`` ((name, type) pairs) added with no message."""
    qos = topic_qos(src)
    rec = BagRecorder(dst, custom_data=custom_data(src) if custom is None else custom)
    for topic, (msgtype, _) in bag_topics(src).items():
        rec.add_topic(topic, msgtype, qos[topic])
    for topic, msgtype in empty:
        rec.add_topic(topic, msgtype, qos["/odom"])
    for k, (topic, _, t_ns, raw) in enumerate(raw_messages(src)):
        rec.write(topic, t_ns, damage(k, topic, raw))
    rec.close()
    return dst


def test_an_empty_wheel_odom_topic_is_a_run_without_the_base(run_bag, tmp_path, capfd):
    """A recorder that saw a wheel_odom publisher come and go (another graph's, once, in the
    suite) records the topic with no message: analyze reports the run, without a drift."""
    bag = copy_bag(run_bag, tmp_path / "empty_wheel_odom",
                   empty=[("/wheel_odom", "nav_msgs/msg/Odometry")])
    assert "/wheel_odom" in bag_topics(bag)
    capfd.readouterr()
    assert wmr(["analyze", str(bag)]) == 0
    out = capfd.readouterr()
    assert "cross_track" in out.out and "wheel_odom_drift" not in out.out, out


def test_undecodable_messages_are_counted_and_never_pass(run_bag, tmp_path, capfd):
    hits = []

    def cut_some_odom(k, topic, raw):
        if topic == "/odom" and len(hits) < 3 and k > 50:
            hits.append(k)
            return raw[: len(raw) // 2]
        return raw

    bag = copy_bag(run_bag, tmp_path / "damaged", cut_some_odom)
    capfd.readouterr()
    for args in (["analyze", str(bag)], ["replay", str(bag), "--check-fbl", "--lockstep"],
                 ["replay", str(bag), "--topics", "/odom", "--rate", "100"]):
        assert wmr(args) == 2, args
        out = capfd.readouterr()
        assert "PASS" not in out.out
        lines = [line for line in out.err.splitlines() if "error" in line]
        assert len(lines) == 1 and "3 of" in lines[0] and "/odom 3" in lines[0], out.err
        assert "Traceback" not in out.err
    good = copy_bag(run_bag, tmp_path / "good")  # the copy itself is fine
    assert wmr(["replay", str(good), "--check-fbl", "--lockstep"]) == 0
    assert "PASS" in capfd.readouterr().out


def test_bit_flipped_storage_is_caught(run_bag, tmp_path, capfd):
    bag = tmp_path / "flipped"
    shutil.copytree(run_bag, bag)
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    data[len(data) // 2] ^= 0x04  # inside a chunk's messages
    mcap.write_bytes(bytes(data))
    capfd.readouterr()
    for args in (["analyze", str(bag)], ["replay", str(bag), "--check-fbl", "--lockstep"],
                 ["replay", str(bag), "--rate", "100"]):
        assert wmr(args) == 2, args
        out = capfd.readouterr()
        errors = [line for line in out.err.splitlines() if "error" in line]
        assert "PASS" not in out.out and len(errors) == 1 and "damaged" in errors[0], out


def test_a_bit_flipped_sqlite3_message_is_caught(tmp_path, capfd):
    """sqlite3 has no checksum of its data: the CRC-32 this recorder keeps of every message
    catches a flipped bit in one (a float that still deserializes gave wrong metrics, exit 0)."""
    bag = tmp_path / "run"
    assert wmr(["bringup", "--lockstep", "--duration", "1", "--quiet", "--record", str(bag),
                "--storage", "sqlite3"]) == 0
    db3 = next(bag.glob("*.db3"))
    with sqlite3.connect(db3) as db:
        (blob,) = db.execute("SELECT data FROM messages m JOIN topics t ON m.topic_id = t.id "
                             "WHERE t.name = '/odom' LIMIT 1 OFFSET 50").fetchone()
    data = bytearray(db3.read_bytes())
    at = data.find(blob) + len(blob) // 2
    assert at > len(blob) // 2  # the message's bytes are in the file as they are
    data[at] ^= 0x40
    db3.write_bytes(bytes(data))
    capfd.readouterr()
    for args in (["analyze", str(bag)], ["replay", str(bag), "--check-fbl", "--lockstep"]):
        assert wmr(args) == 2, args
        out = capfd.readouterr()
        errors = [line for line in out.err.splitlines() if "error" in line]
        assert "PASS" not in out.out and len(errors) == 1 and "CRC-32" in errors[0], out


# Bad inputs: one line naming the culprit, exit status 2 ------------------------------------

@pytest.fixture(scope="module")
def bad_bags(tmp_path_factory, run_bag):
    d = tmp_path_factory.mktemp("bad")
    killed = small_bag(d / "killed", close=False)  # a recorder that died: no metadata
    truncated = d / "truncated"
    shutil.copytree(run_bag, truncated)
    mcap = next(truncated.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[:8])
    binary = d / "binary_meta"
    shutil.copytree(run_bag, binary)
    (binary / "metadata.yaml").write_bytes(bytes(range(256)) * 4)
    int_params = d / "int_params"
    shutil.copytree(run_bag, int_params)
    meta = yaml.safe_load((int_params / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["custom_data"][PARAMETERS_KEY] = 5
    (int_params / "metadata.yaml").write_text(yaml.safe_dump(meta))
    list_params = d / "list_params"
    shutil.copytree(int_params, list_params)
    meta["rosbag2_bagfile_information"]["custom_data"][PARAMETERS_KEY] = "[1, 2]"
    (list_params / "metadata.yaml").write_text(yaml.safe_dump(meta))
    empty = d / "empty_dir"
    empty.mkdir()
    garbage = d / "garbage"
    garbage.mkdir()
    (garbage / "garbage.mcap").write_bytes(b"not an mcap file at all")
    bad_db = d / "bad_db"
    bad_db.mkdir()
    (bad_db / "bad_db.db3").write_bytes(b"SQLite format 3\x00" + b"\xff" * 2000)
    afile = d / "afile"
    afile.write_text("x")
    return {"run": run_bag, "killed": killed, "truncated": truncated, "binary": binary,
            "int_params": int_params, "list_params": list_params, "empty": empty,
            "garbage": garbage, "bad_db": bad_db, "afile": afile, "dir": d}


BAD_INPUTS = [
    # (arguments, words in the one stderr line); {name} is a bag of ``bad_bags``
    (["record", "-o", "/proc/bag", "odom"], "/proc/bag"),
    (["record", "-o", "{dir}/new", "bad topic!"], "'bad topic!'"),
    (["record", "-o", "{dir}/new", "odom", "//"], "'//'"),
    (["record", "-s", "foo"], "'foo'"),
    (["record", "-o", "{run}", "--overwrite", "odom", "1abc"], "'1abc'"),
    (["replay", "{run}", "--rate", "1e-9"], "--rate"),
    (["replay", "{run}", "--rate", "nan"], "--rate"),
    (["replay", "{run}", "--rate", "-1"], "--rate"),
    (["replay", "{run}", "--rate", "inf"], "--rate"),
    (["replay", "{run}", "--start-offset", "nan"], "--start-offset"),
    (["replay", "{run}", "--start-offset", "1e9"], "--start-offset 1e+09 s is outside"),
    (["replay", "{run}", "--start-offset", "-1"], "--start-offset"),
    (["replay", "{run}", "--check-fbl", "--tolerance", "-1"], "--tolerance"),
    (["replay", "{run}", "--check-fbl", "--tolerance", "nan"], "--tolerance"),
    (["replay", "{run}", "--tolerance", "1"], "--tolerance has no effect"),
    (["replay", "{run}", "--check-fbl", "--loop"], "--loop has no effect"),
    (["replay", "{run}", "--remap", "/odom:=bad name"], "'bad name'"),
    (["replay", "{run}", "--topics", "bad topic!"], "'bad topic!'"),
    (["replay", "{run}", "--topics", "/scan"], "no topic /scan"),
    (["replay", "{killed}"], "wmr reindex"),
    (["analyze", "{killed}"], "wmr reindex"),
    (["replay", "{killed}", "--check-fbl"], "wmr reindex"),
    (["analyze", "{truncated}"], "wmr reindex"),
    (["analyze", "{binary}"], "metadata.yaml: not text"),
    (["replay", "{binary}"], "metadata.yaml: not text"),
    (["analyze", "{int_params}"], PARAMETERS_KEY),
    (["replay", "{int_params}", "--check-fbl"], PARAMETERS_KEY),
    (["analyze", "{list_params}"], PARAMETERS_KEY),
    (["reindex", "{dir}/missing"], "no such bag directory"),
    (["reindex", "{empty}"], "no storage file"),
    (["reindex", "{garbage}"], "not an MCAP file"),
    (["reindex", "{bad_db}"], "bad_db.db3"),
    (["reindex"], "required"),
]


@pytest.mark.parametrize("args,words", BAD_INPUTS, ids=[" ".join(a) for a, _ in BAD_INPUTS])
def test_bad_input_is_one_line_and_exit_2(bad_bags, capfd, args, words):
    argv = [a.format(**{k: str(v) for k, v in bad_bags.items()}) for a in args]
    capfd.readouterr()
    start = time.monotonic()
    try:
        status = wmr(argv)
    except SystemExit as exc:  # argparse
        status = exc.code
    elapsed = time.monotonic() - start
    out = capfd.readouterr()
    lines = [line for line in out.err.splitlines() if not line.startswith("[INFO]")]
    assert status == 2, out
    assert len(lines) == 1 and words in lines[0], out.err
    assert "Traceback" not in out.err
    assert elapsed < 10


# Simulated time before /clock ---------------------------------------------------------------

def test_messages_before_the_first_clock_keep_the_run_timing(context, tmp_path):
    bag = tmp_path / "sim"
    recorder = Recorder(str(bag), ["odom", "cmd_vel", "/clock"], context=context,
                        parameter_overrides=[Parameter("use_sim_time", value=True)])
    source = rclpy.create_node("sim_source", context=context)
    odom_pub = source.create_publisher(Odometry, "odom", DATA_QOS)
    twist_pub = source.create_publisher(Twist, "cmd_vel", DATA_QOS)
    clock_pub = source.create_publisher(Clock, "/clock", 10)
    ex = EventsExecutor(context=context)
    ex.add_node(recorder)
    ex.add_node(source)
    t0 = 100 * 10**9  # the run's time when the recorder sees its first /clock

    def odom(t_ns):
        msg = Odometry()
        msg.header.stamp = stamp_of(t_ns)
        return msg

    assert spin_until(ex, lambda: recorder.bag.has_topic("/odom")
                      and recorder.bag.has_topic("/cmd_vel") and
                      odom_pub.get_subscription_count() and twist_pub.get_subscription_count(),
                      timeout=10)
    spin_until(ex, lambda: False, timeout=0.3)
    for k in range(10):  # before any /clock: stamped by the run, 10 ms apart
        odom_pub.publish(odom(t0 - (10 - k) * 10**7))
    twist_pub.publish(Twist())

    def taken():  # held for the clock, or written
        return len(getattr(recorder, "pending", [])) + sum(recorder.bag.counts.values())

    assert spin_until(ex, lambda: taken() == 11, timeout=5)
    assert spin_until(ex, lambda: clock_pub.get_subscription_count() >= 1, timeout=5)
    for k in range(5):  # the clock runs: 10 ms steps
        now = t0 + k * 10**7
        clock_pub.publish(Clock(clock=stamp_of(now)))
        assert spin_until(ex, lambda now=now: recorder.get_clock().now().nanoseconds == now
                          and getattr(recorder, "clock_ns", now) == now, timeout=5)
        odom_pub.publish(odom(now))
        n = recorder.bag.counts["/odom"] + 1
        assert spin_until(ex, lambda n=n: recorder.bag.counts["/odom"] == n, timeout=5)
    let_go(ex, recorder, source)
    with Reader(bag) as reader:
        times = {}
        for conn, t_ns, _ in reader.messages():
            times.setdefault(conn.topic, []).append(t_ns)
    assert times["/odom"] == [t0 - (10 - k) * 10**7 for k in range(10)] + [
        t0 + k * 10**7 for k in range(5)]
    assert times["/cmd_vel"] == [t0]  # no header: placed at the first /clock
    assert min(t for ts in times.values() for t in ts) > 0


def test_overwrite_replaces_a_killed_bag_but_nothing_else(tmp_path):
    killed = small_bag(tmp_path / "killed", n=10, close=False)  # no metadata.yaml
    BagRecorder(killed, overwrite=True).close()
    assert bag_topics(killed) == {}
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "run.mcap").write_bytes(b"mine")
    (notes / "keep.txt").write_text("mine")
    with pytest.raises(BagError, match="not a bag"):
        BagRecorder(notes, overwrite=True)
    assert (notes / "keep.txt").exists() and (notes / "run.mcap").exists()


def test_reindex_refuses_a_bag_being_recorded(tmp_path, capfd):
    bag = tmp_path / "live"
    rec = BagRecorder(bag)
    rec.add_topic("/joint_states", "sensor_msgs/msg/JointState", [QosSpec()])
    rec.write("/joint_states", 1, serialize_message(joints(0)))
    rec.flush()
    assert wmr(["reindex", str(bag)]) == 2
    assert "is being recorded" in capfd.readouterr().err
    assert not (bag / "metadata.yaml").exists()
    rec.write("/joint_states", 2, serialize_message(joints(1)))
    rec.close()  # the recorder finishes undisturbed
    assert numbers_rosbags(bag) == [0, 1]


@pytest.fixture(scope="module")
def wall_clock_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp("run") / "wall"
    assert wmr(["bringup", "--duration", "1", "--quiet", "--record", str(bag)]) == 0
    return bag


def with_changed_gain(src, dst):
    """The bag again, its recorded parameters saying fbl.k_theta = -30 (not what ran)."""
    custom = custom_data(src)
    params = yaml.safe_load(custom[PARAMETERS_KEY])
    params["fbl.k_theta"] = -30.0
    return copy_bag(src, dst, custom={**custom, PARAMETERS_KEY: yaml.safe_dump(params)})


@pytest.mark.parametrize("mode", ["lockstep", "wall clock"])
def test_check_fbl_verdict_and_exit_status_from_the_cli(run_bag, wall_clock_bag, tmp_path,
                                                        capfd, mode):
    """`wmr replay --check-fbl`: PASS and exit 0 for the bag as recorded (every reference
    reproduced exactly), FAIL and exit 1 once the recorded controller differs."""
    bag, flags = (run_bag, ["--lockstep"]) if mode == "lockstep" else (wall_clock_bag, [])
    capfd.readouterr()
    assert wmr(["replay", str(bag), "--check-fbl", *flags]) == 0
    out = capfd.readouterr().out
    assert out.startswith("PASS: ") and " 0 not reproduced, largest difference 0 rad/s" in out
    compared = int(out.split()[1])
    assert compared > (150 if mode == "lockstep" else 100)  # 1 s at 200 Hz
    changed = with_changed_gain(bag, tmp_path / "changed")
    assert wmr(["replay", str(changed), "--check-fbl", *flags]) == 1
    out = capfd.readouterr()
    assert out.out.startswith("FAIL: ") and "Traceback" not in out.err
