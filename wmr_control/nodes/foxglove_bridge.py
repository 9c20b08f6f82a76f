"""``foxglove_bridge``: the running graph served live to Foxglove over its WebSocket protocol,
from the venv (``foxglove-sdk``; no ROS install, no C++ foxglove_bridge).

Every topic of the graph (``odom``, ``wheel_odom``, ``carrot``, ``path``, ``/tf``,
``/tf_static``, ``robot_description``, ``markers``, ``joint_states``, ``wheel_speed_ref``,
``motor_voltage``, ``tracking_error``, ``cmd_vel``, ``/diagnostics``) is taken serialized as
soon as it has a publisher and relayed unchanged as a channel of its ROS 2 type
(:mod:`wmr_control.storage.live_view`): Foxglove's 3D panel draws the URDF robot, the path, the
carrot and the markers, its plots ``e_l``, ``e_theta``, voltages and wheel speeds
(``docs/foxglove_layout.json``). Open ``ws://127.0.0.1:8765`` in Foxglove (Open connection,
Foxglove WebSocket).

A presentation node, off the control path: it publishes nothing to the graph; it advertises
each topic as soon as it has a publisher but subscribes to a data topic only once a client
first asks for it (no client, no reader: the graph pays nothing), then best effort (a slow view
never makes a publisher resend) with a short queue (a busy view drops old samples, never delays
new ones); the latched topics it takes at once, reliably, to hand their last message to each
client that comes.
"""

from __future__ import annotations

import threading
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from wmr_control.base.stop import as_process
from wmr_control.nodes.parameters import Extra, ParamBinding
from wmr_control.nodes.spin import run_node
from wmr_control.nodes.topic_discovery import (
    latched,
    message_class,
    new_publishers,
    subscription_qos,
)
from wmr_control.storage.bag import GRAPH_TOPICS, leading_stamp_ns, starts_with_stamp
from wmr_control.storage.live_view import (
    DEFAULT_PORT,
    LOCALHOST,
    LiveView,
    LiveViewError,
    bind_address,
    port_number,
)

#: What it serves (relative names, resolved in the node's namespace; /tf* are global).
LIVE_TOPICS = (*GRAPH_TOPICS, "/diagnostics")
DISCOVERY_PERIOD_S = 0.2  # wall time between looks for new topics
QUEUE_DEPTH = 10  # per topic: a view that falls behind drops the oldest samples


GROUPS: dict = {}  # no numeric parameters
EXTRAS = {
    "port": Extra(DEFAULT_PORT, "TCP port of the Foxglove WebSocket server (0: any free port, "
                  "logged); read at start", port_number, read_only=True),
    "address": Extra(LOCALHOST, "address it listens on: 127.0.0.1 this machine only, 0.0.0.0 "
                     "every interface; read at start", bind_address, read_only=True),
}


class FoxgloveBridge(Node):
    """Advertises the graph's topics to Foxglove as they appear; relays those a client
    watches (and the latched ones), message by message."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("foxglove_bridge", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS)
        s = self.params.settings
        self.wanted = {self.resolve_topic_name(t) for t in LIVE_TOPICS}
        self._subscriptions_by_topic: dict[str, Any] = {}
        self._advertised: dict[str, tuple[str, list[Any]]] = {}  # topic -> type, publishers
        self._demanded: set[str] = set()  # topics a client asked for (the server's thread)
        self._demand_lock = threading.Lock()
        try:  # LiveViewError (a port in use, no foxglove-sdk) ends the node in one line
            self.view: LiveView | None = LiveView(s.address, s.port,
                                                  name=f"wmr_control {self.get_namespace()}",
                                                  on_demand=self._on_demand)
        except LiveViewError:
            self.destroy_node()
            raise
        self.received = 0  # messages taken from the graph and relayed
        # the graph's time as its messages tell it (the latest header stamp: simulated time
        # where it runs on it, going back with a restarted run), the log time of the messages
        # without a header (/tf, markers)
        self.graph_ns = 0
        self.create_timer(DISCOVERY_PERIOD_S, self.discover,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.discover()
        self.get_logger().info(f"Foxglove: open {self.view.url} (Open connection, Foxglove "
                               "WebSocket); layout: docs/foxglove_layout.json")

    def discover(self) -> None:
        """Advertise every wanted topic that has a publisher now (a latched one subscribed at
        once), then subscribe to those clients asked for."""
        assert self.view is not None
        for topic, msgtype, infos in new_publishers(self, self.wanted, self._advertised):
            try:
                message_class(msgtype)
                self.view.add_topic(topic, msgtype, latched=latched(infos))
            except (LiveViewError, ImportError, AttributeError, ValueError) as exc:
                self.get_logger().warn(f"not serving {topic}: {exc}")
                self.wanted.discard(topic)
                continue
            self._advertised[topic] = (msgtype, infos)
            if latched(infos):
                self._subscribe(topic)
        self._subscribe_demanded()

    def _on_demand(self, topic: str) -> None:
        """A client subscribed to ``topic`` first (the server's thread): the node subscribes
        at its next discovery, on its own executor (within ``DISCOVERY_PERIOD_S``; the events
        executor takes no guard condition to wake it sooner)."""
        with self._demand_lock:
            self._demanded.add(topic)

    def _subscribe_demanded(self) -> None:
        with self._demand_lock:
            demanded = set(self._demanded)
        for topic in demanded & set(self._advertised):
            self._subscribe(topic)

    def _subscribe(self, topic: str) -> None:
        """Take ``topic`` from now on (once: a subscription is kept when its clients leave)."""
        if topic in self._subscriptions_by_topic:
            return
        msgtype, infos = self._advertised[topic]
        self._subscriptions_by_topic[topic] = self.create_subscription(
            message_class(msgtype), topic, self._relay_for(topic, msgtype),
            subscription_qos(infos, QUEUE_DEPTH, best_effort=True), raw=True)

    def relaying(self, topic: str) -> bool:
        """``topic`` (fully qualified) is subscribed and matched to a publisher: from here on
        what it publishes reaches the clients."""
        sub = self._subscriptions_by_topic.get(topic)
        return sub is not None and sub.get_publisher_count() > 0

    def _relay_for(self, topic: str, msgtype: str):
        view, clock = self.view, self.get_clock()
        assert view is not None
        stamped = starts_with_stamp(msgtype)

        def relay(data: bytes) -> None:
            self.received += 1
            stamp = leading_stamp_ns(msgtype, data) if stamped else None
            if stamp:
                self.graph_ns = stamp
            # one time line: the node's clock (simulated time with the graph) until a stamp
            # has come, never the SDK's wall clock beside simulated stamps
            view.publish(topic, data, stamp or self.graph_ns
                         or clock.now().nanoseconds or None)

        return relay

    def destroy_node(self) -> None:
        view = getattr(self, "view", None)
        if view is not None:
            view.close()
            self.view = None
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(FoxgloveBridge, args)


if __name__ == "__main__":
    raise SystemExit(as_process(main))
