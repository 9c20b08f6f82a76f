"""A headless Foxglove WebSocket client for the tests and the benchmark: it connects with the
SDK's subprotocol, learns the advertised channels, subscribes by topic, keeps what arrives, and
decodes each payload with mcap-ros2-support from the schema the server advertised (a reader
independent of both rclpy and rosbags)."""

from __future__ import annotations

import json
import struct
import threading
import time
from collections import defaultdict
from collections.abc import Iterable
from types import SimpleNamespace
from typing import Any

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # binary opcode: u32 subscription id, u64 log time (ns), payload


class LiveClient:
    """One connection; :meth:`start` receives on a thread of its own until the server closes
    the connection or :meth:`close`."""

    def __init__(self, url: str, timeout: float = 10.0) -> None:
        self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout, max_size=None)
        self.ws.__enter__()  # closed by close() (websockets wants the context manager's entry)
        self.server_info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> its advertisement
        self.messages: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
        self.status: list[dict[str, Any]] = []
        self._topic_of: dict[int, str] = {}  # subscription id -> topic
        self._next_id = 1
        self._lock = threading.Condition()
        self._thread: threading.Thread | None = None
        self.closed = False

    def _take(self, frame: str | bytes) -> None:
        if isinstance(frame, bytes):
            if frame and frame[0] == MESSAGE_DATA:
                sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                with self._lock:
                    topic = self._topic_of.get(sub_id)
                    if topic is not None:
                        self.messages[topic].append((log_time, frame[13:]))
                        self._lock.notify_all()
            return
        msg = json.loads(frame)
        with self._lock:
            if msg.get("op") == "serverInfo":
                self.server_info = msg
            elif msg.get("op") == "advertise":
                for channel in msg["channels"]:
                    self.channels[channel["topic"]] = channel
            elif msg.get("op") == "status":
                self.status.append(msg)
            self._lock.notify_all()

    def wait_for_channels(self, topics: Iterable[str], timeout: float = 10.0) -> None:
        """Read until each of ``topics`` is advertised (before :meth:`start`)."""
        wanted = set(topics)
        end = time.monotonic() + timeout
        while not wanted <= set(self.channels):
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"not advertised: {sorted(wanted - set(self.channels))} "
                                   f"(advertised: {sorted(self.channels)})")
            self._take(self.ws.recv(timeout=left))

    def subscribe(self, topics: Iterable[str]) -> None:
        subscriptions = []
        with self._lock:
            for topic in topics:
                self._topic_of[self._next_id] = topic
                subscriptions.append({"id": self._next_id,
                                      "channelId": self.channels[topic]["id"]})
                self._next_id += 1
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def send_raw(self, data: str | bytes) -> None:
        self.ws.send(data)

    def start(self) -> LiveClient:
        self._thread = threading.Thread(target=self._receive, daemon=True)
        self._thread.start()
        return self

    def _receive(self) -> None:
        try:
            for frame in self.ws:
                self._take(frame)
        except ConnectionClosed:
            pass
        finally:
            with self._lock:
                self.closed = True
                self._lock.notify_all()

    def wait_for(self, topic: str, count: int = 1, timeout: float = 10.0) -> bool:
        """Block until ``count`` messages of ``topic`` arrived (the receiving thread runs), or
        the connection closed; whether they did."""
        with self._lock:
            self._lock.wait_for(lambda: len(self.messages[topic]) >= count or self.closed,
                                timeout)
            return len(self.messages[topic]) >= count

    def wait_closed(self, timeout: float = 10.0) -> bool:
        with self._lock:
            return self._lock.wait_for(lambda: self.closed, timeout)

    def decoded(self, topic: str) -> list[tuple[int, SimpleNamespace]]:
        """``(log time, message)`` of every message of ``topic``, decoded from the schema the
        server advertised for it."""
        channel = self.channels[topic]
        assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg"
        decode = DecoderFactory().decoder_for("cdr", Schema(
            id=channel["id"], name=channel["schemaName"], encoding="ros2msg",
            data=channel["schema"].encode()))
        assert decode is not None
        with self._lock:
            kept = list(self.messages[topic])
        return [(t, decode(payload)) for t, payload in kept]

    def close(self) -> None:
        self.ws.close()
        if self._thread is not None:
            self._thread.join(timeout=10)
