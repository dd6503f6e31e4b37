"""formation_ctrl.recording.repair: a killed writer's bag opens again, minus its tail; a damaged
bag keeps every intact chunk.

Before: repair stopped at the first bad chunk (``--force`` on a bag damaged in the second of its
four chunks kept 30 of its 120 messages; now 90), left ``.repairing`` files when it failed and
said "nothing to repair" after rewriting a complete bag.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import Reader

from formation_ctrl.cli import bag_cli
from formation_ctrl.recording import repair
from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.reader import BagMessage, open_bag, read_messages
from formation_ctrl.recording.repair import repair_bag

from .bag_helpers import killed_bag, record_spans, small_bag


def test_an_unclosed_bag_asks_for_repair_and_repair_keeps_every_flushed_chunk(tmp_path):
    killed_bag(tmp_path / 'b', steps=95, flush_every=10)  # 9 chunks on disk, 5 steps in memory
    with pytest.raises(BagError, match='bag_repair.sh'):
        open_bag(tmp_path / 'b')
    report = repair_bag(tmp_path / 'b')
    assert not report.was_complete
    assert report.messages == 180 and report.chunks == 9
    assert report.counts == {'/robot1/tracking_error': 90, '/clock': 90}
    assert report.backup is not None and report.backup.is_file()
    info = open_bag(tmp_path / 'b')
    assert info.custom_data == {'code_version': 'abc123', 'repaired': 'true'}
    with Reader(tmp_path / 'b') as bag:
        assert bag.message_count == 180
    steps = [m.log_time for m in read_messages(info, ['/clock'])]
    assert steps == list(range(90))
    meta = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())
    assert meta['rosbag2_bagfile_information']['message_count'] == 180
    again = repair_bag(tmp_path / 'b')
    assert again.was_complete and again.messages == 180


def test_repair_keeps_the_recorded_qos_of_every_topic(tmp_path):
    killed_bag(tmp_path / 'b', steps=20, flush_every=10)
    repair_bag(tmp_path / 'b')
    info = open_bag(tmp_path / 'b')
    meta = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())
    listed = {
        t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
        for t in meta['rosbag2_bagfile_information']['topics_with_message_count']
    }
    assert listed['/clock'][0]['depth'] == info.topics['/clock'].offered_qos[0].depth == 1
    assert listed['/robot1/tracking_error'][0]['depth'] == 20000


@pytest.mark.parametrize('cut', [1, 7, 100, 1000, 5000])
def test_repair_survives_a_file_cut_anywhere(tmp_path, cut):
    writer = killed_bag(tmp_path / 'b', steps=100, flush_every=10)
    data = writer.mcap_path.read_bytes()
    target = tmp_path / 'cut' / 'cut_0.mcap'
    target.parent.mkdir()
    target.write_bytes(data[: len(data) - cut])
    report = repair_bag(target.parent)
    assert report.messages % 20 == 0 and report.messages <= 200
    assert report.messages >= 200 - 20 * (1 + cut // 700)
    assert open_bag(target.parent).message_count == report.messages


def test_repair_rebuilds_a_missing_metadata_file_and_rejects_garbage(tmp_path):
    small_bag(tmp_path / 'b', steps=5)
    (tmp_path / 'b' / 'metadata.yaml').unlink()
    report = repair_bag(tmp_path / 'b')
    assert report.was_complete and report.messages == 15
    assert not list((tmp_path / 'b').glob('*.truncated'))
    assert open_bag(tmp_path / 'b').message_count == 15
    (tmp_path / 'g').mkdir()
    (tmp_path / 'g' / 'g_0.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(BagError):
        repair_bag(tmp_path / 'g')
    with pytest.raises(BagError, match='no bag'):
        open_bag(tmp_path / 'missing')


def chunk_spans(path: Path) -> list[tuple[int, int]]:
    return [(a, b) for kind, a, b in record_spans(path.read_bytes()) if kind == 'Chunk']


def damage(path: Path, offset: int, mask: int = 0x55) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= mask
    path.write_bytes(bytes(data))


def is_subsequence(part: list[BagMessage], whole: list[BagMessage]) -> bool:
    rest = iter(whole)
    return all(any(m == w for w in rest) for m in part)


def no_litter(bag: Path) -> None:
    assert not list(bag.glob('*.repairing')) and not list(bag.glob('*.tmp'))


def test_force_rewrites_an_intact_bag_keeps_every_message_and_says_it_rewrote(tmp_path, capsys):
    small_bag(tmp_path / 'b', steps=40, flush_every=10)
    before = list(read_messages(tmp_path / 'b'))
    assert bag_cli.main(['repair', str(tmp_path / 'b'), '--force']) == 0
    out = capsys.readouterr().out
    assert 'nothing to repair' not in out and 'rewritten' in out, out
    assert 'kept 4 chunks with 120 messages; dropped 0 damaged chunks' in out
    assert list(read_messages(tmp_path / 'b')) == before
    assert (tmp_path / 'b' / 'b_0.mcap.orig').is_file()
    assert 'repaired' not in open_bag(tmp_path / 'b').custom_data
    no_litter(tmp_path / 'b')
    assert bag_cli.main(['repair', str(tmp_path / 'b')]) == 0
    assert 'intact: 120 messages' in capsys.readouterr().out


@pytest.mark.parametrize('force', [False, True])
def test_repair_keeps_every_intact_chunk_after_a_damaged_one_and_counts_the_loss(tmp_path, force):
    small_bag(tmp_path / 'b', steps=40, flush_every=10)  # 4 chunks of 10 steps (30 messages)
    mcap = tmp_path / 'b' / 'b_0.mcap'
    before = list(read_messages(tmp_path / 'b'))
    start, end = chunk_spans(mcap)[1]
    damage(mcap, (start + end) // 2)
    report = repair_bag(tmp_path / 'b', force=force)
    assert report.status == 'rewritten' and report.was_complete
    assert (report.chunks, report.chunks_dropped, report.messages) == (3, 1, 90)
    assert report.dropped == {'/clock': 10, '/robot1/tracking_error': 10, '/robot1/cmd_vel': 10}
    assert 'old summary' in report.dropped_basis
    assert report.damage and f'byte offset {start}: fails its CRC' in report.damage[0]
    after = list(read_messages(tmp_path / 'b'))
    assert after == [m for m in before if not 50_000_000 <= m.log_time < 100_000_000]
    assert report.backup == mcap.with_name('b_0.mcap.damaged') and report.backup.is_file()
    assert open_bag(tmp_path / 'b').custom_data['repaired'] == 'true'
    no_litter(tmp_path / 'b')


def test_a_killed_bag_with_a_damaged_chunk_keeps_the_chunks_after_it(tmp_path):
    killed_bag(tmp_path / 'b', steps=95, flush_every=10)  # 9 flushed chunks, no summary
    start, end = chunk_spans(tmp_path / 'b' / 'b_0.mcap')[4]
    damage(tmp_path / 'b' / 'b_0.mcap', end - 3)
    report = repair_bag(tmp_path / 'b')
    assert (report.chunks, report.chunks_dropped, report.messages) == (8, 1, 160)
    assert report.dropped == {'/robot1/tracking_error': 10, '/clock': 10}
    assert 'message indexes' in report.dropped_basis
    steps = [m.log_time for m in read_messages(tmp_path / 'b', ['/clock'])]
    assert steps == [*range(40), *range(50, 90)]
    no_litter(tmp_path / 'b')


@pytest.mark.parametrize(
    ('mask', 'kept'),
    [
        (0x01, 120),  # 256 bytes longer: the chunk still parses and its CRC holds; the scan
        # loses its footing after it and finds the next chunk by searching
        (0x08, 90),  # 2048 bytes shorter: the chunk is cut, dropped; the search finds the next
    ],
)
def test_a_chunk_whose_frame_length_lies_costs_at_most_that_chunk(tmp_path, mask, kept):
    small_bag(tmp_path / 'b', steps=40, flush_every=10)
    mcap = tmp_path / 'b' / 'b_0.mcap'
    before = list(read_messages(tmp_path / 'b'))
    start, _ = chunk_spans(mcap)[1]
    damage(mcap, start + 2, mask)  # the second byte of its 8-byte length
    with pytest.raises(BagError, match='is damaged'):
        open_bag(tmp_path / 'b')
    report = repair_bag(tmp_path / 'b')
    assert report.messages == kept and report.damage
    after = list(read_messages(tmp_path / 'b'))
    assert is_subsequence(after, before) and len(after) == kept


def test_messages_after_the_chunk_that_defined_their_channels_are_kept_through_the_summary(
    tmp_path,
):
    small_bag(tmp_path / 'b', steps=40, flush_every=10)  # chunk 1 holds every schema, channel
    mcap = tmp_path / 'b' / 'b_0.mcap'
    start, end = chunk_spans(mcap)[0]
    damage(mcap, end - 5)
    report = repair_bag(tmp_path / 'b')
    assert (report.chunks, report.messages) == (3, 90)
    assert open_bag(tmp_path / 'b').topics['/robot1/tracking_error'].count == 30


def test_without_a_summary_messages_of_channels_no_intact_record_defines_are_counted_lost(
    tmp_path,
):
    killed_bag(tmp_path / 'b', steps=40, flush_every=10)
    start, end = chunk_spans(tmp_path / 'b' / 'b_0.mcap')[0]
    damage(tmp_path / 'b' / 'b_0.mcap', end - 5)
    report = repair_bag(tmp_path / 'b')
    assert report.messages == 0 and report.chunks == 3
    assert report.dropped == {'(unknown channel 1)': 40, '(unknown channel 2)': 40}


def test_a_failed_repair_leaves_the_bag_as_it_was_and_no_repairing_file(tmp_path, monkeypatch):
    killed_bag(tmp_path / 'b', steps=20, flush_every=10)
    data = (tmp_path / 'b' / 'b_0.mcap').read_bytes()

    def refuse(path: Path) -> None:
        raise BagError(f'cannot check {path}')

    monkeypatch.setattr(repair, 'open_bag', refuse)
    with pytest.raises(BagError, match=r'cannot check .*b_0.mcap.repairing'):
        repair_bag(tmp_path / 'b')
    assert (tmp_path / 'b' / 'b_0.mcap').read_bytes() == data
    assert sorted(p.name for p in (tmp_path / 'b').iterdir()) == ['b_0.mcap']


def test_a_damaged_custom_data_record_is_restored_from_metadata_yaml(tmp_path):
    small_bag(tmp_path / 'b', steps=5)
    mcap = tmp_path / 'b' / 'b_0.mcap'
    data = mcap.read_bytes()
    damage(mcap, data.index(b'unit'))  # scenario_name: 'unit' in the formation_ctrl record
    with pytest.raises(BagError, match='is damaged'):
        open_bag(tmp_path / 'b')
    report = repair_bag(tmp_path / 'b')
    assert report.messages == 15 and report.chunks_dropped == 0
    assert open_bag(tmp_path / 'b').custom_data == {'scenario_name': 'unit', 'repaired': 'true'}


def test_repair_of_a_repaired_bag_never_overwrites_the_first_backup(tmp_path):
    killed_bag(tmp_path / 'b', steps=20, flush_every=10)
    first = repair_bag(tmp_path / 'b').backup
    second = repair_bag(tmp_path / 'b', force=True).backup
    assert first is not None and second is not None and first != second
    assert first.is_file() and second.is_file()
