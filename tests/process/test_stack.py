"""The distributed stack as separate processes: graph, perturbations, bad requests, perturb.sh,
real time.

Perturbation tests run in lockstep so that the expectation is exact: a displacement the
simulator applied to the state of step k must give the same run as the reference simulator
with that displacement scheduled at t_k. Real-time tests check behaviour that holds whatever
the load (every step holds a fresh or an older command as the policy says, the summary counts
exactly those, a run without misses is the reference); whether real time keeps up and
converges under load is measured by benchmarks/stack_bench.py (docs/benchmarks.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import subprocess
import sys

import numpy as np
import pytest

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import Perturbation, load_scenario
from formation_ctrl.ros.convert import stamp_ns
from formation_msgs.msg import StepCommand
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
        # The references and the run-time formation changes (latched), both of the centre.
        expected = {f'/robot{i}/odom', '/virtual_center', '/formation_changes'} | {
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
        ({'robot_id': 0, 'dx': 1.0}, 'robot_id=0 is not a robot id'),
        ({'robot_id': 2**32 - 1, 'dy': 1.0}, 'unknown robot 4294967295'),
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


HOG = 'import time\nend = time.monotonic() + 600\nwhile time.monotonic() < end: pass\n'


def real_time_run(
    stack, probe, tmp_path, duration, *, hog, sim_params=(), controller_params=(), rate=None
):
    """A real-time run of IV-A connected (no scheduled perturbation within ``duration``), its
    odometry and step commands as the probe saw them, and the simulator's summary."""
    path = CONFIG / 'paper_tracking_connected.yaml'
    scenario = load_scenario(path)
    if hog:
        stack.start('hog', [sys.executable, '-c', HOG])
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=False)
    commands = {
        i: probe.collect(StepCommand, f'/robot{i}/step_cmd', depth=100_000, transient_local=True)
        for i in scenario.robot_ids
    }
    summary_path = tmp_path / 'summary.json'
    start_stack(
        stack,
        path,
        scenario,
        lockstep=False,
        duration=duration,
        rate=rate,
        sim_params=(f'summary:={summary_path}', *sim_params),
        controller_params=controller_params,
    )
    steps = final_step_of(duration, scenario.period_ns)
    # A controller may skip an odometry in real time (it keeps the newest only), so its
    # errors are not waited for: only every odometry.
    code = run_to_end(stack, probe, 120 + 10 * duration, recorder, None)
    probe.wait_for(
        lambda: all(len(recorder.raw[f'/robot{i}/odom']) > steps for i in scenario.robot_ids),
        10,
        f'{steps + 1} odometry messages per robot',
    )
    if hog:
        stack.signal('hog', signal.SIGKILL)
    assert code == 0, stack.logs()
    summary = json.loads(summary_path.read_text())
    return scenario, recorder, commands, summary


def final_step_of(duration: float, period_ns: int) -> int:
    return math.ceil(round(duration * 1e9) / period_ns)


def held_steps(recorder: StackRecorder, commands: dict, robot: int, steps: int) -> list[int]:
    """For each step k < ``steps``: the control step of the command robot ``robot`` held from
    step k to k + 1 (the twist of its odometry of step k + 1 is that command)."""
    by_value = {(c.v, c.omega): c.step for c in commands[robot]}
    odom = recorder.messages(f'/robot{robot}/odom')
    assert [stamp_ns(m.header.stamp) for m in odom[: steps + 1]] == [
        k * 5_000_000 for k in range(steps + 1)
    ]
    held = []
    for k in range(steps):
        twist = odom[k + 1].twist.twist
        key = (twist.linear.x, twist.angular.z)
        assert key in by_value, f'robot {robot}, step {k}: {key} is no command it sent'
        held.append(by_value[key])
    return held


@pytest.mark.parametrize('hog', [False, True], ids=['alone', 'beside a CPU hog'])
def test_a_real_time_run_holds_fresh_or_older_commands_and_reports_it_exactly(
    stack, probe, tmp_path, hog
):
    """Whatever the load: every step holds the robot's command for that step (fresh) or an
    older one it sent (a deadline miss; zero-order hold: never an older one than the step
    before held), the misses the summary counts are exactly those steps, and the pacing and
    latency figures are consistent."""
    duration = 3.0
    scenario, recorder, commands, summary = real_time_run(
        stack, probe, tmp_path, duration, hog=hog
    )
    steps = final_step_of(duration, scenario.period_ns)
    assert summary['steps'] == steps and summary['robot_steps'] == steps * 3
    assert summary['stopped_robots'] == []
    misses = 0
    for i in scenario.robot_ids:
        held = held_steps(recorder, commands, i, steps)
        assert all(s <= k for k, s in enumerate(held)), f'robot {i} held a future command'
        assert held == sorted(held), f'robot {i} went back to an older command'
        misses += sum(s != k for k, s in enumerate(held))
    assert summary['deadline_misses'] == misses
    assert summary['deadline_miss_rate'] == pytest.approx(misses / (steps * 3), rel=1e-12)
    for key in ('period_ms', 'tick_lateness_ms', 'step_delay_ms'):
        spread = summary[key]
        assert 0 <= spread['p50'] <= spread['p99'] <= spread['max'], key
    hops = summary['hop_latency_ms']
    # The commands the simulator took before its last step (a controller that skipped an
    # odometry sent none for it; on a busy machine some are still queued at the end), every
    # one stamped on the simulator's clock.
    sent = sum(1 for i in scenario.robot_ids for c in commands[i] if c.step < steps)
    assert 0 < hops['commands'] <= sent and hops['split'] == hops['commands']
    parts = [hops[h]['mean'] for h in ('odom_to_error', 'error_to_command', 'command_to_sim')]
    assert sum(parts) == pytest.approx(hops['round_trip']['mean'], rel=1e-9)
    log = stack.log('sim')
    assert f'deadline misses {misses} of {steps * 3} robot steps' in log
    assert 'hop latency p50/p99 [ms]: odometry -> error' in log


def test_a_slow_real_time_run_equals_the_sampled_reference_up_to_its_first_miss(
    stack, probe, tmp_path
):
    """At a fifth of real time, with a deadline of 90 % of a step and controllers that wait for
    their neighbours' errors of the same step, a run without deadline misses is the
    sampled-data reference exactly (the same arcs, the same law, the same data): the poses
    equal the reference's up to the first step that held an old command (the whole run on a
    machine with spare cores; a busy one may stall a process for longer than a step)."""
    duration = 2.0
    scenario, recorder, commands, summary = real_time_run(
        stack,
        probe,
        tmp_path,
        duration,
        hog=False,
        rate=0.2,
        sim_params=('deadline:=0.9',),
        controller_params=('wait_for_neighbours:=true',),
    )
    steps = final_step_of(duration, scenario.period_ns)
    first_miss = steps
    for i in scenario.robot_ids:
        held = held_steps(recorder, commands, i, steps)
        first_miss = min([first_miss, *(k for k, s in enumerate(held) if s != k)])
    assert (first_miss == steps) == (summary['deadline_misses'] == 0)
    reference = simulate_sampled(scenario, t_end=duration)
    for col, i in enumerate(scenario.robot_ids):
        _, poses = recorder.poses(i)
        deviation = np.max(
            np.abs(poses[: first_miss + 1] - reference.poses[: first_miss + 1, :, col])
        )
        assert deviation < TOLERANCE, (
            f'robot {i}: {deviation:.3g} before step {first_miss} '
            f'({summary["deadline_misses"]} misses)'
        )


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
    # Its status says so too (waited for: the probe may match the status writer late).
    probe.wait_for(
        lambda: (
            (status := recorder.messages('/robot2/status')) and status[-1].missing_neighbours == 1
        ),
        30,
        "controller 2's status with one missing neighbour",
    )
    assert killed_at > 0


@pytest.mark.parametrize('dtheta', [3.0, -3.0])
def test_a_heading_kick_gives_the_reference_run(stack, probe, dtheta):
    path = CONFIG / 'kobuki_tracking_connected_bounded.yaml'
    scenario = dataclasses.replace(load_scenario(path), perturbations=())
    duration = 6.0
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    start_stack(stack, path, scenario, lockstep=True, duration=duration, rate=2.0)
    probe.wait_for(lambda: steps_seen(recorder, 1) > 20, 60, 'the run to be under way')
    # Half a turn or more at once is refused (a controller sees its heading modulo 2 pi: the
    # run was 3.0 m off the reference after a 4 rad kick, 1.8 m after 100 rad).
    for too_far in (4.0, 100.0, -3.5):
        refused = probe.call(Perturb, '/perturb', Perturb.Request(robot_id=1, dtheta=too_far))
        assert not refused.success and '|dtheta| <= 3 rad' in refused.message, refused.message
    reply = probe.call(Perturb, '/perturb', Perturb.Request(robot_id=1, dtheta=dtheta))
    assert reply.success, reply.message
    steps = round(duration * scenario.control_rate)
    assert run_to_end(stack, probe, 120, recorder, steps + 1) == 0
    (event,) = recorder.messages('/perturbations')
    assert (event.robot_id, event.dtheta) == (1, dtheta)
    reference = perturbed_reference(scenario, 1, 0.0, 0.0, dtheta, event.step, duration)
    for col, i in enumerate(scenario.robot_ids):
        _, poses = recorder.poses(i)
        deviation = np.max(np.abs(poses[:, :2] - reference.poses[:, :2, col]))
        assert deviation < TOLERANCE, f'robot {i}: largest position deviation {deviation:.3g}'
