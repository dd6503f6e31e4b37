"""formation_ctrl.recording.writer: a written bag opens in every reader, with what was written.

Every bag is also opened with the independent readers (rosbags' rosbag2 reader and AnyReader,
the mcap library with mcap-ros2-support's decoder), with every chunk compression.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.reader import MessageDecoder, open_bag, read_messages
from formation_ctrl.recording.types import MessageTypes
from formation_ctrl.recording.writer import (
    BagWriter,
    bag_metadata,
    custom_record,
    metadata_yaml,
    serialized_metadata,
)
from formation_ctrl.ros.interfaces import LATEST, STACK, stack_topic_table

from .bag_helpers import ROBOTS, clock, odometry, small_bag, stack_bag, tracking_error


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
    with pytest.raises(BagError, match="'brotli' is not supported: choose one of .*'zstd'"):
        BagWriter(tmp_path / 'c', MessageTypes(), compression='brotli')
    (tmp_path / 'logs').mkdir()
    (tmp_path / 'logs' / 'recorder.log').write_text('a log may be there already\n')
    BagWriter(tmp_path / 'logs', MessageTypes()).close()
    assert open_bag(tmp_path / 'logs').message_count == 0


def _anyreader_messages(path: Path) -> list[tuple[str, int, Any]]:
    """Every message through rosbags' AnyReader, its types registered from the bag's own
    schemas (an empty typestore: nothing of ours or of Jazzy's is known beforehand)."""
    store = get_typestore(Stores.EMPTY)
    with AnyReader([path], default_typestore=store) as reader:
        return [
            (c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()
        ]


@pytest.mark.parametrize('compression', ['none', 'lz4', 'zstd'])
def test_a_bag_of_every_stack_type_decodes_in_our_reader_mcap_and_rosbags_anyreader(
    tmp_path, compression
):
    written = stack_bag(tmp_path / 'b', steps=12, compression=compression, chunk_size=4096)
    mcap_path = tmp_path / 'b' / 'b_0.mcap'
    info = open_bag(tmp_path / 'b')
    assert list(read_messages(info)) == written and info.notes == ()
    decoder = MessageDecoder(info)
    ours = [decoder.decode(m.data, m.type_name) for m in written]
    with open(mcap_path, 'rb') as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        chunks = {i.compression for i in reader.get_summary().chunk_indexes}
        decoded = [(c.topic, m.log_time, d) for _, c, m, d in reader.iter_decoded_messages()]
    assert chunks == {'' if compression == 'none' else compression}
    assert [(t, lt) for t, lt, _ in decoded] == [(m.topic, m.log_time) for m in written]
    for path in (tmp_path / 'b', mcap_path):  # the bag directory, and the MCAP file alone
        rosbags = _anyreader_messages(path)
        assert [(t, lt) for t, lt, _ in rosbags] == [(m.topic, m.log_time) for m in written]
        for (_, _, theirs), mine, (_, _, mcap_msg) in zip(rosbags, ours, decoded, strict=True):
            assert _fields(theirs) == _fields(mine) == _fields(mcap_msg)
    assert {m.type_name for m in written} == {
        t.type_name for t in stack_topic_table(ROBOTS).values()
    }


def _fields(msg: Any) -> Any:
    """A message's field values as nested lists (rosbags and mcap classes compare equal)."""
    if isinstance(msg, list | tuple):
        return [_fields(v) for v in msg]
    if hasattr(msg, 'tolist'):
        return msg.tolist()
    slots = getattr(msg, '__slots__', None) or getattr(msg, '__dataclass_fields__', None)
    if slots is None:
        return msg
    return {k: _fields(getattr(msg, k)) for k in slots if not k.startswith('_')}


#: The keys rosbag2_storage_mcap writes in ``serialized_metadata``, in its order
#: (rosbag2_storage/yaml.hpp, ``convert<BagMetadata>::encode``, Jazzy).
ROSBAG2_KEYS = [
    'version',
    'storage_identifier',
    'duration',
    'starting_time',
    'message_count',
    'topics_with_message_count',
    'compression_format',
    'compression_mode',
    'relative_file_paths',
    'files',
    'custom_data',
    'ros_distro',
]


def test_the_rosbag2_record_holds_the_bag_metadata_itself_as_rosbag2_writes_it(tmp_path):
    small_bag(tmp_path / 'b', steps=7)
    with open(tmp_path / 'b' / 'b_0.mcap', 'rb') as f:
        records = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert set(records['rosbag2']) == {'serialized_metadata'}
    record = yaml.safe_load(records['rosbag2']['serialized_metadata'])
    meta = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())
    assert list(meta) == ['rosbag2_bagfile_information']
    assert list(record) == ROSBAG2_KEYS  # unwrapped: decoding starts at the top-level version
    assert record == meta['rosbag2_bagfile_information']
    assert record['version'] == 9 and record['ros_distro'] == 'jazzy'
    assert record['message_count'] == 21 and record['relative_file_paths'] == ['b_0.mcap']
    assert record['custom_data'] == {'scenario_name': 'unit'}
    assert records['formation_ctrl'] == custom_record({'scenario_name': 'unit'})


@pytest.mark.parametrize(
    'text',
    [
        'name: x\nrobots:\n  - id: 1\n',
        '  leading spaces\n\ttab, "quotes", \'apostrophes\', ü, 🙂 and a #\n' + 'long ' * 60,
        '|\n> - ? : {} [] & * ! % @ `',
    ],
)
def test_metadata_yaml_nests_the_record_text_without_changing_a_value(text):
    info = bag_metadata('b_0.mcap', [], 0, 0, {'scenario_yaml': text, 'k': 'v'})
    record = yaml.safe_load(serialized_metadata(info))
    assert record == info
    assert yaml.safe_load(metadata_yaml(info)) == {'rosbag2_bagfile_information': info}
