"""A controller trusts a neighbour's message only as that neighbour's message of this run.

A forger (tests/process/peers/forger_tracking_error.py) publishes on robot 1's topic, which
robot 2 listens to: errors claiming robot 3, non-finite values, a burst of far-future steps
(and, with a run id, errors of another run). The lockstep run must still equal the reference
exactly, end normally, count every kind in robot 2's status and its end-of-run line, and name
the forger as an intruder.
"""

from __future__ import annotations

import re

import numpy as np

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario

from .conftest import CONFIG, PEERS
from .test_lockstep import POSE_TOLERANCE, run_lockstep

SCENARIO = 'paper_tracking_connected'
DURATION = 3.0


def start_forger(stack, *args: str) -> None:
    stack.python(
        'forger',
        PEERS / 'forger_tracking_error.py',
        '/robot1/tracking_error',
        '/robot3/tracking_error',
        '1',
        '3',
        *args,
    )


def dropped_counts(log: str) -> dict[str, int]:
    """Robot 1's drop counts per reason from a controller's end-of-run line."""
    line = re.search(r'dropped \d+ rejected and \d+ stray messages \((.*)\)', log)
    assert line, log[-3000:]
    return {m[0]: int(m[1]) for m in re.findall(r'robot 1 ([\w-]+) (\d+)', line[1])}


def stray_total(log: str) -> int:
    """The stray messages a controller's end-of-run line reports."""
    line = re.search(r'dropped \d+ rejected and (\d+) stray messages', log)
    assert line, log[-3000:]
    return int(line[1])


def assert_equals_reference(recorder) -> None:
    scenario = load_scenario(CONFIG / f'{SCENARIO}.yaml')
    reference = simulate_sampled(scenario, t_end=DURATION)
    for col, i in enumerate(scenario.robot_ids):
        t, poses = recorder.poses(i)
        np.testing.assert_array_equal(t, reference.t)
        deviation = np.max(np.abs(poses - reference.poses[:, :, col]))
        assert deviation < POSE_TOLERANCE, f'robot {i}: largest pose deviation {deviation:.3g}'


def test_a_forger_on_a_neighbour_topic_changes_nothing_and_is_counted_and_named(stack, probe):
    from diagnostic_msgs.msg import DiagnosticArray

    arrays = probe.collect(DiagnosticArray, '/diagnostics')
    start_forger(stack)
    recorder = run_lockstep(stack, probe, SCENARIO, DURATION, wait_for=('/test_probe', '/forger'))
    assert_equals_reference(recorder)
    last = recorder.messages('/robot2/status')[-1]
    warned = probe.wait_for(
        lambda: [
            s
            for a in arrays
            for s in a.status
            if s.name == 'formation/robot2/controller' and 'rejected' in s.message
        ],
        10,
        "robot 2's diagnostics warning of rejected messages",
    )
    assert warned[0].level == b'\x01', warned[0].message
    stack.stop_all()
    log = stack.log('controller2')
    counts = dropped_counts(log)
    assert counts.get('robot_id', 0) > 0 and counts.get('non-finite', 0) > 0, counts
    assert counts.get('step', 0) > 0, counts
    # The status is decimated and the forgeries race the (fast) run: the counts it carries
    # never decrease, never exceed the final ones and include no strays (the diagnostics
    # warning above shows a non-zero count was reported while the run went on).
    rejected = [s.rejected_messages for s in recorder.messages('/robot2/status')]
    assert rejected == sorted(rejected) and rejected[-1] <= sum(counts.values())
    assert last.stray_messages == 0
    assert re.search(r'intruder on /robot1/tracking_error: node /forger .*gid [0-9a-f]+', log), (
        log[-3000:]
    )
    assert log.count('intruder on /robot1/tracking_error') == 1
    assert 'dropped a message on /robot1/tracking_error (non-finite)' in log
    assert 'intruder' not in stack.log('controller1')


def test_errors_and_references_of_another_run_are_ignored_and_counted_as_strays(stack, probe):
    start_forger(stack, '--run-id', '99')
    recorder = run_lockstep(
        stack,
        probe,
        SCENARIO,
        DURATION,
        wait_for=('/test_probe', '/forger'),
        run_id=7,
    )
    assert_equals_reference(recorder)
    statuses = {i: recorder.messages(f'/robot{i}/status')[-1] for i in (1, 2, 3)}
    commands = recorder.messages('/robot2/step_cmd')
    errors = recorder.messages('/robot2/tracking_error')
    stack.stop_all()
    assert {m.run_id for m in commands} == {7} and {m.run_id for m in errors} == {7}
    assert {s.run_id for s in statuses.values()} == {7}
    # The statuses are decimated and race the forgeries: the end-of-run lines have the totals.
    strays = {i: stray_total(stack.log(f'controller{i}')) for i in (1, 2, 3)}
    assert all(n > 0 for n in strays.values()), strays  # forged references
    assert strays[2] > strays[1], strays  # and robot 1's forged errors
    assert all(s.stray_messages <= strays[i] for i, s in statuses.items())
    counts = dropped_counts(stack.log('controller2'))
    assert counts.get('run_id', 0) > 0, counts
    assert 'ignored a reference of run 99' in stack.log('controller1')
    assert 'intruder on /virtual_center: node /forger' in stack.log('controller1')
