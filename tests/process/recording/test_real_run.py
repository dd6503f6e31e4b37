"""A real run of the stack (scripts/run.sh --lockstep) recorded, decoded and plotted.

The recorder writes zstd chunks (run.sh --param recorder:compression:=zstd). The bag must hold
every control step of every robot from the first one, decode with the independent readers
(mcap + mcap-ros2-support, rosbags' AnyReader with the bag's own definitions) and ours, and
plot.sh's numbers must agree with the reference simulator: the lockstep run computes each step
with exactly the calls the reference makes, so the stated tolerance is 1e-9 m for positions and
errors, 1e-9 relative for inputs and V, and equal sample times for the settling times.
"""

from __future__ import annotations

import json
from collections import defaultdict

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from formation_ctrl.analysis.run_data import from_bag, from_run_result
from formation_ctrl.cli.plot_cli import main as plot_main
from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.recording.reader import find_mcap

from ..conftest import SCRIPTS
from .conftest import ROBOTS, SCENARIO

DURATION = 2.0


def test_a_lockstep_run_is_recorded_completely_and_its_plots_agree_with_the_reference(
    stack, tmp_path
):
    bag = tmp_path / 'run'
    stack.start(
        'run',
        [str(SCRIPTS / 'run.sh'), str(SCENARIO), '--lockstep', '--duration', str(DURATION)]
        + ['--bag', str(bag), '--logs', str(tmp_path / 'logs')]
        + ['--param', 'recorder:compression:=zstd'],
    )
    assert stack.wait('run', 150) == 0, stack.log('run')

    scenario = load_scenario(SCENARIO)
    steps = round(DURATION / scenario.period) + 1
    decoded: dict[str, list] = defaultdict(list)
    with open(find_mcap(bag), 'rb') as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        assert {c.compression for c in reader.get_summary().chunk_indexes} == {'zstd'}
        for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
            decoded[channel.topic].append(msg)
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as rosbags:
        steps_by_rosbags = [
            rosbags.deserialize(raw, c.msgtype).step
            for c, _, raw in rosbags.messages()
            if c.topic == '/robot1/tracking_error'
        ]
    report = json.loads((bag / 'counts.json').read_text())
    assert report['closed_cleanly']
    assert {t: len(v) for t, v in decoded.items()} == {
        t: n for t, n in report['topics'].items() if n
    }
    assert steps_by_rosbags == [m.step for m in decoded['/robot1/tracking_error']]
    for i in ROBOTS:
        for name in ('tracking_error', 'step_cmd'):
            got = [m.step for m in decoded[f'/robot{i}/{name}']]
            assert got == list(range(steps)), f'/robot{i}/{name}'
        status = [m.step for m in decoded[f'/robot{i}/status']]  # every status_period
        assert status and status[0] == 0 and status == sorted(set(status))
        assert len(decoded[f'/robot{i}/odom']) >= steps

    run = from_bag(bag)
    ref = from_run_result(simulate_sampled(scenario, t_end=DURATION), scenario)
    np.testing.assert_array_equal(run.t, ref.t)
    np.testing.assert_allclose(run.poses[:, :2], ref.poses[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.errors, ref.errors, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.inputs, ref.inputs, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(run.V, ref.V, rtol=1e-9)

    assert plot_main([str(bag), '--out', str(tmp_path / 'plots')]) == 0
    metrics = json.loads((tmp_path / 'plots' / 'metrics.json').read_text())
    assert (tmp_path / 'plots' / 'paths.png').is_file()
    for col, i in enumerate(ROBOTS):
        row = metrics['final']['robots'][str(i)]
        assert row['ex'] == pytest.approx(ref.errors[-1, 0, col], abs=1e-9)
        assert metrics['peaks']['robots'][str(i)]['v'] == pytest.approx(
            np.abs(ref.inputs[:, 0, col]).max(), rel=1e-9
        )
