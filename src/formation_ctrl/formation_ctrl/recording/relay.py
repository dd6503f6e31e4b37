"""What the live view relays, with which schema, QoS and time (pure: no rclpy, no server).

The Foxglove bridge (:mod:`formation_ctrl.recording.foxglove_bridge_node`) offers every topic
of the ROS graph (but :data:`DEFAULT_EXCLUDE`) as a Foxglove channel: CDR messages exactly as
published, with the type's ``ros2msg`` definition as schema (:class:`ChannelSpec`, from
:class:`~formation_ctrl.recording.types.MessageTypes`, the text a bag stores). Its policies:

* **QoS** (:func:`relay_qos`): a latched topic (kept 1 deep and transient local, such as
  /tf_static, /clock, the markers: the stack's interface table says which) is subscribed
  reliable and transient local, so a
  viewer that connects late still gets the last sample; every other topic with
  :data:`~formation_ctrl.ros.interfaces.VIEWER_QOS` (best effort, volatile), so the stack's
  publishers never wait for the viewer nor keep a backlog for it;
* **time** (:func:`log_time`): a message's time on the channel is its header stamp when its
  first field is a ``std_msgs/Header`` (sim time for the stack), else the latest /clock time
  (0 before the first): the view runs on sim time, as a node with ``use_sim_time`` does.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.types import MessageTypes, stamp_ns
from formation_ctrl.ros.interfaces import VIEWER_QOS, QosSpec

__all__ = [
    'DEFAULT_EXCLUDE',
    'ChannelSpec',
    'channel_spec',
    'excluded',
    'log_time',
    'relay_qos',
]

#: Topics never offered (regular expressions matched against the whole name).
DEFAULT_EXCLUDE = ('/parameter_events',)
_HEADER = 'std_msgs/Header '


@dataclass(frozen=True)
class ChannelSpec:
    """One relayed topic: its ROS type (``pkg/msg/Name``, also the schema name), its
    ``ros2msg`` definition, and whether its first field is a Header (its stamp is its time)."""

    topic: str
    type_name: str
    definition: str
    stamped: bool

    @property
    def schema_data(self) -> bytes:
        return self.definition.encode()


def channel_spec(types: MessageTypes, topic: str, type_name: str) -> ChannelSpec | None:
    """The channel of a topic, or None if no definition of its type is found."""
    try:
        definition = types.definition(type_name)
    except BagError:
        return None
    return ChannelSpec(topic, type_name, definition, _first_field(definition).startswith(_HEADER))


def _first_field(definition: str) -> str:
    """The first field line of a ``ros2msg`` text (constants, ``NAME=value``, skipped)."""
    for line in definition.splitlines():
        if line.startswith('==='):
            break
        if line.strip() and '=' not in line:
            return line
    return ''


def excluded(topic: str, patterns: Sequence[str] = DEFAULT_EXCLUDE) -> bool:
    """True if ``topic`` matches one of ``patterns`` (whole-name regular expressions)."""
    return any(re.fullmatch(p, topic) for p in patterns if p)


def relay_qos(offered: Sequence[QosSpec], known: QosSpec | None = None) -> QosSpec:
    """The profile to subscribe with, given what the topic's publishers offer and, for a topic
    of the stack's table, the profile the table gives it (``known``).

    Discovery reports reliability and durability but not the history depth, so whether a
    topic is latched (kept 1 deep) is the table's to say; a topic it does not know counts as
    latched only if the depth it reports is 1.
    """
    shape = [known] if known is not None else list(offered)
    publishers = list(offered) or shape
    latched = (
        bool(shape)
        and all(s.history == 'keep_last' and 0 < s.depth <= 1 for s in shape)
        and all(
            s.durability == 'transient_local' and s.reliability == 'reliable'
            for s in (*publishers, *shape)
        )
    )
    return QosSpec('reliable', 'transient_local', 'keep_last', 1) if latched else VIEWER_QOS


def log_time(spec: ChannelSpec, data: bytes | memoryview, clock_ns: int) -> int:
    """The time [ns] a message of ``spec`` is shown at (see the module docstring)."""
    return stamp_ns(data) if spec.stamped else int(clock_ns)
