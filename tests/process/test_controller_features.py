"""Controller features through the real stack: the safety filter's sensing, formation changes
(scheduled and at run time), /diagnostics, the stamped velocity command."""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario, schedule_of

from .conftest import CONFIG
from .stack_helpers import StackRecorder, run_to_end, start_stack
from .test_lockstep import POSE_TOLERANCE, final_step, run_lockstep


def assert_equals(recorder, reference, ids) -> None:
    for col, i in enumerate(ids):
        t, poses = recorder.poses(i)
        np.testing.assert_array_equal(t, reference.t)
        deviation = np.max(np.abs(poses - reference.poses[:, :, col]))
        assert deviation < POSE_TOLERANCE, f'robot {i}: largest pose deviation {deviation:.3g}'
        steps, errors = recorder.errors(i)
        np.testing.assert_array_equal(steps, np.arange(len(reference.t)))
        assert np.max(np.abs(errors - reference.errors[:, :, col])) < POSE_TOLERANCE


def test_the_safety_filter_in_lockstep_senses_the_same_poses_as_the_reference(stack, probe):
    duration = 20.0
    recorder = run_lockstep(stack, probe, 'crossing_paths', duration)
    scenario = load_scenario(CONFIG / 'crossing_paths.yaml')
    reference = simulate_sampled(scenario, t_end=duration)
    assert reference.filtered.any()
    assert_equals(recorder, reference, scenario.robot_ids)
    for col, i in enumerate(scenario.robot_ids):
        statuses = recorder.messages(f'/robot{i}/status')
        assert [s.step for s in statuses] == list(range(len(reference.t)))
        flags = np.array([(s.filtered, s.fallback) for s in statuses])
        np.testing.assert_array_equal(flags[:, 0], reference.filtered[:, col])
        np.testing.assert_array_equal(flags[:, 1], reference.fallback[:, col])


def test_scheduled_formation_changes_in_lockstep_equal_the_reference_with_its_schedule(
    stack, probe
):
    duration = 45.0
    recorder = run_lockstep(stack, probe, 'formation_change', duration)
    scenario = load_scenario(CONFIG / 'formation_change.yaml')
    reference = simulate_sampled(scenario, t_end=duration)
    assert list(reference.change_times) == [20.0, 40.0]
    assert_equals(recorder, reference, scenario.robot_ids)
    unchanged = simulate_sampled(dataclasses.replace(scenario, changes=()), t_end=duration)
    assert np.max(np.abs(unchanged.poses[-1] - reference.poses[-1])) > 0.1


def test_a_run_time_change_is_applied_by_every_controller_from_exactly_its_step(stack, probe):
    """The virtual centre's change_formation service accepts a change at the first step it has
    not published a reference for; the run equals the reference fed the same schedule, so
    every controller switched at exactly that step (one step early or late is metres off the
    1e-9 tolerance: the desired position jumps by 0.2 m there)."""
    from formation_msgs.srv import ChangeFormation

    duration = 16.0
    path = CONFIG / 'formation_change.yaml'
    scenario = load_scenario(path)
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    start_stack(stack, path, scenario, lockstep=True, duration=duration, rate=4.0, run_id=11)
    probe.wait_for(lambda: len(recorder.raw['/robot1/odom']) > 40, 60, 'the run under way')
    request = ChangeFormation.Request(change="{offsets: {1: {x: '-0.5', y: '-0.3'}}}")
    reply = probe.call(ChangeFormation, '/change_formation', request)
    assert reply.success, reply.message
    code = run_to_end(stack, probe, 120, recorder, final_step(duration, scenario.period_ns) + 1)
    assert code == 0, stack.logs()
    schedule = schedule_of(scenario).with_entry(reply.entry)
    reference = simulate_sampled(scenario, t_end=duration, schedule=schedule)
    assert_equals(recorder, reference, scenario.robot_ids)
    before = simulate_sampled(scenario, t_end=duration)
    k = int(reply.step)
    assert 40 < k < len(reference.t) - 20
    np.testing.assert_array_equal(reference.poses[: k + 1], before.poses[: k + 1])
    assert np.max(np.abs(reference.errors[k] - before.errors[k])) > 0.1
    stack.stop_all()
    for i in scenario.robot_ids:
        assert f'run-time change 1 applied (from step {k})' in stack.log(f'controller{i}')


def controller_statuses(arrays: list, robot_id: int) -> list:
    """Robot ``robot_id``'s controller statuses from DiagnosticArray messages."""
    name = f'formation/robot{robot_id}/controller'
    return [s for a in arrays for s in a.status if s.name == name]


def values_of(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_each_controller_reports_its_health_on_diagnostics_during_a_run(stack, probe):
    from diagnostic_msgs.msg import DiagnosticArray

    path = CONFIG / 'crossing_paths.yaml'
    scenario = load_scenario(path)
    arrays = probe.collect(DiagnosticArray, '/diagnostics')
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    start_stack(stack, path, scenario, lockstep=True, duration=20.0, rate=5.0)

    def busy(i: int) -> list:
        return [s for s in controller_statuses(arrays, i) if int(values_of(s)['steps']) > 0]

    probe.wait_for(
        lambda: all(len(busy(i)) >= 2 for i in scenario.robot_ids), 60, 'two busy windows each'
    )
    assert stack.procs['sim'].poll() is None, 'the run was over before the windows came'
    for i in scenario.robot_ids:
        for status in busy(i):
            values = values_of(status)
            assert status.hardware_id == f'robot{i}'
            assert status.level in (b'\x00', b'\x01'), status.message
            assert 0 < float(values['step_rate [1/s]']) and float(values['window [s]']) > 0.5
            assert int(values['rejected_messages']) == 0 == int(values['stray_messages'])
            assert int(values['fallback_steps']) == 0
            assert values['neighbours'] == ', '.join(
                str(j) for j in scenario.robot_ids if abs(j - i) == 1
            )
    filtered = sum(int(values_of(s)['filtered_steps']) for i in (1, 2) for s in busy(i))
    assert filtered > 0
    run_to_end(stack, probe, 60, recorder, None)


def test_a_neighbour_added_at_run_time_is_heard_from_its_step_and_its_history_is_no_alarm(
    stack, probe
):
    """Edge 1-3 added mid-run: robots 1 and 3 subscribe to each other then, receive the other's
    transient-local history (old-step: dropped, not counted as rejected) and the run equals
    the reference fed the same schedule."""
    from formation_msgs.srv import ChangeFormation

    duration = 6.0
    path = CONFIG / 'paper_tracking_connected.yaml'
    scenario = load_scenario(path)
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    start_stack(stack, path, scenario, lockstep=True, duration=duration, rate=2.0)
    probe.wait_for(lambda: len(recorder.raw['/robot1/odom']) > 200, 60, 'the run under way')
    change = '{edges: {add: [{between: [1, 3], c_x: 45.0, c_y: 110.0}]}}'
    reply = probe.call(
        ChangeFormation, '/change_formation', ChangeFormation.Request(change=change)
    )
    assert reply.success, reply.message
    code = run_to_end(stack, probe, 120, recorder, final_step(duration, scenario.period_ns) + 1)
    assert code == 0, stack.logs()
    schedule = schedule_of(scenario).with_entry(reply.entry)
    reference = simulate_sampled(scenario, t_end=duration, schedule=schedule)
    assert_equals(recorder, reference, scenario.robot_ids)
    unchanged = simulate_sampled(scenario, t_end=duration)
    assert np.max(np.abs(unchanged.poses[-1] - reference.poses[-1])) > 1e-6
    statuses = {i: recorder.messages(f'/robot{i}/status')[-1] for i in scenario.robot_ids}
    stack.stop_all()
    assert all(s.rejected_messages == 0 == s.stray_messages for s in statuses.values())
    for i, j in ((1, 3), (3, 1)):
        log = stack.log(f'controller{i}')
        assert f'run-time change 1 applied (from step {reply.step}): neighbours now' in log
        old = re.search(rf'robot {j} old-step (\d+)', log)
        assert old and int(old[1]) > 0, log[-2000:]
