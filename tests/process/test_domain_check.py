"""The launcher refuses to start a second stack on a ROS domain that already holds one.

Without the check the second stack's simulator and controllers join the first run's topics
(odometry, /clock and commands carry no run id): the first run no longer equals its reference
and both launchers may exit 0. With it the second launcher exits 2 naming the first stack's
nodes before it starts anything, and the first run is untouched.
"""

from __future__ import annotations

import subprocess

import numpy as np

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario

from .conftest import CONFIG, ROOT, SCRIPTS
from .stack_helpers import StackRecorder

DURATION = 6.0
POSE_TOLERANCE = 1e-9


def run_sh(stack, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [str(SCRIPTS / 'run.sh'), *args],
        env=stack.env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True,
    )  # fmt: skip


def test_a_second_stack_on_the_same_domain_is_refused_and_the_first_run_is_untouched(
    stack, probe, tmp_path
):
    scenario = load_scenario(CONFIG / 'paper_tracking_connected.yaml')
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    first = run_sh(
        stack, 'paper_tracking_connected', '--lockstep', '--rate', '1', '--duration',
        str(DURATION), '--no-record', '--logs', str(tmp_path / 'first'),
    )  # fmt: skip
    try:
        probe.wait_for(
            lambda: len(recorder.raw['/robot1/odom']) > 20 or first.poll() is not None,
            90,
            'the first run to be under way',
        )
        assert first.poll() is None, first.communicate()[0]
        second = subprocess.run(
            [str(SCRIPTS / 'run.sh'), 'paper_tracking_disconnected', '--lockstep', '--no-record',
             '--logs', str(tmp_path / 'second')],
            env=stack.env, cwd=ROOT, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        checked_while_running = first.poll() is None
    finally:
        out, _ = first.communicate(timeout=120)
    assert second.returncode == 2, second.stderr
    head = f'run.sh: ROS_DOMAIN_ID {stack.domain_id} already holds another stack ('
    assert head in second.stderr and '--allow-shared-domain' in second.stderr
    # It names what it saw of the first stack (discovery may not have shown every member yet).
    named = set(second.stderr.split(head, 1)[1].split(')', 1)[0].split(', '))
    first_stack = {
        'node /unicycle_sim', 'node /virtual_center', 'service /perturb',
        'service /change_formation', *(f'node /robot{i}/controller' for i in scenario.robot_ids),
    }  # fmt: skip
    assert named and named <= first_stack, named
    assert not (tmp_path / 'second').exists()
    assert checked_while_running, 'the first run ended before the second launcher was done'
    assert first.returncode == 0, out
    steps = round(DURATION * 1e9 / scenario.period_ns) + 1
    probe.wait_for(
        lambda: all(len(recorder.raw[f'/robot{i}/odom']) >= steps for i in scenario.robot_ids),
        10,
        'every odometry message of the first run',
    )
    reference = simulate_sampled(scenario, t_end=DURATION)
    for col, i in enumerate(scenario.robot_ids):
        t, poses = recorder.poses(i)
        np.testing.assert_array_equal(t, reference.t)
        deviation = np.max(np.abs(poses - reference.poses[:, :, col]))
        assert deviation < POSE_TOLERANCE, f'robot {i}: largest pose deviation {deviation:.3g}'
