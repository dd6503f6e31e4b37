"""The recorder writes every message of a run, and an independent reader decodes all of them.

"Independent" = the mcap library's reader with mcap-ros2-support's decoder, and rosbags'
rosbag2 reader: neither is the code path that wrote the bag (formation_ctrl.recording.writer).
The run is the synthetic stack peer (every stack topic, the stack's QoS, a known count); the
recorder is started through scripts/record.sh.
"""

from __future__ import annotations

import json
import signal
from collections import defaultdict
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader

from formation_ctrl.recording import recorder_node, replay_node
from formation_ctrl.recording.reader import open_bag
from formation_ctrl.ros.interfaces import stack_topic_table
from formation_ctrl.ros.params import table_markdown

from ..conftest import ROOT, SCRIPTS
from .conftest import ROBOTS, SCENARIO, start_synthetic, wait_for_file
from .peers.synthetic_messages import step_messages

PERIOD_NS = 5_000_000
STEPS = 200
PERTURB_STEP = 50


def expected_messages(steps: int) -> dict[str, list]:
    out: dict[str, list] = defaultdict(list)
    for k in range(steps):
        for topic, msg in step_messages(ROBOTS, k, PERIOD_NS, PERTURB_STEP):
            out[topic].append(msg)
    return out


def test_every_message_of_a_run_is_recorded_and_decodes_with_an_independent_reader(
    stack, probe, recorder, tmp_path
):
    recorder.start('--scenario', str(SCENARIO))
    manifest = tmp_path / 'manifest.json'
    start_synthetic(
        stack,
        *('--steps', str(STEPS), '--rate', '250', '--period-ms', '5'),
        *('--perturb-step', str(PERTURB_STEP), '--manifest', str(manifest)),
    )
    published = wait_for_file(probe, manifest, 60, stack)['counts']
    recorder.wait_counts(lambda c: all(c.get(t, 0) >= n for t, n in published.items()), 60)
    stack.signal('recorder', signal.SIGINT)
    assert stack.wait('recorder', 30) == 0, stack.log('recorder')

    expected = expected_messages(STEPS)
    assert {t: len(v) for t, v in expected.items()} == published
    got: dict[str, list] = defaultdict(list)
    with open(recorder.bag / 'bag_0.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            log_time_order=False
        ):
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            got[channel.topic].append((message, decoded))
    assert {t: len(v) for t, v in got.items()} == published
    for topic, items in got.items():
        # Compared as messages: CDR alignment padding is not defined, so a fresh
        # serialize_message() may differ from the bytes that were on the wire in padding only.
        msg_type = type(expected[topic][0])
        recorded = [deserialize_message(m.data, msg_type) for m, _ in items]
        assert recorded == expected[topic], f'messages differ on {topic}'
    for k, (message, decoded) in enumerate(got['/robot2/tracking_error']):
        assert (decoded.robot_id, decoded.step) == (2, k)
        assert message.log_time == k * PERIOD_NS  # the header stamp
    assert [d.child_frame_id for _, d in got['/robot3/odom']] == ['robot3/base_link'] * STEPS
    assert [m.log_time for m, _ in got['/clock']] == [k * PERIOD_NS for k in range(STEPS)]
    clock_times = {k * PERIOD_NS for k in range(STEPS)}
    twist_times = [m.log_time for m, _ in got['/robot1/cmd_vel']]
    assert set(twist_times) <= clock_times  # header-less: the latest /clock value
    assert twist_times == sorted(twist_times)
    assert got['/perturbations'][0][1].step == PERTURB_STEP

    with Reader(recorder.bag) as bag:
        counts = {c.topic: c.msgcount for c in bag.connections}
        assert counts == {t: published.get(t, 0) for t in counts}
        assert sum(1 for _ in bag.messages()) == sum(published.values())
    meta = yaml.safe_load((recorder.bag / 'metadata.yaml').read_text())
    custom = meta['rosbag2_bagfile_information']['custom_data']
    assert custom['scenario_yaml'] == SCENARIO.read_text()
    assert custom['code_version'] and custom['code_version'] != ''
    assert custom['log_time_policy'] == 'stamp'
    assert (recorder.bag / 'scenario.yaml').read_text() == SCENARIO.read_text()
    report = json.loads((recorder.bag / 'counts.json').read_text())
    assert report['closed_cleanly'] and report['topics'] == {
        t: published.get(t, 0) for t in report['topics']
    }
    assert set(report['topics']) == set(stack_topic_table(ROBOTS))
    assert f'{sum(published.values())} messages in total' in stack.log('recorder')


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_sigint_and_sigterm_close_the_bag_cleanly(stack, probe, recorder, sig):
    recorder.start('--all')
    start_synthetic(stack, '--steps', '0', '--rate', '200')
    recorder.wait_counts(lambda c: c.get('/robot1/odom', 0) >= 100, 60)
    stack.signal('recorder', sig)
    assert stack.wait('recorder', 20) == 0, stack.log('recorder')

    info = open_bag(recorder.bag)  # opens directly: no repair needed
    report = json.loads((recorder.bag / 'counts.json').read_text())
    assert report['closed_cleanly']
    assert report['topics'] == {t: info.topics[t].count for t in info.topics}
    assert set(stack_topic_table(ROBOTS)) <= set(info.topics)
    assert not [t for t in info.topics if t.startswith('/recorder/') or t == '/rosout']
    with Reader(recorder.bag) as bag:
        assert bag.message_count == info.message_count > 0


def test_the_recorder_refuses_to_overwrite_a_bag(stack, probe, recorder, tmp_path: Path):
    (recorder.bag).mkdir()
    (recorder.bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    stack.start('recorder', ['scripts/record.sh', '--all', '--output', str(recorder.bag)])
    assert stack.wait('recorder', 30) == 2
    assert 'already exists' in stack.log('recorder')


@pytest.mark.parametrize(
    ('argv', 'match'),
    [
        (['record.sh', '--all', '--ros-args', '-p', 'log_time:=wall'], 'log_time'),
        (['record.sh', '--all', '--ros-args', '-p', 'flush_period:=0.0'], 'flush_period'),
        (['record.sh', '--ros-args', '-p', 'name:=x'], 'nothing to record'),
        (['replay.sh'], 'parameter bag'),
        (['replay.sh', 'BAG', '--rate', '-1'], 'rate'),
        # Each of these gave a traceback or played at full speed before the options were checked
        # with the parameter table's rules.
        (
            ['replay.sh', 'BAG', '--clock-rate', '0'],
            '--clock-rate 0.0: parameter clock_rate: 0.0 is',
        ),
        (['replay.sh', 'BAG', '--start-offset', 'nan'], 'start_offset: nan is not a finite'),
        (['replay.sh', 'BAG', '--rate', 'nan'], 'parameter rate: nan is not a finite number'),
        (['replay.sh', 'BAG', '--wait-timeout', '-1'], 'wait_timeout: -1.0 is below the minimum'),
        (['replay.sh', 'BAG', '--clock-rate', '1e400'], 'clock_rate: inf is not a finite number'),
        (['record.sh', '--all', '--ros-args', '-p', 'compression:=brotli'], 'is not one of none'),
    ],
)
def test_a_bad_parameter_stops_the_recorder_or_the_replayer_with_exit_code_2(
    stack, tmp_path, argv, match
):
    args = [str(tmp_path) if a == 'BAG' else a for a in argv[1:]]  # BAG: never opened
    stack.start('node', [str(SCRIPTS / argv[0]), *args])
    assert stack.wait('node', 30) == 2, stack.log('node')
    assert match in stack.log('node')


@pytest.mark.parametrize('node', [recorder_node, replay_node], ids=['recorder', 'replayer'])
def test_the_recording_docs_show_the_current_parameter_table(node):
    assert table_markdown(node.PARAMETERS) in (ROOT / 'docs' / 'recording.md').read_text()
