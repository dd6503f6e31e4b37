"""The live view (/viewer): a Foxglove WebSocket server relaying the ROS graph's topics.

Starts the foxglove-sdk WebSocket server on ``host``:``port`` (Foxglove's default
127.0.0.1:8765) and offers every topic of the graph (found every ``discovery_period`` s, but
those matching ``exclude``) as a channel with its ``ros2msg`` schema and CDR messages exactly
as published (:mod:`formation_ctrl.recording.relay`). A topic is subscribed only while a
client is subscribed to its channel (checked every ``poll_period`` s), so the viewer costs the
stack nothing until someone watches, and with best-effort QoS when they do. Messages are
relayed with their sim time (header stamp, else the latest /clock), which the server also
broadcasts as its time (the Time capability): a Foxglove client follows the run's sim time.

Connect with the Foxglove app: Open connection -> Foxglove WebSocket -> ``ws://localhost:8765``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import foxglove
from foxglove.websocket import Capability
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock

from formation_ctrl.core.errors import FormationError
from formation_ctrl.recording.relay import (
    DEFAULT_EXCLUDE,
    ChannelSpec,
    channel_spec,
    excluded,
    log_time,
    relay_qos,
)
from formation_ctrl.recording.types import MessageTypes
from formation_ctrl.ros import interfaces as ifc
from formation_ctrl.ros.convert import import_message_type, stamp_ns
from formation_ctrl.ros.params import Param, load_parameters
from formation_ctrl.ros.qos import CLOCK_QOS, profile, spec_of
from formation_ctrl.ros.runner import StackNode, main_for


@dataclass(frozen=True)
class ViewerParams:
    """The node's parameters (see :data:`PARAMETERS`)."""

    host: str
    port: int
    exclude: tuple[str, ...]
    discovery_period: float
    poll_period: float


PARAMETERS = (
    Param('host', '127.0.0.1', 'address to listen on (0.0.0.0: every interface)'),
    Param('port', 8765, 'WebSocket port (0: any free port, logged)', low=0, high=65535),
    Param(
        'exclude',
        list(DEFAULT_EXCLUDE),
        'topics never offered (whole-name regular expressions)',
    ),
    Param('discovery_period', 1.0, 'look for new topics every [s] (wall)', 1e-3, 3600.0),
    Param('poll_period', 0.1, "follow the clients' subscriptions every [s] (wall)", 1e-3, 60.0),
)


class _Relay:
    """One topic: its channel and, while a client watches, its raw subscription."""

    def __init__(self, spec: ChannelSpec, context: foxglove.Context) -> None:
        self.spec = spec
        self.channel = foxglove.Channel(
            spec.topic,
            schema=foxglove.Schema(name=spec.type_name, encoding='ros2msg', data=spec.schema_data),
            message_encoding='cdr',
            context=context,
        )
        self.subscription: Subscription | None = None


class ViewerNode(StackNode):
    """Relays the graph's topics to Foxglove WebSocket clients (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(ifc.VIEWER_NODE)
        self.params = load_parameters(self, PARAMETERS, ViewerParams)
        self.types = MessageTypes()
        self.foxglove = foxglove.Context()
        self.relays: dict[str, _Relay] = {}
        self.unknown: set[str] = set()
        self.clock_ns = 0
        try:
            self.server = foxglove.start_server(
                name='formation_ctrl',
                host=self.params.host,
                port=self.params.port,
                capabilities=[Capability.Time],
                context=self.foxglove,
            )
        except RuntimeError as err:
            raise FormationError(
                f'cannot serve on {self.params.host}:{self.params.port}: {err}'
            ) from err
        self.create_subscription(Clock, ifc.CLOCK.name, self.clock_callback, CLOCK_QOS)
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.params.discovery_period, self.discovery_callback, clock=steady)
        self.create_timer(self.params.poll_period, self.poll_callback, clock=steady)
        self.discovery_callback()
        self.get_logger().info(
            f'Foxglove WebSocket server on ws://{self.params.host}:{self.server.port} '
            '(Foxglove: Open connection -> Foxglove WebSocket)'
        )

    def clock_callback(self, msg: Clock) -> None:
        self.clock_ns = stamp_ns(msg.clock)
        self.server.broadcast_time(self.clock_ns)

    def discovery_callback(self) -> None:
        """Offer a channel for every topic of the graph not seen yet."""
        for topic, type_names in self.get_topic_names_and_types():
            if topic in self.relays or topic in self.unknown or not type_names:
                continue
            if excluded(topic, self.params.exclude):
                continue
            spec = channel_spec(self.types, topic, type_names[0])
            if spec is None:
                self.unknown.add(topic)
                self.get_logger().warning(
                    f'{topic}: no definition of {type_names[0]}; not offered'
                )
                continue
            self.relays[topic] = _Relay(spec, self.foxglove)

    def poll_callback(self) -> None:
        """Subscribe to the topics clients watch, and leave those nobody watches."""
        for topic, relay in self.relays.items():
            watched = relay.channel.has_sinks()
            if watched and relay.subscription is None:
                offered = [
                    spec_of(i.qos_profile) for i in self.get_publishers_info_by_topic(topic)
                ]
                known = ifc.topic_of(topic)
                relay.subscription = self.create_subscription(
                    import_message_type(relay.spec.type_name),
                    topic,
                    self._relay_callback(relay),
                    profile(relay_qos(offered, None if known is None else known.qos)),
                    raw=True,
                )
            elif not watched and relay.subscription is not None:
                self.destroy_subscription(relay.subscription)
                relay.subscription = None

    def _relay_callback(self, relay: _Relay) -> Any:
        def relay_callback(data: bytes) -> None:
            relay.channel.log(data, log_time=log_time(relay.spec, data, self.clock_ns))

        return relay_callback

    def on_finish(self) -> None:
        self.server.stop()
        for relay in self.relays.values():
            relay.channel.close()


main = main_for(ViewerNode, 'viewer')

if __name__ == '__main__':
    main()
