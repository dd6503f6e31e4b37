"""formation_ctrl.recording.writer: a written bag opens in every reader, with what was written.

Every bag is also opened with the independent readers (rosbags' rosbag2 reader, the mcap
library with mcap-ros2-support's decoder).
"""

from __future__ import annotations

import json

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.reader import open_bag
from formation_ctrl.recording.types import MessageTypes
from formation_ctrl.recording.writer import BagWriter
from formation_ctrl.ros.interfaces import LATEST, STACK

from .bag_helpers import clock, odometry, small_bag, tracking_error


def test_a_written_bag_opens_in_every_reader_with_its_counts_types_and_custom_data(tmp_path):
    counts = small_bag(tmp_path / 'b', steps=40)
    assert counts == {
        '/clock': 40,
        '/robot1/tracking_error': 40,
        '/robot1/cmd_vel': 40,
        '/robot1/status': 0,
    }
    info = open_bag(tmp_path / 'b')
    assert info.mcap_path == tmp_path / 'b' / 'b_0.mcap'
    assert info.message_count == 120
    assert (info.start_ns, info.end_ns) == (0, 39 * 5_000_000)
    assert info.topics['/robot1/tracking_error'].type_name == 'formation_msgs/msg/TrackingError'
    assert info.topics['/robot1/status'].count == 0  # declared, never published
    assert info.topics['/clock'].offered_qos == (LATEST,)
    assert info.custom_data == {'scenario_name': 'unit'}
    with Reader(tmp_path / 'b') as bag:
        assert bag.message_count == 120
        assert {c.topic: c.msgcount for c in bag.connections}['/clock'] == 40
        durability = {
            c.topic: c.ext.offered_qos_profiles[0].durability.name for c in bag.connections
        }
        assert durability['/robot1/cmd_vel'] == 'TRANSIENT_LOCAL'
    with open(info.mcap_path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [(c.topic, m) for _, c, _, m in reader.iter_decoded_messages()]
        names = {m.name for m in reader.iter_metadata()}
    assert len(decoded) == 120 and names == {'formation_ctrl', 'rosbag2'}
    assert decoded[1][1].ex == 0.1
    report = json.loads((tmp_path / 'b' / 'counts.json').read_text())
    assert report['closed_cleanly'] and report['total'] == 120


def test_a_stack_topic_is_recorded_with_the_qos_of_the_interface_table(tmp_path):
    with BagWriter(tmp_path / 'b', MessageTypes()) as writer:
        writer.add_topic('/robot1/odom', 'nav_msgs/msg/Odometry')
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        writer.add_topic('/elsewhere', 'rosgraph_msgs/msg/Clock')
        writer.write('/robot1/odom', odometry(1, 0, (0.0, 0.0, 0.0)), 0, 0)
    info = open_bag(tmp_path / 'b')
    assert info.topics['/robot1/odom'].offered_qos == (STACK,)
    assert info.topics['/clock'].offered_qos == (LATEST,)
    assert info.topics['/elsewhere'].offered_qos == ()
    meta = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())
    recorded = {
        t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
        for t in meta['rosbag2_bagfile_information']['topics_with_message_count']
    }
    assert recorded['/robot1/odom'][0]['depth'] == STACK.depth == 20000
    assert recorded['/clock'][0]['durability'] == LATEST.durability == 'transient_local'
    assert recorded['/clock'][0]['depth'] == 1
    with Reader(tmp_path / 'b') as bag:
        offered = {c.topic: c.ext.offered_qos_profiles for c in bag.connections}
        assert offered['/robot1/odom'][0].depth == 20000
        assert offered['/clock'][0].durability.name == 'TRANSIENT_LOCAL'


def test_set_offered_qos_refines_a_topic_until_its_first_message(tmp_path):
    with BagWriter(tmp_path / 'b', MessageTypes()) as writer:
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        writer.set_offered_qos('/clock', [STACK])
        writer.write('/clock', clock(0), 0, 0)
        writer.set_offered_qos('/clock', [LATEST])  # too late: the channel is written
    assert open_bag(tmp_path / 'b').topics['/clock'].offered_qos == (STACK,)


def test_as_a_context_manager_the_writer_closes_the_bag_even_if_the_block_fails(tmp_path):
    with pytest.raises(RuntimeError, match='boom'), BagWriter(tmp_path / 'b', MessageTypes()) as w:
        w.add_topic('/robot1/tracking_error', 'formation_msgs/msg/TrackingError')
        w.write('/robot1/tracking_error', tracking_error(1, 0, 5, 0.0, 0.0, 0.0), 5, 0)
        raise RuntimeError('boom')
    assert w.closed
    info = open_bag(tmp_path / 'b')
    assert info.message_count == 1 and info.start_ns == 5


def test_the_writer_refuses_an_existing_bag_and_unknown_compression(tmp_path):
    small_bag(tmp_path / 'b', steps=1)
    with pytest.raises(BagError, match='already exists'):
        BagWriter(tmp_path / 'b', MessageTypes())
    with pytest.raises(BagError, match='zstd'):
        BagWriter(tmp_path / 'c', MessageTypes(), compression='zstd')
    (tmp_path / 'logs').mkdir()
    (tmp_path / 'logs' / 'recorder.log').write_text('a log may be there already\n')
    BagWriter(tmp_path / 'logs', MessageTypes()).close()
    assert open_bag(tmp_path / 'logs').message_count == 0


def test_lz4_chunks_open_in_every_reader(tmp_path):
    small_bag(tmp_path / 'b', steps=30, compression='lz4', flush_every=7)
    with Reader(tmp_path / 'b') as bag:
        assert sum(1 for _ in bag.messages()) == 90
    with open(tmp_path / 'b' / 'b_0.mcap', 'rb') as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == 90
