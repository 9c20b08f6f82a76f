"""The live view: a Foxglove WebSocket server (``foxglove-sdk``, no ROS needed) that relays
serialized ROS 2 messages as they are. Each topic is a channel of its ROS 2 type (a ``ros2msg``
schema with its dependencies, as MCAP holds it; CDR payloads), so Foxglove decodes and draws
them as it would from a ROS bridge: the URDF, /tf, the path, the markers, the plots.

No rclpy here: :mod:`wmr_control.nodes.foxglove_bridge` feeds it. The server runs on the SDK's
own threads; :meth:`LiveView.publish` only hands the bytes over. A latched topic's last message
(``robot_description``, ``/tf_static``, ``path``) is kept and sent to each client that
subscribes later, as a transient-local subscriber would get it. Malformed client messages and
subscriptions to unknown channels are answered by the SDK with a status message and logged.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from functools import lru_cache
from typing import Any

from wmr_control.base.spec import ParameterError

DEFAULT_PORT = 8765  # Foxglove's default for a WebSocket connection
LOCALHOST = "127.0.0.1"  # served on this machine only unless an address is given
SUBPROTOCOL = "foxglove.sdk.v1"  # what a client asks for (Foxglove's own app does)


class LiveViewError(Exception):
    """The server cannot start (the SDK missing, a port in use, a bad address): one line."""


def port_number(value: Any) -> int:
    """A TCP port (0: any free one), else ParameterError."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 65535:
        raise ParameterError(f"port must be an integer in 0..65535 (0: any free port), got "
                               f"{value!r}")
    return value


def bind_address(value: Any) -> str:
    """A host name or address to listen on, else ParameterError."""
    if not isinstance(value, str) or not value.strip() or any(c.isspace() for c in value):
        raise ParameterError(f"address must be a host name or an IP address (127.0.0.1: "
                               f"this machine only, 0.0.0.0: every interface), got {value!r}")
    return value


def url_of(host: str, port: int) -> str:
    """The URL a client on this machine opens: a wildcard bind is reached at 127.0.0.1, an
    IPv6 address goes in brackets."""
    if host in ("0.0.0.0", "::", ""):
        host = LOCALHOST
    return f"ws://[{host}]:{port}" if ":" in host else f"ws://{host}:{port}"


@lru_cache(maxsize=64)
def ros2msg_schema(msgtype: str) -> bytes:
    """The ``ros2msg`` definition of ``msgtype`` (``nav_msgs/msg/Odometry``) with every type
    it uses, separated as MCAP and Foxglove expect (ROS 2 Jazzy's definitions)."""
    from wmr_control.storage.bag_storage import typestore  # rosbags: when a topic comes

    try:
        text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    except Exception as exc:  # rosbags' TypesysError for a type it does not know
        raise LiveViewError(f"no definition of {msgtype}: {exc}") from None
    return text.encode()


class LiveView:
    """A Foxglove server for ROS 2 messages. ``port`` 0 takes a free port (see :attr:`port`)."""

    def __init__(self, host: str = LOCALHOST, port: int = DEFAULT_PORT,
                 name: str = "wmr_control",
                 on_demand: Callable[[str], None] | None = None) -> None:
        """``on_demand(topic)`` is called (on the server's thread) when a topic gets its first
        subscribed client: the feeder subscribes to what someone watches, and only then."""
        try:
            import foxglove
        except ImportError:
            raise LiveViewError("the live view needs foxglove-sdk (pip install "
                                "foxglove-sdk)") from None
        self._foxglove = foxglove
        self._on_demand = on_demand
        self._context = foxglove.Context()
        self._lock = threading.Condition()
        self._channels: dict[str, Any] = {}
        self._topic_of: dict[int, str] = {}  # channel id -> topic
        self._latched: dict[str, tuple[bytes, int | None] | None] = {}
        self._subscribers: dict[str, set[int]] = {}  # topic -> client ids
        self._early: dict[int, set[int]] = {}  # channel id -> clients, before it registered
        try:
            self._server = foxglove.start_server(
                name=name, host=host, port=port, context=self._context,
                server_listener=_Listener(self))
        except Exception as exc:  # the SDK's RuntimeError: address in use, cannot bind
            raise LiveViewError(f"cannot serve Foxglove on {host}:{port}: {exc}") from None
        self.host = host

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def url(self) -> str:
        """The WebSocket URL to open in Foxglove (Open connection, Foxglove WebSocket)."""
        return url_of(self.host, self.port)

    def add_topic(self, topic: str, msgtype: str, latched: bool = False) -> None:
        """Advertise ``topic`` (a fully qualified name) as a channel of ``msgtype`` to every
        client; once per topic."""
        with self._lock:
            if topic in self._channels:
                return
            if latched:  # before the channel exists: its first subscriber finds it latched
                self._latched[topic] = None
            self._subscribers[topic] = set()
        schema = self._foxglove.Schema(name=msgtype, encoding="ros2msg",
                                       data=ros2msg_schema(msgtype))
        # built (and advertised) outside the lock: the server's thread takes that lock in
        # on_subscribe, and the SDK may hold its own while it calls back
        channel = self._foxglove.Channel(topic, message_encoding="cdr", schema=schema,
                                         context=self._context)
        with self._lock:
            self._topic_of[channel.id()] = topic
            self._channels[topic] = channel
            early = self._early.pop(channel.id(), set())  # subscribed before this line
            self._subscribers[topic] |= early
            self._lock.notify_all()
        if early and self._on_demand is not None:
            self._on_demand(topic)

    @property
    def topics(self) -> list[str]:
        with self._lock:
            return list(self._channels)

    def publish(self, topic: str, data: bytes, log_time_ns: int | None = None) -> None:
        """Send one serialized message to the clients subscribed to ``topic`` (none: nothing
        is copied); a latched topic's message is also kept for later subscribers."""
        channel = self._channels.get(topic)
        if channel is None:
            return
        if topic in self._latched:
            payload = bytes(data)
            with self._lock:
                self._latched[topic] = (payload, log_time_ns)
            channel.log(payload, log_time=log_time_ns)
        elif channel.has_sinks():
            channel.log(bytes(data), log_time=log_time_ns)

    def subscribers(self, topic: str) -> int:
        """How many clients are subscribed to ``topic`` now."""
        with self._lock:
            return len(self._subscribers.get(topic, ()))

    def wait_for_subscribers(self, topics: Iterable[str], count: int = 1,
                             timeout: float = 10.0) -> bool:
        """Block until each of ``topics`` has ``count`` subscribed clients (or ``timeout``
        wall seconds): the point from which a client receives everything published."""
        wanted = list(topics)
        with self._lock:
            return self._lock.wait_for(
                lambda: all(len(self._subscribers.get(t, ())) >= count for t in wanted),
                timeout)

    def close(self) -> None:
        """Stop serving: every client is disconnected."""
        self._server.stop()
        with self._lock:
            channels, self._channels = list(self._channels.values()), {}
        for channel in channels:
            channel.close()

    # the SDK's listener (called on the server's thread) -------------------------------------

    def _subscribed(self, client_id: int, channel_id: int) -> None:
        with self._lock:
            topic = self._topic_of.get(channel_id)
            if topic is None:  # advertised a moment ago, not registered yet: add_topic will
                self._early.setdefault(channel_id, set()).add(client_id)
                return
            first = not self._subscribers[topic]
            self._subscribers[topic].add(client_id)
            kept = self._latched.get(topic)
            channel = self._channels.get(topic)
            self._lock.notify_all()
        if first and self._on_demand is not None:
            self._on_demand(topic)
        # to every subscriber of the channel (the SDK sends to a channel, not a client): the
        # same latched message again is harmless to those who had it; one that came while
        # this was sent goes out again after it, so the last thing sent is the newest
        while kept is not None and channel is not None:
            channel.log(kept[0], log_time=kept[1])
            with self._lock:
                newest = self._latched.get(topic)
            if newest is kept:
                break
            kept = newest

    def _unsubscribed(self, client_id: int, channel_id: int) -> None:
        with self._lock:
            topic = self._topic_of.get(channel_id)
            if topic is not None:
                self._subscribers[topic].discard(client_id)
                self._lock.notify_all()
            else:
                self._early.get(channel_id, set()).discard(client_id)


class _Listener:
    """The SDK's ``ServerListener``: subscriptions come and go (a client that disconnects is
    unsubscribed from everything)."""

    def __init__(self, view: LiveView) -> None:
        self._view = view

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._view._subscribed(client.id, channel.id)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self._view._unsubscribed(client.id, channel.id)
