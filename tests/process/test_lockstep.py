"""Lockstep sim time: the distributed run equals the centralised sampled-data reference.

Each controller runs in its own process and computes its command for step k only from data
of step k; the simulator advances when every command of step k is in. The reference
simulator runs the same closed loop in one process, so every pose of every step must agree
to rounding (1e-9 is many orders above the ~1e-14 seen, and far below any physical effect).
"""

from __future__ import annotations

import math
import signal
import sys

import numpy as np
import pytest

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario

from .conftest import CONFIG
from .stack_helpers import StackRecorder, run_to_end, start_stack

POSE_TOLERANCE = 1e-9


def final_step(duration: float, period_ns: int) -> int:
    return math.ceil(round(duration * 1e9) / period_ns)


def run_lockstep(stack, probe, name: str, duration: float, **kwargs) -> StackRecorder:
    path = CONFIG / f'{name}.yaml'
    scenario = load_scenario(path)
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    start_stack(stack, path, scenario, lockstep=True, duration=duration, **kwargs)
    steps = final_step(duration, scenario.period_ns) + 1
    code = run_to_end(stack, probe, 300, recorder, steps)
    assert code == 0, stack.logs()
    return recorder


@pytest.mark.parametrize(
    ('name', 'duration'),
    [
        ('paper_tracking_connected', 27.0),
        ('paper_tracking_disconnected', 12.0),
        ('paper_coordination_connected', 8.0),
        ('paper_coordination_disconnected', 8.0),
        # The printed initial poses: robot 1 starts with a heading error, the desired heading
        # is the continued one (core.trajectory.HeadingTrack) on both sides.
        ('paper_tracking_connected_printed', 12.0),
    ],
)
def test_a_lockstep_run_equals_the_sampled_reference_at_every_step(stack, probe, name, duration):
    recorder = run_lockstep(stack, probe, name, duration)
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    reference = simulate_sampled(scenario, t_end=duration)
    assert not reference.diverged
    for col, i in enumerate(scenario.robot_ids):
        t, poses = recorder.poses(i)
        assert len(t) == len(reference.t), f'robot {i}: {len(t)} states, {len(reference.t)} ref'
        np.testing.assert_array_equal(t, reference.t)
        deviation = np.max(np.abs(poses - reference.poses[:, :, col]))
        assert deviation < POSE_TOLERANCE, f'robot {i}: largest pose deviation {deviation:.3g}'
        steps, errors = recorder.errors(i)
        np.testing.assert_array_equal(steps, np.arange(len(reference.t)))
        assert np.max(np.abs(errors - reference.errors[:, :, col])) < POSE_TOLERANCE


def test_two_lockstep_runs_publish_identical_messages(stack, probe, tmp_path):
    first = run_lockstep(stack, probe, 'paper_tracking_connected', 3.0)
    stack.stop_all()
    first_payloads = {topic: list(payloads) for topic, payloads in first.raw.items()}
    for payloads in first.raw.values():
        payloads.clear()
    second = run_lockstep(stack, probe, 'paper_tracking_connected', 3.0)
    for topic, payloads in first_payloads.items():
        if topic.endswith('/odom') or topic.endswith('_cmd'):
            assert len(payloads) > 500, topic
        assert second.same_as(topic, payloads), f'{topic} differs between runs'


def test_a_cpu_hog_beside_the_run_changes_nothing(stack, probe):
    hog = 'import time\nend = time.monotonic() + 600\nwhile time.monotonic() < end: pass\n'
    stack.start('hog', [sys.executable, '-c', hog])
    recorder = run_lockstep(stack, probe, 'paper_tracking_connected', 3.0)
    stack.signal('hog', signal.SIGKILL)
    scenario = load_scenario(CONFIG / 'paper_tracking_connected.yaml')
    reference = simulate_sampled(scenario, t_end=3.0)
    for col, i in enumerate(scenario.robot_ids):
        _, poses = recorder.poses(i)
        assert np.max(np.abs(poses - reference.poses[:, :, col])) < POSE_TOLERANCE


def test_a_controller_that_disappears_stops_the_run_naming_it(stack, probe):
    path = CONFIG / 'paper_tracking_connected.yaml'
    scenario = load_scenario(path)
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    start_stack(
        stack, path, scenario, lockstep=True, duration=60.0, sim_params=('step_timeout:=2.0',)
    )
    probe.wait_for(lambda: len(recorder.raw['/robot2/odom']) > 50, 60, 'the run to be under way')
    stack.signal('controller2', signal.SIGKILL)
    code = stack.wait('sim', 30)
    assert code == 3, stack.log('sim')
    log = stack.log('sim')
    assert '/robot2/controller' in log and 'no command from robot(s)' in log, log[-2000:]


def test_injected_link_delay_and_loss_give_exactly_the_impaired_closed_loop(stack, probe):
    """Independent expectation: the sampled-data loop with each neighbour error taken from
    LinkImpairment.source_step, computed here in one process with the pure law."""
    from formation_ctrl.core.control_law import control, mu, tracking_error
    from formation_ctrl.core.controller_core import LinkImpairment
    from formation_ctrl.core.kinematics import arc_step
    from formation_ctrl.core.timebase import step_time
    from formation_ctrl.core.trajectory import desired_state

    duration, delay, loss, seed = 2.0, 2, 0.3, 11
    recorder = run_lockstep(
        stack,
        probe,
        'paper_tracking_connected',
        duration,
        controller_params=(
            f'link_delay_steps:={delay}',
            f'link_loss:={loss}',
            f'link_seed:={seed}',
        ),
    )
    scenario = load_scenario(CONFIG / 'paper_tracking_connected.yaml')
    links = LinkImpairment(delay, loss, seed)
    ids = scenario.robot_ids
    q = np.stack([np.array(r.initial_pose, dtype=float) for r in scenario.robots], axis=1)
    history: list[dict[int, np.ndarray]] = []
    expected = []
    for k in range(final_step(duration, scenario.period_ns) + 1):
        t = step_time(k, scenario.period_ns)
        ref = scenario.virtual_centre.reference(t)
        desired = [desired_state(ref, *r.offset.evaluate(t)) for r in scenario.robots]
        own = [tracking_error(q[:, c], desired[c], False) for c in range(len(ids))]
        history.append({i: own[c][0] for c, i in enumerate(ids)})
        expected.append(q.copy())
        u = np.zeros((2, len(ids)))
        for c, i in enumerate(ids):
            couplings = [cp for cp in scenario.couplings(i) if cp.c_x or cp.c_y]
            used = {}
            for cp in couplings:
                s = links.source_step(cp.neighbour, i, k)
                if s is not None:
                    used[cp.neighbour] = history[s][cp.neighbour]
            present = [cp for cp in couplings if cp.neighbour in used]
            m = mu(own[c][0], used, scenario.robots[c].gains, present)
            u[:, c] = control(q[:, c], desired[c], own[c][1], m, scenario.robots[c].gains)
        q = arc_step(q, u[0], u[1], scenario.period_ns * 1e-9)
    expected_poses = np.array(expected)
    for col, i in enumerate(ids):
        _, poses = recorder.poses(i)
        deviation = np.max(np.abs(poses - expected_poses[:, :, col]))
        assert deviation < POSE_TOLERANCE, f'robot {i}: {deviation:.3g}'
    unimpaired = simulate_sampled(scenario, t_end=duration)
    assert np.max(np.abs(recorder.poses(2)[1] - unimpaired.poses[:, :, 1])) > 1e-3
