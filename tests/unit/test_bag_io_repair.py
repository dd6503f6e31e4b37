"""formation_ctrl.recording.repair: the bag of a killed writer opens again, minus its tail."""

from __future__ import annotations

import pytest
import yaml
from rosbags.rosbag2 import Reader

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.reader import open_bag, read_messages
from formation_ctrl.recording.repair import repair_bag

from .bag_helpers import killed_bag, small_bag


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
