"""Run-time formation changes through scripts/change_formation.sh and the virtual centre.

A change requested during a lockstep run applies at the first step whose reference had not
gone out; the virtual centre announces it on /formation_changes (latched, index 1, this run's
id) and stamps every later reference with ``changes``; the run equals the reference simulator
fed the same schedule to 1e-9. A refused change (an edge that is not there) changes nothing:
the run equals the unchanged reference.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
from rclpy.serialization import deserialize_message

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario, schedule_of
from formation_msgs.msg import FormationChange, VirtualCenter

from .conftest import CONFIG, ROOT, SCRIPTS
from .stack_helpers import StackRecorder, run_to_end, start_stack

POSE_TOLERANCE = 1e-9
DURATION = 8.0
RUN_ID = 4040
SCENARIO = CONFIG / 'paper_tracking_connected.yaml'


def change_formation(stack, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [str(SCRIPTS / 'change_formation.sh'), *args],
        env=stack.env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def finished(proc: subprocess.Popen[str]) -> subprocess.CompletedProcess[str]:
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def run_with_request(stack, probe, change: str):
    """A lockstep run (real-time pace) with ``change`` sent by the script once the run is past
    step 100: the recorder, the script's result, the references and formation changes
    published."""
    scenario = load_scenario(SCENARIO)
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    references = probe.collect(
        VirtualCenter, '/virtual_center', raw=True, depth=100_000, transient_local=True
    )
    changes = probe.collect(FormationChange, '/formation_changes', transient_local=True)
    start_stack(stack, SCENARIO, scenario, lockstep=True, duration=DURATION, rate=1.0,
                run_id=RUN_ID)  # fmt: skip
    probe.wait_for(lambda: len(recorder.raw['/robot1/odom']) > 101, 60, 'step 100 of the run')
    script = change_formation(stack, change)
    steps = round(DURATION * 1e9 / scenario.period_ns) + 1
    code = run_to_end(stack, probe, 120, recorder, steps)
    assert code == 0, stack.logs()
    done = finished(script)
    probe.wait_for(lambda: len(references) >= steps, 10, 'every reference')
    refs = [deserialize_message(b, VirtualCenter) for b in references]
    return scenario, recorder, done, refs, changes


def assert_equals(recorder, reference, ids) -> None:
    for col, i in enumerate(ids):
        t, poses = recorder.poses(i)
        np.testing.assert_array_equal(t, reference.t)
        deviation = np.max(np.abs(poses - reference.poses[:, :, col]))
        assert deviation < POSE_TOLERANCE, f'robot {i}: largest pose deviation {deviation:.3g}'


def test_an_edge_cut_requested_by_the_script_mid_run_equals_the_reference_of_that_schedule(
    stack, probe
):
    scenario, recorder, done, refs, changes = run_with_request(
        stack, probe, '{edges: {cut: [[1, 2]]}}'
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "success=True message='accepted as change 1: in effect from step " in done.stdout
    fields = dict(item.split('=', 1) for item in done.stdout.splitlines()[1].split(' ', 2))
    k, entry = int(fields['step']), fields['entry']
    assert json.loads(entry) == {'edges': {'cut': [[1, 2]]}, 'step': k}
    assert 100 < k < len(refs) - 100, 'the change did not come during the run'
    probe.wait_for(lambda: changes, 10, 'the FormationChange')
    [announced] = changes
    assert (announced.index, announced.step, announced.run_id) == (1, k, RUN_ID)
    assert announced.entry == entry
    # References of steps before the change went out before it: 0; from its step on: 1.
    assert all(r.run_id == RUN_ID for r in refs)
    assert [r.changes for r in refs if r.step < k] == [0] * k
    assert {r.changes for r in refs if r.step >= k} == {1}
    schedule = schedule_of(scenario).with_entry(entry)
    reference = simulate_sampled(scenario, t_end=DURATION, schedule=schedule)
    assert_equals(recorder, reference, scenario.robot_ids)
    unchanged = simulate_sampled(scenario, t_end=DURATION)
    assert np.max(np.abs(unchanged.poses[-1] - reference.poses[-1])) > 1e-6


def test_a_refused_change_leaves_the_run_equal_to_the_unchanged_reference(stack, probe):
    scenario, recorder, done, refs, changes = run_with_request(
        stack, probe, '{edges: {cut: [[1, 3]]}}'
    )
    assert done.returncode == 1, done.stdout + done.stderr
    assert 'success=False' in done.stdout and '1-3 is not an edge at step' in done.stdout
    k = int(done.stdout.split('1-3 is not an edge at step ')[1].split()[0])
    assert 100 < k < len(refs) - 100, 'the request did not come during the run'
    assert changes == [] and {r.changes for r in refs} == {0}
    assert_equals(recorder, simulate_sampled(scenario, t_end=DURATION), scenario.robot_ids)


def test_the_script_refuses_bad_input_before_sending_and_gives_up_without_a_virtual_centre(
    stack,
):
    bad = finished(change_formation(stack, '[1, 2]'))
    assert bad.returncode == 2
    assert "change request: '[1, 2]' is not a mapping" in bad.stderr
    lonely = finished(change_formation(stack, '{edges: {cut: [[1, 2]]}}', '--timeout', '1'))
    assert lonely.returncode == 3
    assert 'no /change_formation service within 1 s' in lonely.stderr
