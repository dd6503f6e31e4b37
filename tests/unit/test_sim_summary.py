"""The simulator's end-of-run summary: its JSON keys and values, the atomic writer, log lines."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from formation_ctrl.core.limits import SaturationCounter
from unicycle_sim.collisions import ProximityMonitor
from unicycle_sim.pacing import HopStats
from unicycle_sim.stepper import PeriodStats
from unicycle_sim.summary import FORMAT, ProximitySummary, RunSummary, write_summary

#: Format 1's keys, then those format 2 added, then format 3's.
KEYS = [
    'format', 'scenario', 'mode', 'exit_code', 'reason', 'robots', 'steps', 'sim_time',
    'wall_time', 'steps_per_second', 'real_time_factor', 'deadline_misses', 'robot_steps',
    'period_ms', 'stopped_robots', 'proximity',
    'deadline_miss_rate', 'tick_lateness_ms', 'step_delay_ms', 'hop_latency_ms',
    'saturation', 'stray_messages', 'malformed_messages',
]  # fmt: skip
HOPS = HopStats(
    1800,
    1700,
    PeriodStats(0.5, 0.4, 1.5, 3.0),
    PeriodStats(0.25, 0.2, 1.0, 2.0),
    PeriodStats(0.3, 0.3, 1.25, 4.0),
    PeriodStats(1.1, 1.0, 3.5, 8.0),
)


def saturation(steps: int = 600, **counts: int) -> SaturationCounter:
    counter = SaturationCounter((1, 2, 3))
    for k in range(steps):
        counter.add([k < counts.get(f'r{i}', 0) for i in (1, 2, 3)])
    return counter


def real_time_summary(**overrides: object) -> RunSummary:
    args: dict = dict(
        scenario='paper_tracking_connected',
        lockstep=False,
        exit_code=0,
        reason='',
        robots=(1, 2, 3),
        steps=600,
        sim_time=3.0,
        wall_time=4.0,
        deadline_misses=12,
        period_ms=PeriodStats(5.0, 4.9, 9.5, 20.25),
        stopped_robots=(3, 1),
        proximity=ProximitySummary((2, 3), 0.05, 1.25, (((2, 3), 7),)),
        tick_lateness_ms=PeriodStats(0.2, 0.125, 1.5, 3.0),
        step_delay_ms=PeriodStats(0.5, 0.25, 2.75, 4.5),
        hops=HOPS,
        saturation=saturation(r2=150),
        stray_messages=4,
        malformed_messages=2,
    )
    args.update(overrides)
    return RunSummary.of(**args)


def test_the_json_has_exactly_the_keys_of_format_3_in_order_with_their_values() -> None:
    data = json.loads(real_time_summary().to_json())
    assert list(data) == KEYS and FORMAT == 3
    assert data == {
        'format': 3,
        'scenario': 'paper_tracking_connected',
        'mode': 'real_time',
        'exit_code': 0,
        'reason': '',
        'robots': [1, 2, 3],
        'steps': 600,
        'sim_time': 3.0,
        'wall_time': 4.0,
        'steps_per_second': 150.0,
        'real_time_factor': 0.75,
        'deadline_misses': 12,
        'robot_steps': 1800,
        'period_ms': {'mean': 5.0, 'p50': 4.9, 'p99': 9.5, 'max': 20.25},
        'stopped_robots': [1, 3],
        'proximity': {
            'closest_pair': [2, 3],
            'min_distance': 0.05,
            'min_time': 1.25,
            'contacts': {'2-3': 7},
        },
        'deadline_miss_rate': 12 / 1800,
        'tick_lateness_ms': {'mean': 0.2, 'p50': 0.125, 'p99': 1.5, 'max': 3.0},
        'step_delay_ms': {'mean': 0.5, 'p50': 0.25, 'p99': 2.75, 'max': 4.5},
        'hop_latency_ms': {
            'commands': 1800,
            'split': 1700,
            'odom_to_error': {'mean': 0.5, 'p50': 0.4, 'p99': 1.5, 'max': 3.0},
            'error_to_command': {'mean': 0.25, 'p50': 0.2, 'p99': 1.0, 'max': 2.0},
            'command_to_sim': {'mean': 0.3, 'p50': 0.3, 'p99': 1.25, 'max': 4.0},
            'round_trip': {'mean': 1.1, 'p50': 1.0, 'p99': 3.5, 'max': 8.0},
        },
        'saturation': {
            'steps': 600,
            'robots': {'1': 0, '2': 150, '3': 0},
            'share': {'1': 0.0, '2': 0.25, '3': 0.0},
        },
        'stray_messages': 4,
        'malformed_messages': 2,
    }


def test_a_lockstep_summary_has_no_period_and_a_failed_one_its_code_and_reason() -> None:
    summary = RunSummary.of(
        scenario='s',
        lockstep=True,
        exit_code=3,
        reason='step 4 (t = 0.020 s): no command from robot(s) 2',
        robots=(1, 2),
        steps=4,
        sim_time=0.02,
        wall_time=0.5,
    )
    data = json.loads(summary.to_json())
    assert list(data) == KEYS
    assert (data['mode'], data['exit_code'], data['reason']) == (
        'lockstep',
        3,
        'step 4 (t = 0.020 s): no command from robot(s) 2',
    )
    assert data['period_ms'] is None and data['proximity'] is None
    assert data['tick_lateness_ms'] is None and data['step_delay_ms'] is None
    assert data['hop_latency_ms'] is None and data['deadline_miss_rate'] == 0.0
    assert data['saturation'] is None and data['stray_messages'] == 0
    assert data['malformed_messages'] == 0
    assert (data['deadline_misses'], data['stopped_robots'], data['robot_steps']) == (0, [], 8)
    assert data['steps_per_second'] == 8.0 and data['real_time_factor'] == pytest.approx(0.04)


def test_a_run_that_never_started_reports_zero_rates() -> None:
    summary = real_time_summary(steps=0, sim_time=0.0, wall_time=0.0, period_ms=None)
    assert (summary.steps_per_second, summary.real_time_factor) == (0.0, 0.0)


def test_numpy_numbers_become_plain_json_numbers() -> None:
    summary = real_time_summary(
        robots=(np.int64(1), np.int64(2)),
        stopped_robots=(np.int64(2),),
        proximity=ProximitySummary((1, 2), np.float64(0.5), np.float64(2.0), ()),
    )
    data = json.loads(summary.to_json())
    assert data['robots'] == [1, 2] and data['stopped_robots'] == [2]
    assert data['proximity']['min_distance'] == 0.5 and data['proximity']['contacts'] == {}


@pytest.mark.parametrize('value', [math.nan, math.inf])
def test_a_non_finite_number_is_refused_rather_than_written_as_invalid_json(value: float) -> None:
    with pytest.raises(ValueError, match='JSON'):
        real_time_summary(wall_time=value).to_json()


# --- proximity ---------------------------------------------------------------------------------


def test_the_proximity_summary_names_the_closest_pair_and_only_pairs_in_contact() -> None:
    monitor = ProximityMonitor((1, 2, 3), limit=0.2)
    far = np.array([[0.0, 1.0, 5.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    near = far.copy()
    near[0, 1] = 0.15  # robots 1 and 2 are 0.15 m apart
    for t, poses in ((0.0, far), (0.005, near), (0.010, near), (0.015, far)):
        monitor.update(t, poses)
    summary = ProximitySummary.of(monitor)
    assert summary == ProximitySummary((1, 2), 0.15, 0.005, (((1, 2), 2),))
    assert summary is not None and summary.to_dict()['contacts'] == {'1-2': 2}


def test_there_is_no_proximity_summary_before_any_pose_or_with_one_robot() -> None:
    assert ProximitySummary.of(ProximityMonitor((1, 2), 0.1)) is None
    single = ProximityMonitor((1,), 0.1)
    single.update(0.0, np.zeros((3, 1)))
    assert ProximitySummary.of(single) is None


# --- the writer --------------------------------------------------------------------------------


def test_the_summary_is_written_as_json_and_replaces_an_older_file(tmp_path: Path) -> None:
    path = tmp_path / 'summary.json'
    path.write_text('old')
    assert write_summary(path, real_time_summary()) == path
    assert json.loads(path.read_text()) == real_time_summary().to_dict()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['summary.json']


def test_a_string_path_is_accepted(tmp_path: Path) -> None:
    write_summary(str(tmp_path / 's.json'), real_time_summary())
    assert json.loads((tmp_path / 's.json').read_text())['format'] == 3


def test_a_failed_write_leaves_the_old_file_whole_and_no_temporary_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / 'summary.json'
    path.write_text('old')
    seen = []

    def failing_replace(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        seen.append(json.loads(Path(src).read_text()))
        raise OSError('disk full')

    monkeypatch.setattr(os, 'replace', failing_replace)
    with pytest.raises(OSError, match='disk full'):
        write_summary(path, real_time_summary())
    assert seen == [real_time_summary().to_dict()]  # the whole text was in the temporary file
    assert path.read_text() == 'old'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['summary.json']


def test_a_summary_into_a_missing_directory_is_an_os_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        write_summary(tmp_path / 'absent' / 'summary.json', real_time_summary())
    assert list(tmp_path.iterdir()) == []


# --- log lines ---------------------------------------------------------------------------------


def test_the_closing_log_lines_report_timing_proximity_and_real_time_steps() -> None:
    assert real_time_summary().log_lines(0.1) == [
        'run complete: t = 3.000 s, 600 steps in 4.00 s wall (150 steps/s, real-time factor 0.75)',
        'proximity: closest approach 0.050 m (robots 2 and 3 at t = 1.250 s); 2-3: 7 steps in '
        'contact',
        'real-time steps: period p50 4.900 ms, p99 9.500 ms, max 20.250 ms (mean 5.000); '
        'deadline misses 12 of 1800 robot steps (0.67 %: a command that had not arrived by the '
        'deadline was held one step longer)',
        'schedule: steps ticked p50 0.125 ms, p99 1.500 ms, max 3.000 ms after their due time, '
        'taken p50 0.250 ms, p99 2.750 ms, max 4.500 ms after it',
        "robot limits: the simulator saturated commands outside the robots' limits: robot 2 in "
        '150 (25.0 %) of 600 steps',
        'ignored 4 StepCommands of another run id (another stack on this ROS domain?)',
        'ignored 2 messages on step_cmd that were no StepCommand',
        'hop latency p50/p99 [ms]: odometry -> error 0.400/1.500, error -> command 0.200/1.000, '
        'command -> simulator 0.300/1.250, round trip 1.000/3.500 (1800 commands, 1700 with the '
        "controllers' stamps)",
    ]


def test_without_the_controllers_stamps_the_hop_line_gives_the_round_trip_only() -> None:
    lockstep_hops = HopStats(8, 0, None, None, None, PeriodStats(1.0, 0.75, 2.0, 2.5))
    summary = real_time_summary(
        period_ms=None,
        tick_lateness_ms=None,
        step_delay_ms=None,
        hops=lockstep_hops,
        saturation=None,
        stray_messages=0,
        malformed_messages=0,
    )
    assert summary.log_lines(0.1)[2:] == [
        "hop latency p50/p99 [ms]: round trip 0.750/2.000 (8 commands, 0 with the controllers' "
        'stamps)'
    ]


def test_without_contact_or_period_the_closing_lines_say_so_or_leave_the_line_out() -> None:
    summary = real_time_summary(
        period_ms=None,
        proximity=ProximitySummary((1, 3), 0.4, 2.0, ()),
        tick_lateness_ms=None,
        step_delay_ms=None,
        hops=None,
        saturation=saturation(),
        stray_messages=0,
        malformed_messages=0,
    )
    assert summary.log_lines(0.25)[1:] == [
        'proximity: closest approach 0.400 m (robots 1 and 3 at t = 2.000 s); no pair closer '
        'than 0.25 m'
    ]
    bare = real_time_summary(
        period_ms=None,
        proximity=None,
        tick_lateness_ms=None,
        step_delay_ms=None,
        hops=None,
        saturation=None,
        stray_messages=0,
        malformed_messages=0,
    )
    assert len(bare.log_lines(0.1)) == 1
