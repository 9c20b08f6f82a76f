"""tf2_msgs where there is none: the venv's tf2_msgs (built by the set-up, tools/build_tf2_msgs.sh,
or a ROS install's) carries /tf between two nodes with tf2_ros's QoS and the type hash of
ROS 2 Jazzy's tf2_msgs/msg/TFMessage; and the build script's decisions (build nothing where
tf2_msgs imports, build once, one line naming what is missing and the log), on a stand-in venv."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import spin_until

REPO = Path(__file__).resolve().parents[1]
# ROS 2 Jazzy's tf2_msgs/msg/TFMessage (`ros2 topic info -v /tf` on a Jazzy install)
JAZZY_TFMESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
# tf2_ros's TransformBroadcaster / TransformListener QoS (DynamicBroadcasterQoS)
TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def rihs(type_hash) -> str:
    return f"RIHS{type_hash.version:02d}_{type_hash.value.hex()}"


def transform(stamp_ns: int, parent: str, child: str, xyz, quat):
    from geometry_msgs.msg import TransformStamped

    t = TransformStamped()
    t.header.stamp.sec, t.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    t.header.frame_id, t.child_frame_id = parent, child
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = xyz
    (t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
     t.transform.rotation.w) = quat
    return t


def test_tf_message_crosses_tf_with_jazzys_type_hash(context):
    from tf2_msgs.msg import TFMessage

    broadcaster = rclpy.create_node("tf_broadcaster", context=context)
    listener = rclpy.create_node("tf_listener", context=context)
    executor = SingleThreadedExecutor(context=context)
    for node in (broadcaster, listener):
        executor.add_node(node)
    received: list = []
    listener.create_subscription(TFMessage, "/tf", received.append, TF_QOS)
    pub = broadcaster.create_publisher(TFMessage, "/tf", TF_QOS)
    sent = TFMessage(transforms=[
        transform(12_345_678_901, "odom", "base_link", (1.25, -0.5, 0.0),
                  (0.0, 0.0, 0.3826834323650898, 0.9238795325112867)),
        transform(12_345_678_901, "base_link", "caster", (-0.2, 0.0, -0.05),
                  (0.0, 0.0, 0.0, 1.0)),
    ])
    assert spin_until(executor, lambda: pub.get_subscription_count() >= 1)
    pub.publish(sent)
    assert spin_until(executor, lambda: len(received) >= 1)
    assert received == [sent]
    assert [t.child_frame_id for t in received[0].transforms] == ["base_link", "caster"]

    (info,) = [i for i in listener.get_publishers_info_by_topic("/tf")
               if i.node_name == "tf_broadcaster"]
    assert info.topic_type == "tf2_msgs/msg/TFMessage"
    assert rihs(info.topic_type_hash) == JAZZY_TFMESSAGE_HASH
    assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    assert info.qos_profile.durability == DurabilityPolicy.VOLATILE
    (sub_info,) = [i for i in broadcaster.get_subscriptions_info_by_topic("/tf")
                   if i.node_name == "tf_listener"]
    assert rihs(sub_info.topic_type_hash) == JAZZY_TFMESSAGE_HASH


def test_rosbags_jazzy_typestore_has_the_same_hash():
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    assert store.hash_rihs01("tf2_msgs/msg/TFMessage") == JAZZY_TFMESSAGE_HASH


def test_tf2_msgs_is_in_the_ament_index_as_venv_sh_exports_it(monkeypatch):
    from ament_index_python.packages import get_package_share_directory

    proc = subprocess.run(["bash", "-c", 'source tools/venv.sh && printf %s "$AMENT_PREFIX_PATH"'],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    monkeypatch.setenv("AMENT_PREFIX_PATH", proc.stdout)
    share = Path(get_package_share_directory("tf2_msgs"))
    assert (share / "msg" / "TFMessage.msg").is_file()
    assert (share / "package.xml").is_file()


# --- the build script's decisions, on a stand-in venv ------------------------------------

FAKE_PYTHON = r"""#!/bin/bash
# stand-in venv python: logs its calls; tf2_msgs imports only where $TF2_OK exists
echo "python $*" >> "$CALLS"
case "$*" in
  *tf2_msgs*) [ -e "$TF2_OK" ] && exit 0
              echo "ModuleNotFoundError: No module named 'tf2_msgs'" >&2; exit 1 ;;
esac
if [ "$1" = -m ] && [ "$2" = pip ]; then echo "pip (stand-in) ${*:3}"; exit 0; fi
exec "$REAL_PYTHON" "$@"
"""
FAKE_COLCON = r"""#!/bin/bash
# stand-in colcon: $COLCON_RESULT says what it does
echo "colcon $*" >> "$CALLS"
if [ "$COLCON_RESULT" = fail ]; then
  echo 'CMake Error at share/rosidl_default_generators/cmake/x.cmake:21 (find_package):'
  echo '  Could not find a package configuration file provided by "rosidl_core_generators"'
  exit 1
fi
prefix="$(echo "$*" | sed 's/.*--install-base \([^ ]*\).*/\1/')"
mkdir -p "$prefix/lib/python3.11/site-packages/tf2_msgs" "$prefix/share/tf2_msgs"
touch "$TF2_OK"
"""
WHEEL_CMAKE = ("set_target_properties(x PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "
               '"${_IMPORT_PREFIX}/include;/opt/python/cp311-cp311/include/python3.11;'
               '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include")\n')


class Standin:
    """A copy of the build script and its inputs, and a stand-in venv (python, colcon, one
    wheel CMake file naming the build machine's include dirs)."""

    def __init__(self, tmp_path: Path):
        self.root = tmp_path / "repo"
        (self.root / "tools").mkdir(parents=True)
        shutil.copy2(REPO / "tools" / "build_tf2_msgs.sh", self.root / "tools")
        shutil.copytree(REPO / "tools" / "interfaces", self.root / "tools" / "interfaces")
        shutil.copy2(REPO / "requirements-build.txt", self.root)
        self.venv = self.root / ".venv"
        (self.venv / "lib" / "python3.11" / "site-packages").mkdir(parents=True)
        (self.venv / ".wmr-stamp").write_text("0123456789abcdef\n")
        self.wheel_cmake = self.venv / "share" / "geometry_msgs" / "cmake" / "gExport.cmake"
        self.wheel_cmake.parent.mkdir(parents=True)
        self.wheel_cmake.write_text(WHEEL_CMAKE)
        for name, text in (("python", FAKE_PYTHON), ("colcon", FAKE_COLCON)):
            (self.venv / "bin").mkdir(exist_ok=True)
            (self.venv / "bin" / name).write_text(text)
            (self.venv / "bin" / name).chmod(0o755)
        self.calls = tmp_path / "calls"
        self.tf2_ok = tmp_path / "tf2_ok"
        self.env = {**os.environ, "CALLS": str(self.calls), "TF2_OK": str(self.tf2_ok),
                    "REAL_PYTHON": sys.executable, "COLCON_RESULT": "succeed"}

    def run(self, *args: str, **env: str) -> subprocess.CompletedProcess:
        self.calls.unlink(missing_ok=True)
        return subprocess.run(
            ["bash", str(self.root / "tools" / "build_tf2_msgs.sh"), *args, str(self.root),
             str(self.venv)], capture_output=True, text=True, timeout=60,
            env={**self.env, **env})

    def called(self) -> list[str]:
        return self.calls.read_text().splitlines() if self.calls.exists() else []

    @property
    def site(self) -> Path:
        return self.venv / "lib" / "python3.11" / "site-packages"


@pytest.fixture
def standin(tmp_path) -> Standin:
    return Standin(tmp_path)


def test_builds_nothing_where_tf2_msgs_imports(standin):
    standin.tf2_ok.touch()  # as on a ROS install
    proc = standin.run()
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert not any(c.startswith("colcon") or " pip " in c for c in standin.called())
    assert not (standin.venv / "ros_interfaces").exists()
    assert standin.run("--check").returncode == 0
    again = standin.run()
    assert again.returncode == 0 and standin.called() == []  # the stamp: not even python
    other_path = standin.run(PYTHONPATH="/elsewhere")  # another Python path: looked at again
    assert other_path.returncode == 0 and len(standin.called()) == 1


def test_builds_once_into_the_venv_then_reuses_it(standin):
    assert standin.run("--check").returncode == 1
    proc = standin.run()
    assert proc.returncode == 0, proc.stderr
    called = standin.called()
    assert sum(c.startswith("colcon ") for c in called) == 1
    assert any(c.startswith("python -m pip install") and "requirements-build.txt" in c
               for c in called)
    prefix = standin.venv / "ros_interfaces"
    colcon = next(c for c in called if c.startswith("colcon "))
    assert f"--install-base {prefix} " in colcon
    assert f"--base-paths {standin.root}/tools/interfaces/tf2_msgs " in colcon
    assert f"-DPython3_EXECUTABLE={standin.venv}/bin/python" in colcon
    # the hooks: Python path (.pth), libraries (a ros_*.libs dir the bootstrapper adds)
    assert (standin.site / "wmr_ros_interfaces.pth").read_text() == (
        f"{prefix}/lib/python3.11/site-packages\n")
    assert os.readlink(standin.site / "ros_wmr_interfaces.libs") == f"{prefix}/lib"
    # the wheel's CMake file now names this interpreter's include dirs
    patched = standin.wheel_cmake.read_text()
    assert "/opt/python" not in patched
    assert f";{sysconfig.get_paths()['include']};{numpy.get_include()}\"" in patched
    # reused: the next set-up does nothing, cheaply
    assert standin.run("--check").returncode == 0
    again = standin.run()
    assert again.returncode == 0 and again.stderr == "" and standin.called() == []
    # a change to the package is built again
    msg = standin.root / "tools" / "interfaces" / "tf2_msgs" / "msg" / "TFMessage.msg"
    msg.write_text(msg.read_text() + "# changed\n")
    standin.tf2_ok.unlink()
    assert standin.run().returncode == 0
    assert sum(c.startswith("colcon ") for c in standin.called()) == 1


def test_a_failing_build_says_what_is_missing_and_where_the_log_is(standin):
    proc = standin.run(COLCON_RESULT="fail")
    assert proc.returncode == 1
    *progress, last = proc.stderr.splitlines()
    log = standin.venv / "ros_interfaces.build" / "build.log"
    assert last == (f"wmr: error: building tf2_msgs failed (CMake package rosidl_core_generators "
                    f"not found); log: {log}")
    assert all(line.startswith("wmr: building tf2_msgs") for line in progress)
    assert "rosidl_core_generators" in log.read_text()
    assert not (standin.site / "wmr_ros_interfaces.pth").exists()
    assert standin.run("--check").returncode == 1  # not marked as built


def test_missing_build_tools_are_named_in_one_line(standin, tmp_path):
    bindir = tmp_path / "bin"  # this machine's commands, less cmake
    bindir.mkdir()
    for tool in Path("/usr/bin").iterdir():
        if tool.name != "cmake":
            (bindir / tool.name).symlink_to(tool)
    proc = standin.run(PATH=str(bindir))
    assert proc.returncode == 1
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"wmr: error: no tf2_msgs in {standin.venv}, and building it "
                               "needs cmake (")
    assert not any(c.startswith("colcon") or " pip " in c for c in standin.called())
    assert not (standin.venv / "ros_interfaces.build").exists()
