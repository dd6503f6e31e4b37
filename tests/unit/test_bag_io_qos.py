"""formation_ctrl.recording.qos_spec, and the stack table the recorder records from.

The QoS a bag records for a stack topic is the one formation_ctrl.ros.interfaces gives it
(the publishers use exactly that); rosbag2's YAML is written and read by rosbags.
"""

from __future__ import annotations

import pytest
import yaml

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.qos_spec import (
    as_rosbags,
    from_rosbags,
    parse_qos_profiles,
    qos_yaml,
)
from formation_ctrl.ros.interfaces import LATEST, STACK, QosSpec, stack_topic_table, topic_of

#: A profile as rosbag2 format version 8 (Humble) writes it: numeric enums.
V8_ENTRY = {
    'history': 1,
    'depth': 5,
    'reliability': 2,
    'durability': 1,
    'deadline': {'sec': 0, 'nsec': 0},
    'lifespan': {'sec': 0, 'nsec': 0},
    'liveliness': 1,
    'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
    'avoid_ros_namespace_conventions': False,
}


@pytest.mark.parametrize(
    'spec', [STACK, LATEST, QosSpec('best_effort', 'volatile', 'keep_all', 0)]
)
def test_a_spec_survives_the_round_trip_through_rosbags(spec):
    assert from_rosbags(as_rosbags(spec)) == spec


def test_qos_profiles_round_trip_through_the_rosbag2_yaml():
    text = qos_yaml([as_rosbags(STACK), as_rosbags(LATEST)])
    assert parse_qos_profiles(text, 'here') == [STACK, LATEST]
    entry = yaml.safe_load(text)[0]
    assert (entry['history'], entry['durability'], entry['liveliness']) == (
        'keep_last',
        'transient_local',
        'automatic',
    )
    assert entry['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert qos_yaml([]) == ''
    assert parse_qos_profiles('', 'here') == []


def test_version_8_numeric_profiles_are_read_by_their_names():
    assert parse_qos_profiles([V8_ENTRY], 'here') == [
        QosSpec('best_effort', 'transient_local', 'keep_last', 5)
    ]


@pytest.mark.parametrize('text', ['just text', [{'history': 1, 'depth': 5}], '[1, 2]'])
def test_offered_qos_that_is_not_a_list_of_profiles_is_refused_naming_where(text):
    with pytest.raises(BagError, match='topic /x: offered_qos_profiles'):
        parse_qos_profiles(text, 'topic /x')


def test_the_stack_table_the_recorder_records_has_every_topic_with_its_type_and_qos():
    topics = stack_topic_table([1, 2])
    assert len(topics) == 4 + 2 * 5
    assert topics['/formation_changes'].type_name == 'formation_msgs/msg/FormationChange'
    assert topics['/robot2/step_cmd'].type_name == 'formation_msgs/msg/StepCommand'
    odom = topic_of('/robot17/odom')
    assert odom is not None and odom.type_name == 'nav_msgs/msg/Odometry'
    assert topic_of('/robot1/unknown') is None
    assert topics['/clock'].qos == LATEST
    assert (LATEST.durability, LATEST.depth) == ('transient_local', 1)
    assert topics['/robot1/odom'].qos == STACK
    assert (STACK.durability, STACK.depth) == ('transient_local', 20000)
