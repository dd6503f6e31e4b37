"""formation_ctrl.recording.mcap_file via the reader: every damaged byte is found, never read.

Before the checks, 52 of 80 single-byte flips inside chunks of a small bag went unnoticed (a
value silently changed or a sample vanished) and 16 more gave tracebacks.
"""

from __future__ import annotations

import re
import zlib
from pathlib import Path

import pytest
from mcap.records import Chunk, DataEnd, Footer
from mcap.stream_reader import StreamReader, get_chunk_data_stream
from rosbags.rosbag2 import StoragePlugin, Writer

from formation_ctrl.cli import bag_cli
from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.reader import MessageDecoder, open_bag, read_messages
from formation_ctrl.recording.repair import repair_bag
from formation_ctrl.recording.types import MessageTypes
from formation_ctrl.recording.writer import new_writer

from .bag_helpers import STORE, clock, record_spans, small_bag, stack_bag

CLOCK_MSG = MessageTypes().definition('rosgraph_msgs/msg/Clock').encode()


def flipped(path: Path, offset: int, mask: int = 0x55) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= mask
    path.write_bytes(bytes(data))


def spans_of(path: Path, kind: str) -> list[tuple[int, int]]:
    return [(a, b) for k, a, b in record_spans(path.read_bytes()) if k == kind]


@pytest.mark.parametrize('compression', ['none', 'lz4', 'zstd'])
def test_the_writer_computes_every_crc_the_chunks_the_summary_and_the_data_section(
    tmp_path, compression
):
    small_bag(tmp_path / 'b', steps=40, flush_every=10, compression=compression)
    data = (tmp_path / 'b' / 'b_0.mcap').read_bytes()
    spans = {k: (a, b) for k, a, b in record_spans(data)}
    records = list(StreamReader(str(tmp_path / 'b' / 'b_0.mcap'), emit_chunks=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert len(chunks) == 4
    for chunk in chunks:
        stream, length = get_chunk_data_stream(chunk)
        assert chunk.uncompressed_crc == zlib.crc32(stream.read(length)) != 0
    (data_end,) = [r for r in records if isinstance(r, DataEnd)]
    assert data_end.data_section_crc == zlib.crc32(data[: spans['DataEnd'][0]]) != 0
    (footer,) = [r for r in records if isinstance(r, Footer)]
    summary = data[footer.summary_start : spans['Footer'][0] + 25]
    assert footer.summary_crc == zlib.crc32(summary) != 0
    assert open_bag(tmp_path / 'b').notes == ()


def test_every_byte_flipped_inside_a_chunk_is_a_bag_error_naming_the_file_and_the_chunk(tmp_path):
    small_bag(tmp_path / 'b', steps=40, flush_every=10)
    mcap = tmp_path / 'b' / 'b_0.mcap'
    clean = mcap.read_bytes()
    offsets = [o for a, b in spans_of(mcap, 'Chunk') for o in range(a, b, 9)]
    assert len(offsets) > 1200
    pattern = re.compile(rf'{re.escape(str(mcap))} is damaged: chunk \d of 4 at byte offset \d+')
    for offset in offsets:
        mcap.write_bytes(clean)
        flipped(mcap, offset)
        with pytest.raises(BagError) as caught:
            list(read_messages(tmp_path / 'b'))
        assert pattern.search(str(caught.value)), (offset, str(caught.value))


def test_a_chunk_damaged_after_the_bag_was_opened_is_found_when_it_is_read(tmp_path):
    small_bag(tmp_path / 'b', steps=40, flush_every=10)
    mcap = tmp_path / 'b' / 'b_0.mcap'
    info = open_bag(tmp_path / 'b')
    (_, (start, end), _, _) = spans_of(mcap, 'Chunk')
    flipped(mcap, (start + end) // 2)
    messages = read_messages(info)
    with pytest.raises(BagError, match=r'chunk 2 of 4 at byte offset \d+: fails its CRC'):
        for _ in messages:
            pass


@pytest.mark.parametrize(
    ('kind', 'where'),
    [
        ('Header', 'middle'),  # the library string
        ('Metadata', 'middle'),  # the formation_ctrl record (scenario text, code version)
        ('MessageIndex', 'last'),
        ('DataEnd', 'last'),  # the data-section CRC itself
    ],
)
def test_damage_between_the_chunks_is_a_bag_error_naming_the_file(tmp_path, kind, where):
    small_bag(tmp_path / 'b', steps=40, flush_every=10)
    mcap = tmp_path / 'b' / 'b_0.mcap'
    start, end = spans_of(mcap, kind)[0]
    flipped(mcap, (start + end) // 2 if where == 'middle' else end - 1)
    with pytest.raises(BagError, match=rf'{re.escape(str(mcap))} is damaged: .*bag_repair'):
        open_bag(tmp_path / 'b')


@pytest.mark.parametrize(
    'kind', ['Schema', 'Channel', 'Statistics', 'ChunkIndex', 'MetadataIndex', 'SummaryOffset']
)
def test_a_damaged_summary_is_rebuilt_from_the_intact_data_section_and_said(tmp_path, kind):
    small_bag(tmp_path / 'b', steps=40, flush_every=10)
    expected = list(read_messages(tmp_path / 'b'))
    mcap = tmp_path / 'b' / 'b_0.mcap'
    start, end = spans_of(mcap, kind)[-1]
    flipped(mcap, end - 2)
    info = open_bag(tmp_path / 'b')
    assert list(read_messages(info)) == expected
    assert info.message_count == 120 and info.topics['/clock'].count == 40
    assert any('summary fails its CRC' in n and 'rebuilt' in n for n in info.notes), info.notes


def test_a_damaged_summary_without_a_data_section_crc_is_a_bag_error(tmp_path):
    small_bag(tmp_path / 'b', steps=40, flush_every=10)
    mcap = tmp_path / 'b' / 'b_0.mcap'
    data = bytearray(mcap.read_bytes())
    _, data_end = spans_of(mcap, 'DataEnd')[0]
    data[data_end - 4 : data_end] = bytes(4)  # "not computed", as older bags have it
    mcap.write_bytes(bytes(data))
    assert 'no data-section CRC' in ' '.join(open_bag(tmp_path / 'b').notes)
    start, end = spans_of(mcap, 'ChunkIndex')[0]
    flipped(mcap, start + 12)
    with pytest.raises(BagError, match='summary fails its CRC.*no data-section CRC proves'):
        open_bag(tmp_path / 'b')


META = 'rosbag2_bagfile_information'


@pytest.mark.parametrize(
    ('edit', 'match'),
    [
        (lambda t: b'\xff\xfe' + t, r'metadata.yaml: not UTF-8 \(byte 0\)'),
        (lambda t: t.replace(b'version: 9', b'version: [9'), r'metadata.yaml: not valid YAML'),
        (lambda t: b'- a list\n', r'metadata.yaml: no rosbag2_bagfile_information mapping'),
        (lambda t: t.replace(b'- b_0.mcap', b'- 7'), r'metadata.yaml: relative_file_paths'),
        (lambda t: t.replace(b'scenario_name: unit', b'scenario_name: 3'), 'custom_data is not'),
        (lambda t: t.replace(b'message_count: 15', b'message_count: 16'), 'disagrees'),
        (lambda t: t.replace(b'scenario_name: unit', b'scenario_name: unjt'), 'custom data .*'),
        (lambda t: t.replace(b'message_count: 5', b'message_count: x'), 'message_count is not'),
    ],
)
def test_a_damaged_or_edited_metadata_yaml_is_a_bag_error_naming_it_and_repair_rebuilds_it(
    tmp_path, edit, match
):
    small_bag(tmp_path / 'b', steps=5)
    meta = tmp_path / 'b' / 'metadata.yaml'
    clean = meta.read_bytes()
    mcap = (tmp_path / 'b' / 'b_0.mcap').read_bytes()
    meta.write_bytes(edit(clean))
    with pytest.raises(BagError, match=match) as caught:
        open_bag(tmp_path / 'b')
    assert 'metadata.yaml' in str(caught.value)
    report = repair_bag(tmp_path / 'b')
    assert report.status == 'metadata' and report.messages == 15
    assert meta.read_bytes() == clean and (tmp_path / 'b' / 'b_0.mcap').read_bytes() == mcap


def test_a_bag_of_another_writer_without_chunk_crcs_is_read_and_says_so(tmp_path):
    with Writer(tmp_path / 'r', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection('/clock', 'rosgraph_msgs/msg/Clock', typestore=STORE)
        for k in range(10):
            writer.write(connection, k, clock(k))
    info = open_bag(tmp_path / 'r')
    assert [m.data for m in read_messages(info)] == [clock(k) for k in range(10)]
    assert any(re.match(r"1 of 1 chunks carry no CRC \(writer 'rosbags", n) for n in info.notes)


def test_bytes_that_do_not_fit_the_stored_definition_are_a_bag_error_not_a_traceback(tmp_path):
    messages = stack_bag(tmp_path / 'b', steps=1)
    decoder = MessageDecoder(open_bag(tmp_path / 'b'))
    odom = next(m for m in messages if m.type_name == 'nav_msgs/msg/Odometry')
    with pytest.raises(BagError, match=r'a nav_msgs/msg/Odometry message of 12 bytes does not'):
        decoder.decode(odom.data[:12], odom.type_name)
    with pytest.raises(BagError, match='message of 3 bytes does not decode'):
        decoder.decode(odom.data[:3], odom.type_name)


def test_a_damaged_attachment_is_a_bag_error_and_repair_keeps_the_messages_around_it(tmp_path):
    path = tmp_path / 'a.mcap'
    with open(path, 'wb') as out:
        writer = new_writer(out, 'none', chunk_size=64)
        writer.start(profile='ros2', library='formation_ctrl test')
        schema = writer.register_schema('rosgraph_msgs/msg/Clock', 'ros2msg', CLOCK_MSG)
        channel = writer.register_channel('/clock', 'cdr', schema)
        for k in range(6):
            writer.add_message(channel, k, clock(k), k)
            if k == 2:
                writer.add_attachment(0, 0, 'notes.txt', 'text/plain', b'an attached text')
        writer.finish()
    assert [m.data for m in read_messages(path)] == [clock(k) for k in range(6)]
    flipped(path, path.read_bytes().index(b'an attached text') + 3)
    with pytest.raises(BagError, match=rf'{re.escape(str(path))} is damaged'):
        open_bag(path)
    report = repair_bag(path)
    assert report.messages == 6 and any('attachment' in d for d in report.damage)
    assert [m.data for m in read_messages(path)] == [clock(k) for k in range(6)]


def test_bag_info_prints_the_notes_and_names_a_damaged_file_without_a_traceback(tmp_path, capsys):
    small_bag(tmp_path / 'b', steps=40, flush_every=10)
    mcap = tmp_path / 'b' / 'b_0.mcap'
    start, end = spans_of(mcap, 'ChunkIndex')[0]
    flipped(mcap, end - 2)
    assert bag_cli.main(['info', str(tmp_path / 'b')]) == 0
    assert 'note: the summary fails its CRC' in capsys.readouterr().out
    start, end = spans_of(mcap, 'Chunk')[0]
    flipped(mcap, end - 2)
    assert bag_cli.main(['info', str(tmp_path / 'b')]) == 1
    err = capsys.readouterr().err
    assert err.startswith('bag_tool: bag ') and 'is damaged' in err and 'Traceback' not in err
