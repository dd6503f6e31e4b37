"""The distributed stack as separate processes: graph, perturbations, bad requests, perturb.sh.

Perturbation tests run in lockstep so that the expectation is exact: a displacement the
simulator applied to the state of step k must give the same run as the reference simulator
with that displacement scheduled at t_k.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import subprocess

import numpy as np
import pytest

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import Perturbation, load_scenario
from formation_msgs.srv import Perturb

from .conftest import CONFIG, ROOT, SCRIPTS
from .stack_helpers import StackRecorder, run_to_end, start_stack

TOLERANCE = 1e-9


def steps_seen(recorder: StackRecorder, robot: int) -> int:
    return len(recorder.raw[f'/robot{robot}/odom'])


def test_every_controller_subscribes_to_its_odometry_the_centre_and_its_neighbours_only(
    stack, probe
):
    path = CONFIG / 'paper_tracking_connected.yaml'
    scenario = load_scenario(path)
    start_stack(stack, path, scenario, lockstep=True, duration=30.0, wait_for=())
    names = [f'/robot{i}/controller' for i in scenario.robot_ids]

    def all_up() -> bool:
        present = {
            ns.rstrip('/') + '/' + n for n, ns in probe.node.get_node_names_and_namespaces()
        }
        return all(n in present for n in names)

    probe.wait_for(all_up, 60, 'every controller in the graph')
    for i in scenario.robot_ids:
        neighbours = {c.neighbour for c in scenario.couplings(i)}
        expected = {f'/robot{i}/odom', '/virtual_center'} | {
            f'/robot{j}/tracking_error' for j in neighbours
        }
        # /clock is the subscription of rclpy's time source (use_sim_time), not the controller's.
        expected.add('/clock')

        def subscriptions(i: int = i) -> set[str]:
            topics = probe.node.get_subscriber_names_and_types_by_node('controller', f'/robot{i}')
            return {name for name, _types in topics}

        count = len(expected)
        probe.wait_for(lambda i=i, n=count: len(subscriptions(i)) >= n, 30, 'subscriptions')
        assert subscriptions() == expected, f'robot {i}'


def perturbed_reference(scenario, robot, dx, dy, dtheta, step, duration):
    """The reference run with the displacement scheduled on the state of ``step``."""
    t = step * scenario.period_ns * 1e-9
    extra = Perturbation(time=t, robot=robot, dx=dx, dy=dy, dtheta=dtheta)
    changed = dataclasses.replace(scenario, perturbations=(*scenario.perturbations, extra))
    return simulate_sampled(changed, t_end=duration)


@pytest.mark.parametrize('name', ['paper_tracking_connected', 'paper_tracking_disconnected'])
def test_a_perturbation_by_service_displaces_the_robot_as_the_reference_predicts(
    stack, probe, name
):
    path = CONFIG / f'{name}.yaml'
    scenario = dataclasses.replace(load_scenario(path), perturbations=())
    duration = 6.0
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    # The file's own perturbation (t = 25 s) lies beyond this run.
    start_stack(stack, path, scenario, lockstep=True, duration=duration)
    probe.wait_for(lambda: steps_seen(recorder, 1) > 200, 60, 'the run to be under way')
    reply = probe.call(Perturb, '/perturb', Perturb.Request(robot_id=1, dx=1.0, dy=-0.5))
    assert reply.success, reply.message
    assert run_to_end(stack, probe, 120, recorder, round(duration * 200) + 1) == 0
    events = recorder.messages('/perturbations')
    assert len(events) == 1 and events[0].robot_id == 1 and events[0].source == 'service'
    step = events[0].step
    assert step > 200
    reference = perturbed_reference(scenario, 1, 1.0, -0.5, 0.0, step, duration)
    _, poses1 = recorder.poses(1)
    assert reply.time == pytest.approx(step * scenario.period_ns * 1e-9)
    event = events[0]
    np.testing.assert_allclose((event.x, event.y, event.theta), poses1[step], atol=TOLERANCE)
    jump = poses1[step, :2] - reference.poses[step - 1, :2, 0]
    assert np.linalg.norm(jump) > 1.0
    for col, i in enumerate(scenario.robot_ids):
        _, poses = recorder.poses(i)
        assert np.max(np.abs(poses - reference.poses[:, :, col])) < TOLERANCE, f'robot {i}'
    unperturbed = simulate_sampled(scenario, t_end=duration)
    moved = {
        i: np.max(np.abs(recorder.poses(i)[1] - unperturbed.poses[:, :, col]))
        for col, i in enumerate(scenario.robot_ids)
    }
    if name.endswith('disconnected'):
        # No links: robots 2 and 3 do not react at all.
        assert moved[2] < TOLERANCE and moved[3] < TOLERANCE, moved
    else:
        # Connected: the neighbours give up some tracking to keep the formation, and the
        # formation recovers: robot 1's error falls back from the displacement.
        assert moved[2] > 1e-3 and moved[3] > 1e-3, moved
        _, errors = recorder.errors(1)
        assert np.linalg.norm(errors[step]) > 0.9
        assert np.linalg.norm(errors[-1]) < 0.2 * np.linalg.norm(errors[step])


@pytest.mark.parametrize(
    ('request_fields', 'fragment'),
    [
        ({'robot_id': 9, 'dx': 1.0}, 'unknown robot 9'),
        ({'robot_id': 0, 'dx': 1.0}, 'unknown robot 0'),
        ({'robot_id': 1, 'dx': math.nan}, 'dx=nan is not a finite number'),
        ({'robot_id': 2, 'dtheta': math.inf}, 'dtheta=inf is not a finite number'),
    ],
)
def test_a_bad_perturbation_request_is_rejected_and_changes_nothing(
    stack, probe, request_fields, fragment
):
    path = CONFIG / 'paper_tracking_connected.yaml'
    scenario = load_scenario(path)
    duration = 2.0
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    start_stack(stack, path, scenario, lockstep=True, duration=duration)
    probe.wait_for(lambda: steps_seen(recorder, 1) > 50, 60, 'the run to be under way')
    reply = probe.call(Perturb, '/perturb', Perturb.Request(**request_fields))
    assert not reply.success
    assert fragment in reply.message and 'nothing changed' in reply.message
    assert run_to_end(stack, probe, 120, recorder, round(duration * 200) + 1) == 0
    assert recorder.raw['/perturbations'] == []
    reference = simulate_sampled(scenario, t_end=duration)
    for col, i in enumerate(scenario.robot_ids):
        _, poses = recorder.poses(i)
        assert np.max(np.abs(poses - reference.poses[:, :, col])) < TOLERANCE


def test_the_real_time_mode_converges_close_to_the_sampled_reference(stack, probe):
    """Real time, IV-A connected, the paper's 200 Hz.

    Tolerance: with no deadline miss the real-time run is the sampled-data reference exactly
    (fixed sim steps, same law); a miss holds a robot's previous command one step longer,
    which during the first second (speeds of hundreds of m/s) moves it by metres. So the
    check is the theorem's claim, not a pose-by-pose match: after the transient the errors
    converge like the reference's, to below 1 cm, and stay within 2 cm of the reference's
    errors for the last 5 s.
    """
    path = CONFIG / 'paper_tracking_connected.yaml'
    scenario = dataclasses.replace(load_scenario(path), perturbations=())
    duration = 20.0
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=False)
    start_stack(stack, path, scenario, lockstep=False, duration=duration)
    assert run_to_end(stack, probe, 120, recorder, None) == 0, stack.logs()
    reference = simulate_sampled(scenario, t_end=duration)
    for col, i in enumerate(scenario.robot_ids):
        steps, errors = recorder.errors(i)
        t = steps * scenario.period_ns * 1e-9
        late = t > duration - 5.0
        ref_errors = reference.errors[steps[late], :, col]
        assert np.max(np.linalg.norm(errors[late], axis=1)) < 0.01, f'robot {i}'
        assert np.max(np.abs(errors[late] - ref_errors)) < 0.02, f'robot {i}'
    assert 'deadline misses' in stack.log('sim')


def run_script(args, env, timeout=180, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        args, env=env, cwd=ROOT, capture_output=True, text=True, timeout=timeout, **kwargs
    )


def test_perturb_sh_prints_the_reply_and_reports_rejections(stack, probe):
    path = CONFIG / 'paper_tracking_connected.yaml'
    scenario = load_scenario(path)
    start_stack(stack, path, scenario, lockstep=True, duration=60.0, rate=1.0)
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    probe.wait_for(lambda: steps_seen(recorder, 2) > 10, 60, 'the run to be under way')
    ok = run_script([str(SCRIPTS / 'perturb.sh'), '2', '0.5', '-0.25', '0.1'], stack.env, 60)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert 'success=True' in ok.stdout and 'robot 2 displaced by (0.5, -0.25, 0.1)' in ok.stdout
    bad = run_script([str(SCRIPTS / 'perturb.sh'), '7', '1', '0'], stack.env, 60)
    assert bad.returncode == 1
    assert 'unknown robot 7' in bad.stdout


def test_in_real_time_a_silent_controller_stops_its_robot_and_its_neighbour_carries_on(
    stack, probe
):
    path = CONFIG / 'paper_tracking_connected.yaml'
    scenario = load_scenario(path)
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=False)
    start_stack(stack, path, scenario, lockstep=False, duration=30.0)
    probe.wait_for(lambda: steps_seen(recorder, 3) > 100, 60, 'the run to be under way')
    stack.signal('controller3', signal.SIGKILL)
    killed_at = steps_seen(recorder, 3)
    # cmd_timeout is 0.5 s of wall time; stale_after 0.25 s of sim time: wait for both.
    probe.wait_for(lambda: 'stopped (cmd_timeout)' in stack.log('sim'), 30, 'robot 3 stopped')
    probe.wait_for(
        lambda: 'neighbour 3: no tracking error' in stack.log('controller2'),
        30,
        'controller 2 dropping neighbour 3',
    )
    stopped_at = steps_seen(recorder, 3)
    probe.wait_for(lambda: steps_seen(recorder, 3) > stopped_at + 100, 30, 'more steps')
    odom = recorder.messages('/robot3/odom')[stopped_at + 1 :]
    assert all(m.twist.twist.linear.x == 0.0 and m.twist.twist.angular.z == 0.0 for m in odom)
    positions = {(m.pose.pose.position.x, m.pose.pose.position.y) for m in odom}
    assert len(positions) == 1, 'robot 3 kept moving after its command timed out'
    # Controller 2 is alive, still commanding robot 2, and said so once.
    assert stack.procs['controller2'].poll() is None
    assert stack.log('controller2').count('neighbour 3: no tracking error') == 1
    status = recorder.messages('/robot2/status')
    assert status[-1].missing_neighbours == 1 and killed_at > 0
