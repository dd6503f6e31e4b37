"""Long jobs report progress lines with the time left: reference.sh, reading a bag, plot.sh."""

from __future__ import annotations

from pathlib import Path

import pytest

from formation_ctrl.analysis.run_data import from_bag
from formation_ctrl.cli import reference_cli
from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.recording.types import MessageTypes
from formation_ctrl.recording.writer import BagWriter
from formation_ctrl.ros.interfaces import stack_topic_table

from .bag_helpers import odometry, status, tracking_error

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / 'config' / 'paper_tracking_connected.yaml'


def test_reference_sh_reports_simulated_seconds_from_zero_to_done(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [str(SCENARIO), '--duration', '1.5', '--out', str(tmp_path)]
    assert reference_cli.main(args) == 0
    lines = capsys.readouterr().err.splitlines()
    label = 'reference paper_tracking_connected (sampled)'
    assert lines[0] == f'{label}: 0 % (0 / 1.5 s), 0.0 s elapsed'
    assert lines[-1].startswith(f'{label}: 100 % (1.5 / 1.5 s), ')
    assert lines[-1].endswith(' s elapsed')


def test_reading_a_bag_reports_the_messages_read(tmp_path: Path) -> None:
    result = simulate_sampled(load_scenario(SCENARIO), t_end=0.5)
    bag = tmp_path / 'bag'
    ids = [int(i) for i in result.robot_ids]
    writer = BagWriter(bag, MessageTypes(), {'scenario_name': 'progress'})
    for topic, spec in stack_topic_table(ids).items():
        writer.add_topic(topic, spec.type_name)
    for k in range(result.t.size):
        t_ns = k * result.period_ns
        for col, i in enumerate(ids):
            writer.write(f'/robot{i}/odom', odometry(i, t_ns, result.poses[k, :, col]), t_ns, 0)
            ex, ey = result.errors[k, :, col]
            data = tracking_error(i, k, t_ns, ex, ey, result.heading_errors[k, col])
            writer.write(f'/robot{i}/tracking_error', data, t_ns, 0)
            v, omega = result.inputs[k, :, col]
            writer.write(f'/robot{i}/status', status(i, k, t_ns, v, omega, 0.0), t_ns, 0)
    writer.close()
    lines: list[str] = []
    run = from_bag(bag, progress=lines.append)
    total = 3 * 3 * result.t.size  # odometry, tracking errors and status of three robots
    assert run.t.size == result.t.size
    assert lines[0].startswith(f'read {bag}: 0 % (0 / {total} messages)')
    assert lines[-1].startswith(f'read {bag}: 100 % ({total} / {total} messages)')
