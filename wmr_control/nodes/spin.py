"""Spinning nodes: one node until a stop request (``run_node``, every executable's main), a
graph in slices that a stop can end (``spin_in_slices``), and ROS arguments stripped from argv."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import rclpy
import rclpy.logging
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.utilities import remove_ros_args

from wmr_control.base.spec import ParameterError
from wmr_control.base.stop import StopRequest
from wmr_control.storage.live_view import LiveViewError

# main() --------------------------------------------------------------------------------------

SPIN_SLICE_S = 0.05  # wall seconds between looks for a stop request


DRAIN_S = 0.3  # wall seconds a node with ``drain_on_stop`` keeps taking messages after a stop


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Spin one node (events executor) until Ctrl-C / SIGTERM; the node's ``shutdown()`` runs
    while the context is still valid (so, e.g., a last zero voltage can go out)."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    with StopRequest() as stop:  # the handlers before it come back after (base.stop.as_process
        return _spin(factory, stop)  # ignores further stops where the node is the process)


def _spin(factory: Callable[[], Node], stop: StopRequest) -> int:
    node = executor = None
    status = 0
    try:
        node = factory()
        executor = EventsExecutor()
        executor.add_node(node)
        while rclpy.ok() and stop.signal is None:
            executor.spin_once(timeout_sec=SPIN_SLICE_S)
        if getattr(node, "drain_on_stop", False):
            end = time.monotonic() + DRAIN_S
            while rclpy.ok() and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.02)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as exc:
        name = getattr(factory, "__name__", "node")
        rclpy.logging.get_logger(name).error(f"invalid parameters: {exc}")
        status = 1
    except LiveViewError as exc:  # the live view cannot serve (a port in use)
        rclpy.logging.get_logger(getattr(factory, "__name__", "node")).error(str(exc))
        status = 1
    finally:
        if node is not None:
            shutdown = getattr(node, "shutdown", None)
            if shutdown is not None and rclpy.ok():
                shutdown()
            if executor is not None:  # the executor lets go first (ros2/rclpy#1644)
                executor.remove_node(node)
                executor.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return status


def spin_in_slices(executor: Any, node: Node, end: Future, carry_on: Callable[[], bool]) -> None:
    """Spin ``executor`` until ``end`` is done or ``carry_on()`` (called every
    ``SPIN_SLICE_S`` wall seconds) is false, the executor running on in C++ in between. The
    events executor does not return at ``spin_until_future_complete``'s timeout while callbacks
    keep coming (a lockstep graph is never idle: a Ctrl-C went unseen until the end of the
    run), so a steady-clock timer on ``node`` ends each slice."""
    current = [Future()]

    def end_slice(*_: object) -> None:
        if not current[0].done():
            current[0].set_result(None)

    end.add_done_callback(end_slice)
    ticker = node.create_timer(SPIN_SLICE_S, end_slice,
                               clock=Clock(clock_type=ClockType.STEADY_TIME))
    try:
        while not end.done() and carry_on():
            executor.spin_until_future_complete(current[0])
            current[0] = Future()
    finally:
        node.destroy_timer(ticker)


def without_ros_args(argv: list[str]) -> list[str]:
    """``argv`` without its ROS arguments (``--ros-args ... [--]``), as rclpy reads them."""
    return remove_ros_args(argv)
