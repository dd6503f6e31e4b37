"""A recorder killed with SIGKILL leaves a bag that opens after scripts/bag_repair.sh and holds
everything but at most the last second before the kill.

The synthetic stack stamps every message with its wall-clock publication time and numbers the
steps, so the test can tell exactly what was published before the kill.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections import defaultdict

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.reader import open_bag
from formation_ctrl.ros.interfaces import stack_topic_table

from ..conftest import SCRIPTS
from .conftest import ROBOTS, SCENARIO, start_synthetic

#: What the issue allows a SIGKILL to lose [s].
LOSS_BOUND = 1.0
STEPPED = ('tracking_error', 'status', 'step_cmd')


def test_a_sigkilled_recorder_leaves_a_bag_that_opens_after_repair_minus_the_last_second(
    stack, probe, recorder
):
    recorder.start('--scenario', str(SCENARIO))
    start_synthetic(stack, '--steps', '0', '--rate', '200', '--wall-stamps')
    recorder.wait_counts(lambda c: c.get('/robot1/tracking_error', 0) >= 400, 60)
    killed_at = time.time_ns()
    stack.signal('recorder', signal.SIGKILL)
    assert stack.wait('recorder', 10) == -signal.SIGKILL

    with pytest.raises(BagError, match='bag_repair'):
        open_bag(recorder.bag)
    with pytest.raises((FileNotFoundError, ValueError)):
        Reader(recorder.bag).open()
    done = subprocess.run(
        [str(SCRIPTS / 'bag_repair.sh'), str(recorder.bag)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert 'repaired' in done.stdout

    decoded: dict[str, list] = defaultdict(list)
    with open(recorder.bag / 'bag_0.mcap', 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            decoded[channel.topic].append((message.log_time, msg))
    with Reader(recorder.bag) as bag:
        assert bag.message_count == sum(len(v) for v in decoded.values())
    custom = open_bag(recorder.bag).custom_data
    assert custom['scenario_yaml'] == SCENARIO.read_text()
    assert custom['repaired'] == 'true'

    horizon = killed_at - int(LOSS_BOUND * 1e9)
    for topic in stack_topic_table(ROBOTS):
        unused = ('/perturbations', '/formation_changes')  # the synthetic stack has none
        if topic in (*unused, *(f'/robot{i}/cmd_vel' for i in ROBOTS)):
            continue
        times = [t for t, _ in decoded[topic]]
        assert times == sorted(times), topic
        assert times and times[-1] >= horizon, (
            f'{topic}: the last message kept was published '
            f'{(killed_at - times[-1]) * 1e-9:.3f} s before the kill'
        )
    for i in ROBOTS:
        for name in STEPPED:
            steps = [m.step for _, m in decoded[f'/robot{i}/{name}']]
            assert steps == list(range(len(steps))), f'/robot{i}/{name} has a gap'
        errors = decoded[f'/robot{i}/tracking_error']
        published_before = sum(1 for t, _ in errors if t <= horizon)
        assert len(decoded[f'/robot{i}/cmd_vel']) >= published_before
