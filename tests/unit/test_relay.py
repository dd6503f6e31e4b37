"""What the live view relays (formation_ctrl.recording.relay): schemas, QoS, times."""

from __future__ import annotations

import pytest
from rclpy.serialization import serialize_message

from formation_ctrl.recording.relay import (
    ChannelSpec,
    channel_spec,
    excluded,
    log_time,
    relay_qos,
)
from formation_ctrl.recording.types import MessageTypes
from formation_ctrl.ros import interfaces as ifc
from formation_ctrl.ros.convert import time_msg
from formation_ctrl.ros.interfaces import QosSpec
from formation_ctrl.ros.tf import robot_transforms

TYPES = MessageTypes()


@pytest.mark.parametrize(
    ('type_name', 'stamped'),
    [
        ('nav_msgs/msg/Odometry', True),
        ('formation_msgs/msg/TrackingError', True),
        ('diagnostic_msgs/msg/DiagnosticArray', True),
        ('tf2_msgs/msg/TFMessage', False),
        ('visualization_msgs/msg/MarkerArray', False),
        ('rosgraph_msgs/msg/Clock', False),  # a bare Time is not a Header
        ('rcl_interfaces/msg/Log', False),  # constants first, then a Time
        ('std_msgs/msg/Float64', False),
    ],
)
def test_a_channel_carries_the_bag_definition_and_knows_if_its_header_is_its_time(
    type_name: str, stamped: bool
) -> None:
    spec = channel_spec(TYPES, '/x', type_name)
    assert spec is not None
    assert (spec.type_name, spec.stamped) == (type_name, stamped)
    assert spec.schema_data == TYPES.definition(type_name).encode()


def test_a_type_without_a_definition_has_no_channel() -> None:
    assert channel_spec(TYPES, '/x', 'no_such_pkg/msg/Nothing') is None


@pytest.mark.parametrize(
    ('topic', 'result'),
    [('/parameter_events', True), ('/parameter_events_x', False), ('/robot1/odom', False)],
)
def test_excluded_topics_match_a_whole_name(topic: str, result: bool) -> None:
    assert excluded(topic) is result
    assert excluded('/robot1/odom', ['/robot[0-9]+/odom'])


LATCHED = QosSpec('reliable', 'transient_local', 'keep_last', 1)
#: What discovery reports of a LATEST or STACK publisher: no history, no depth.
DISCOVERED = QosSpec('reliable', 'transient_local', 'system_default', 0)


@pytest.mark.parametrize(
    ('offered', 'known', 'expected'),
    [
        ([DISCOVERED], ifc.STACK, ifc.VIEWER_QOS),  # a deep history: never replayed to us
        ([DISCOVERED], ifc.LATEST, LATCHED),
        ([DISCOVERED, DISCOVERED], ifc.LATEST, LATCHED),
        ([DISCOVERED, QosSpec()], ifc.LATEST, ifc.VIEWER_QOS),  # one volatile publisher
        ([QosSpec('best_effort', 'transient_local')], ifc.LATEST, ifc.VIEWER_QOS),
        ([], ifc.TF_STATIC.qos, LATCHED),  # no publisher yet: the table's profile
        ([], ifc.TF.qos, ifc.VIEWER_QOS),
        ([DISCOVERED], None, ifc.VIEWER_QOS),  # unknown depth: maybe deep
        ([ifc.LATEST], None, LATCHED),  # a depth reported as 1
        ([], None, ifc.VIEWER_QOS),
    ],
)
def test_only_latched_topics_are_subscribed_reliable_and_transient_local(
    offered: list[QosSpec], known: QosSpec | None, expected: QosSpec
) -> None:
    assert relay_qos(offered, known) == expected


def test_the_viewer_profile_costs_publishers_nothing() -> None:
    assert (ifc.VIEWER_QOS.reliability, ifc.VIEWER_QOS.durability) == ('best_effort', 'volatile')


def test_a_stamped_message_is_shown_at_its_stamp_and_any_other_at_the_clock() -> None:
    from nav_msgs.msg import Odometry

    odom = Odometry()
    odom.header.stamp = time_msg(7_250_000_000)
    stamped = channel_spec(TYPES, '/robot1/odom', 'nav_msgs/msg/Odometry')
    tf = channel_spec(TYPES, '/tf', 'tf2_msgs/msg/TFMessage')
    assert isinstance(stamped, ChannelSpec) and isinstance(tf, ChannelSpec)
    assert log_time(stamped, serialize_message(odom), 99) == 7_250_000_000
    data = serialize_message(robot_transforms([[0.0], [0.0], [0.0]], (1,), 5_000_000))
    assert log_time(tf, data, 99) == 99
