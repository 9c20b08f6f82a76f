"""Small helpers for the in-process ROS tests."""

import re
import threading
import time
from pathlib import Path

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter

from wmr_control.nodes.carrot import Carrot
from wmr_control.nodes.fbl_controller import FblController
from wmr_control.nodes.pid_controller import PidController
from wmr_control.nodes.sim_plant import SimPlant

REPO = Path(__file__).resolve().parents[1]
# setup.py's console scripts: what pip puts in .venv/bin and colcon in lib/wmr_control
EXECUTABLES = tuple(re.findall(r'"(\w+) = wmr_control[\w.]*:\w+"',
                              (REPO / "setup.py").read_text()))


def spin_for(executor, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)


def spin_until(executor, condition, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        executor.spin_once(timeout_sec=0.02)
    return condition()


def let_go(executor, *nodes):
    """``executor`` gives ``nodes`` up and shuts down, then they are destroyed: an
    EventsExecutor left holding destroyed nodes can crash the process when it is collected
    later (ros2/rclpy#1644's pattern; twice in a day of loaded runs, at random later tests)."""
    for node in nodes:
        executor.remove_node(node)
    executor.shutdown()
    for node in nodes:
        node.destroy_node()


class Collector:
    """Keeps every message received on a topic."""

    def __init__(self, node, msg_type, topic, qos=10):
        self.messages = []
        node.create_subscription(msg_type, topic, self.messages.append, qos)


class TwoExecutors:
    """sim_plant spun by a thread of its own (like its own process; ``frozen`` stops it, as
    SIGSTOP would), the rest by the test's thread (:meth:`spin`)."""

    def _start_plant_thread(self):
        self.frozen = threading.Event()
        self.plant_lock = threading.Lock()
        self.running = True
        self.thread = threading.Thread(target=self._spin_plant, daemon=True)
        self.thread.start()

    def _spin_plant(self):
        while self.running:
            if self.frozen.is_set():
                time.sleep(0.001)  # a frozen process: nothing runs
                continue
            with self.plant_lock:
                self.plant_ex.spin_once(timeout_sec=0.005)

    def spin(self, seconds=None, until=None, timeout=10.0):
        end = time.monotonic() + (seconds if seconds is not None else timeout)
        while time.monotonic() < end:
            if until is not None and until():
                return True
            self.ex.spin_once(timeout_sec=0.005)
        return until() if until is not None else True

    def _stop_plant_thread(self):
        self.running = False
        self.thread.join(timeout=30)
        assert not self.thread.is_alive(), "the plant's thread still spins its executor"

    def _let_go(self, nodes):
        """Both executors give their nodes up and shut down before the nodes are destroyed:
        an EventsExecutor left holding destroyed nodes can crash the process later, when it
        is collected (a SIGSEGV at a random later test, twice in a day of loaded runs)."""
        for ex in (self.plant_ex, self.ex):
            for node in ex.get_nodes():
                ex.remove_node(node)
            ex.shutdown()
        for node in nodes:
            if node is not None:
                node.destroy_node()


class Graph(TwoExecutors):
    """sim_plant spun by its own thread (like its own process, and the test can freeze it
    alone), the rest of the graph and the test's probe node by the test's thread."""

    def __init__(self, context, plant_params=(), follower_params=(), trajectory="lemniscate"):
        self.context = context
        self.plant = SimPlant(context=context, held=True,
                              parameter_overrides=list(plant_params))
        carrot = [Parameter("trajectory", value=trajectory), *follower_params]
        self.carrot = Carrot(context=context, parameter_overrides=carrot)
        self.fbl = FblController(context=context, parameter_overrides=list(follower_params))
        self.pid = PidController(context=context, parameter_overrides=list(follower_params))
        self.watcher = rclpy.create_node("probe", context=context)  # the test's own node
        self.plant_ex = EventsExecutor(context=context)
        self.plant_ex.add_node(self.plant)
        self.ex = EventsExecutor(context=context)
        for n in (self.carrot, self.fbl, self.pid, self.watcher):
            self.ex.add_node(n)
        self._start_plant_thread()
        self.spin(until=lambda: self.plant.count_subscribers("motor_voltage") >= 1
                  and self.pid.count_subscribers("joint_states") >= 1)
        with self.plant_lock:
            self.plant.release()

    def restart(self, name, factory):
        """Destroy node ``name`` (a kill) and start ``factory()`` in its place."""
        if name == "plant":
            with self.plant_lock:  # a new executor too (see below)
                self.plant_ex.remove_node(self.plant)
                self.plant_ex.shutdown()
                self.plant.destroy_node()
                self.plant = factory()
                self.plant_ex = EventsExecutor(context=self.context)
                self.plant_ex.add_node(self.plant)
            return self.plant
        old = getattr(self, name)
        # a new executor: the old one may still hold events of the destroyed node's timers
        nodes = [n for n in (self.carrot, self.fbl, self.pid, self.watcher) if n is not old]
        for n in (*nodes, old):
            self.ex.remove_node(n)
        self.ex.shutdown()
        old.destroy_node()
        setattr(self, name, factory())
        self.ex = EventsExecutor(context=self.context)
        for n in (*nodes, getattr(self, name)):
            self.ex.add_node(n)
        return getattr(self, name)

    def close(self):
        self._stop_plant_thread()
        self._let_go((self.plant, self.carrot, self.fbl, self.pid, self.watcher))


class BaseGraph(TwoExecutors):
    """The simulated diff-drive base: sim_plant on its own thread (as in :class:`Graph`),
    pid_controller, diff_drive and the test's probe on the test's thread. ``lockstep``: the
    three in lockstep on sim_plant's /clock (the probe on it too)."""

    def __init__(self, context, plant_params=(), drive_params=(), lockstep=False):
        from wmr_control.nodes.diff_drive import DiffDrive

        self.context = context
        sim = [Parameter("use_sim_time", value=True)] if lockstep else []
        mode = [Parameter("lockstep", value=True)] if lockstep else []
        self.plant = SimPlant(context=context, held=True,
                              parameter_overrides=[*mode, *plant_params])
        self.pid = PidController(context=context, parameter_overrides=[*mode, *sim])
        self.drive = DiffDrive(context=context, parameter_overrides=[*mode, *sim,
                                                                     *drive_params])
        self.watcher = rclpy.create_node("probe", context=context, parameter_overrides=sim)
        self.plant_ex = EventsExecutor(context=context)
        self.plant_ex.add_node(self.plant)
        self.ex = EventsExecutor(context=context)
        for n in (self.pid, self.drive, self.watcher):
            self.ex.add_node(n)
        self._start_plant_thread()
        self.spin(until=lambda: self.plant.count_subscribers("motor_voltage") >= 1
                  and self.plant.count_subscribers("joint_states") >= 2
                  and self.pid.count_publishers("wheel_speed_ref") >= 1)
        with self.plant_lock:
            self.plant.release()

    def close(self):
        self._stop_plant_thread()
        self._let_go((self.plant, self.pid, self.drive, self.watcher))
