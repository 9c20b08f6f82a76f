"""Small helpers for the in-process ROS tests."""

import time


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


class Collector:
    """Keeps every message received on a topic."""

    def __init__(self, node, msg_type, topic, qos=10):
        self.messages = []
        node.create_subscription(msg_type, topic, self.messages.append, qos)
