"""formation_ctrl.recording.reader: order of messages, decoding, the completeness check."""

from __future__ import annotations

import pytest
from mcap.reader import FOOTER_SIZE
from mcap.stream_reader import MAGIC_SIZE

from formation_ctrl.recording.reader import MessageDecoder, is_complete, open_bag, read_messages
from formation_ctrl.recording.types import MessageTypes
from formation_ctrl.recording.writer import BagWriter

from .bag_helpers import clock, small_bag


def test_messages_come_back_in_log_time_order_ties_in_write_order(tmp_path):
    writer = BagWriter(tmp_path / 'b', MessageTypes())
    writer.add_topic('/a', 'rosgraph_msgs/msg/Clock')
    writer.add_topic('/b', 'rosgraph_msgs/msg/Clock')
    plan = [('/a', 30), ('/b', 10), ('/a', 10), ('/b', 20), ('/a', 20), ('/b', 10)]
    for n, (topic, t) in enumerate(plan):
        writer.write(topic, clock(n), t, 0)
        writer.flush()  # one chunk per message: ordering has to use the index
    writer.close()
    got = [(m.topic, m.log_time, m.data) for m in read_messages(tmp_path / 'b')]
    order = sorted(range(len(plan)), key=lambda n: (plan[n][1], n))
    assert got == [(plan[n][0], plan[n][1], clock(n)) for n in order]
    only_b = list(read_messages(tmp_path / 'b', topics=['/b'], start_ns=15))
    assert [m.log_time for m in only_b] == [20]


def test_the_decoder_uses_the_definitions_stored_in_the_bag(tmp_path):
    small_bag(tmp_path / 'b', steps=3)
    info = open_bag(tmp_path / 'b')
    decoder = MessageDecoder(info)
    first = next(read_messages(info, ['/robot1/tracking_error']))
    msg = decoder.decode(first.data, first.type_name)
    assert (msg.robot_id, msg.ex, msg.ey, msg.theta_e) == (1, 0.1, 0.2, 0.3)


@pytest.mark.parametrize(
    'cut', [1, MAGIC_SIZE, MAGIC_SIZE + 1, MAGIC_SIZE + FOOTER_SIZE, MAGIC_SIZE + FOOTER_SIZE + 1]
)
def test_a_file_cut_anywhere_in_its_footer_or_magic_is_not_complete(tmp_path, cut):
    small_bag(tmp_path / 'b', steps=3)
    mcap = tmp_path / 'b' / 'b_0.mcap'
    assert is_complete(mcap)
    data = mcap.read_bytes()
    mcap.write_bytes(data[:-cut])
    assert not is_complete(mcap)


def test_a_file_with_a_damaged_closing_magic_or_too_short_is_not_complete(tmp_path):
    small_bag(tmp_path / 'b', steps=3)
    mcap = tmp_path / 'b' / 'b_0.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[:-1] + bytes([data[-1] ^ 0xFF]))
    assert not is_complete(mcap)
    mcap.write_bytes(data[: 2 * MAGIC_SIZE + FOOTER_SIZE - 1])
    assert not is_complete(mcap)
