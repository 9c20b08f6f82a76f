#!/usr/bin/env python3
"""A Foxglove client in a process of its own, for bench/graph.py: it subscribes to every topic
the server at URL advertises, then reads everything (``read``) or nothing (``slow``: a client
that stopped reading, its socket filling) until SIGTERM; it prints the messages it received."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from foxglove_client import LiveClient  # noqa: E402

TOPICS = ["/odom", "/tf", "/motor_voltage", "/robot_description"]


def main() -> int:
    url, mode = sys.argv[1], sys.argv[2]
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    client = LiveClient(url, timeout=30)
    client.wait_for_channels(TOPICS, 30)
    if mode == "read":
        client.start()
    client.subscribe(list(client.channels))
    print("subscribed", flush=True)
    stop.wait()
    received = sum(len(m) for m in client.messages.values())
    print(f"received {received}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
