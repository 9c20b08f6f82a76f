"""Shared fixtures and the markers of what a test needs. Each ROS test runs on a DDS domain of
its own, localhost only.

Markers, set here from what each test uses: ``ros`` (rclpy: nodes, a context, messages),
``subprocess`` (starts ``wmr``, a node or another program), ``realtime`` (set by hand: a
claim on the wall clock); ``core`` is every other test — the pure core, deterministic and
fast: ``./run-tests -m core``."""

import fcntl
import inspect
import itertools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import pytest

from wmr_control.model.robot import RobotParams

# A suite started as a background job (``&``, nohup, some CI runners) inherits SIGINT (and
# SIGHUP) ignored, and so would every process it starts: the tests of stops would test nothing.
# Python's defaults come back, for this process and (inherited) for those it starts.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
if signal.getsignal(signal.SIGHUP) == signal.SIG_IGN:
    signal.signal(signal.SIGHUP, signal.SIG_DFL)

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _keep_pytests_faulthandler() -> None:
    """rclpy's EventsExecutor calls ``faulthandler.enable()`` on the ``sys.stderr`` of the
    moment, which inside a test is pytest's capture: a crash's traceback went there and was
    lost with the process. pytest's own handler writes to the real stderr; keep it, so a
    SIGSEGV names its test and its threads in the suite's output."""
    import faulthandler

    enable = faulthandler.enable

    def enable_unless_enabled(*args: Any, **kwargs: Any) -> None:
        if args or kwargs or not faulthandler.is_enabled():
            enable(*args, **kwargs)

    faulthandler.enable = enable_unless_enabled


_keep_pytests_faulthandler()

DOMAINS = list(range(1, 101))  # the ROS_DOMAIN_IDs tests take turns on (0: a user's default)
DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "wmr_control-test-domains"
_start = os.getpid() % len(DOMAINS)  # concurrent suites start apart (the locks keep them apart)
_next_domains = itertools.cycle(DOMAINS[_start:] + DOMAINS[:_start])


def _claim_domain() -> tuple[int, int]:
    """The next domain no other test (of this or a concurrent suite) holds, and its lock."""
    DOMAIN_LOCKS.mkdir(exist_ok=True)
    for _ in range(len(DOMAINS)):
        domain = next(_next_domains)
        fd = os.open(DOMAIN_LOCKS / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return domain, fd
        except BlockingIOError:
            os.close(fd)
    pytest.fail(f"every ROS domain in {DOMAINS} is held by another test")


# The session's own domain, held for the whole session: what runs outside a test (a module's
# fixture recording a run) is on it, and no test of this suite or another takes it.
SESSION_DOMAIN, _session_lock = _claim_domain()
os.environ["ROS_DOMAIN_ID"] = str(SESSION_DOMAIN)


@pytest.fixture(autouse=True)
def ros_domain(request):
    """A ROS test (and what it starts) gets a domain no earlier test of this suite used last,
    and that no test of a concurrent suite holds: nothing of another test can reach it."""
    if not any(request.node.get_closest_marker(m) for m in ("ros", "subprocess")):
        yield None
        return
    domain, fd = _claim_domain()
    before = os.environ["ROS_DOMAIN_ID"]
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    try:
        yield domain
    finally:
        os.environ["ROS_DOMAIN_ID"] = before
        os.close(fd)  # releases the lock


@pytest.fixture
def context():
    """A fresh rclpy context for one test (nodes take ``context=context``)."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


NODE_EXECUTABLES = ("sim_plant", "carrot", "fbl_controller", "pid_controller", "markers",
                    "diff_drive", "foxglove_bridge")
STOP_GRACE_S = 10.0  # s a process left running at teardown gets after SIGINT before SIGKILL


class Processes:
    """The processes one test starts — ``wmr`` (through its console entry), a node executable,
    or any argv — each in a session of its own, in this test's ROS domain; whatever is still
    running at teardown gets SIGINT, then SIGKILL: none outlives its test."""

    def __init__(self) -> None:
        self.started: list[subprocess.Popen] = []

    @staticmethod
    def command(name: str, *args: str) -> list[str]:
        if name == "wmr":
            return [sys.executable, "-m", "wmr_control.cli.entry", *args]
        if name in NODE_EXECUTABLES:
            return [sys.executable, "-m", f"wmr_control.nodes.{name}", *args]
        return [name, *args]

    def start(self, name: str, *args: str, **popen: Any) -> subprocess.Popen:
        """Start ``name`` (pipes for stdout and stderr, text) and keep it for teardown."""
        popen = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True,
                 "start_new_session": True, **popen}
        proc = subprocess.Popen(self.command(name, *args), **popen)
        self.started.append(proc)
        return proc

    def run(self, name: str, *args: str, timeout: float = 300,
            **kw: Any) -> subprocess.CompletedProcess:
        """Run ``name`` to its end (output captured as text)."""
        kw = {"capture_output": True, "text": True, **kw}
        return subprocess.run(self.command(name, *args), timeout=timeout, **kw)

    def close(self) -> None:
        for proc in self.started:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(STOP_GRACE_S)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            for stream in (proc.stdout, proc.stderr, proc.stdin):
                if stream is not None:
                    stream.close()


@pytest.fixture
def processes():
    """Start ``wmr`` and node processes (:class:`Processes`); none is left running after."""
    started = Processes()
    yield started
    started.close()


LEAK_GRACE_S = 5.0  # s a test's threads and processes get to end after it
LONG_LIVED = ("forkserver", "resource_tracker")  # multiprocessing's own, one per session
LONG_LIVED_THREADS = ("Dask-Offload",)  # distributed's process-wide offload pool


def _children() -> dict[int, str]:
    import psutil

    out = {}
    for child in psutil.Process().children(recursive=True):
        try:
            out[child.pid] = " ".join(child.cmdline())
        except psutil.Error:  # ended meanwhile
            continue
    return out


@pytest.fixture(autouse=True)
def nothing_left_behind():
    """After each test no thread or process it started is still running (within a grace of
    LEAK_GRACE_S): a leak fails the test that leaked, not a later one by its load."""
    import threading
    import time

    threads = set(threading.enumerate())
    children = set(_children())
    yield
    end = time.monotonic() + LEAK_GRACE_S
    while True:
        # a _DummyThread is a native thread that called into Python (foxglove-sdk's runtime,
        # one per process): Python never started it, and keeps its entry for good
        extra_threads = [th for th in threading.enumerate() if th not in threads and th.is_alive()
                         and not th.name.startswith(LONG_LIVED_THREADS)
                         and not isinstance(th, threading._DummyThread)]
        extra = {pid: cmd for pid, cmd in _children().items() if pid not in children
                 and not any(word in cmd for word in LONG_LIVED)}
        if not (extra_threads or extra) or time.monotonic() > end:
            break
        time.sleep(0.05)  # polling for the end of what the test started, bounded
    assert not extra, f"processes left running: {extra}"
    assert not extra_threads, f"threads left running: {[th.name for th in extra_threads]}"


@pytest.fixture(autouse=True)
def stop_handlers_kept():
    """A test leaves the stop signals' handlers as it found them (a test that ran a process's
    whole work in-process, ``as_process``, would leave later ones, and the processes they start,
    unable to stop): they are put back, and the test that changed them fails."""
    from wmr_control.base.stop import STOP_SIGNALS

    before = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    yield
    changed = [signal.Signals(s).name for s, h in before.items() if signal.getsignal(s) != h]
    for s, handler in before.items():
        signal.signal(s, handler)
    assert not changed, f"stop handlers left changed: {changed}"


@pytest.fixture
def robot() -> RobotParams:
    return RobotParams()


@pytest.fixture
def ideal_motor_robot() -> RobotParams:
    """No Coulomb friction, stiction, dead zone or current limit: the linear motor of Fig. 2."""
    return RobotParams().replace({"motor.coulomb_friction": 0.0, "motor.stiction_torque": 0.0,
                                  "motor.dead_zone": 0.0, "motor.current_limit": 0.0})


REPO = Path(__file__).resolve().parents[1]
SKIP = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "__pycache__",
                              "*.egg-info", ".pytest_cache", ".ruff_cache", ".hypothesis",
                              "_blocks_*")  # a clone has no blocks compiled ahead of time


@pytest.fixture(scope="session")
def colcon_install(tmp_path_factory) -> Path:
    """The package built by colcon into a temporary workspace; its install/ folder."""
    colcon = shutil.which("colcon") or str(Path(sys.executable).with_name("colcon"))
    if not Path(colcon).exists():
        pytest.fail("colcon is not installed (requirements.txt brings colcon-common-extensions)")
    ws = tmp_path_factory.mktemp("ws")
    shutil.copytree(REPO, ws / "src" / "wmr_control", ignore=SKIP)
    proc = subprocess.run([colcon, "build", "--event-handlers", "console_direct-"], cwd=ws,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws / "install"


# Markers -------------------------------------------------------------------------------------

ROS_FIXTURES = {"context"}
PROCESS_FIXTURES = {"colcon_install", "processes"}
PROCESS_WORDS = ("subprocess.", "Popen", "pexpect", "Processes()", "multiprocessing",
                 "pool(", "_results_local(", "LocalCluster(", "workers=2")


ROS_MODULES = ("rclpy", "wmr_control.nodes", "ros_helpers", "nav_msgs", "sensor_msgs",
               "geometry_msgs", "std_msgs")


def _uses_ros(module) -> bool:
    """Whether the test module holds a ROS module, or a name defined in one."""
    def where(value) -> str:
        return str(getattr(value, "__name__", "") if inspect.ismodule(value)
                   else getattr(value, "__module__", "") or "")

    return any(where(v).startswith(ROS_MODULES) for v in vars(module).values())


def _starts_processes(fn, module) -> bool:
    """Whether ``fn``, or a function of its module that it names, starts a process."""
    seen = [fn]
    code = getattr(fn, "__code__", None)
    names = set(code.co_names) if code else set()
    for const in (code.co_consts if code else ()):
        if inspect.iscode(const):
            names |= set(const.co_names)
    seen += [vars(module)[n] for n in names if inspect.isfunction(vars(module).get(n))]
    for f in seen:
        try:
            source = inspect.getsource(f)
        except (OSError, TypeError):
            continue
        if any(w in source for w in PROCESS_WORDS):
            return True
    return False


def pytest_collection_modifyitems(config, items):
    for item in items:
        fixtures = set(getattr(item, "fixturenames", ()))
        module = item.module
        if fixtures & ROS_FIXTURES or _uses_ros(module):
            item.add_marker(pytest.mark.ros)
        used = [item.function] + [d.func for defs in item._fixtureinfo.name2fixturedefs.values()
                                  for d in defs if d.baseid]  # the test's own and its fixtures
        if fixtures & PROCESS_FIXTURES or any(_starts_processes(f, module) for f in used):
            item.add_marker(pytest.mark.subprocess)
        if not any(item.get_closest_marker(m) for m in ("ros", "subprocess", "realtime")):
            item.add_marker(pytest.mark.core)
