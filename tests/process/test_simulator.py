"""The simulator alone, driven by the test: robot limits, run ids, /tf, /diagnostics, /perturb.

The probe takes the controllers' place (it publishes every robot's StepCommand of step k once
it has the odometry of step k, or Twists in real time), so what the simulator must do with
each command is known exactly: the expected poses are the exact arcs of the commands after
the scenario's robot limits (``scenario.fleet_limits().apply``).
"""

from __future__ import annotations

import json
import math
import re
import signal
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry

from formation_ctrl.core.kinematics import arc_step
from formation_ctrl.core.perturbation import MAX_ROBOT_ID, MAX_SHIFT, MAX_TURN
from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import Scenario, load_scenario
from formation_ctrl.ros import interfaces as ifc
from formation_ctrl.ros.diagnostics import WARN
from formation_ctrl.ros.qos import LATEST_QOS, profile
from formation_msgs.msg import StepCommand
from formation_msgs.srv import Perturb
from tf2_msgs.msg import TFMessage
from unicycle_sim.sim_node import PERTURB_QOS

from .conftest import CONFIG, ROOT, Probe, Stack
from .stack_helpers import StackRecorder, run_to_end, start_stack

SIM = ROOT / 'install' / 'unicycle_sim' / 'lib' / 'unicycle_sim' / 'unicycle_sim'
LIMITED = CONFIG / 'kobuki_tracking_connected_clipped.yaml'
PAPER = CONFIG / 'paper_tracking_connected.yaml'


def start_sim(stack: Stack, scenario: Path, *params: str) -> Path:
    """The simulator of ``scenario`` alone, waiting for the probe only; ``params`` are
    ``NAME:=VALUE`` texts. Returns the path of its summary."""
    summary = stack.tmp_path / 'summary.json'
    given = (
        f'scenario:={scenario}',
        'wait_for_stack:=false',
        'wait_for_nodes:=[/test_probe]',
        f'summary:={summary}',
        'progress_period:=0.0',
        *params,
    )
    stack.start('sim', [str(SIM), '--ros-args', *(a for p in given for a in ('-p', p))])
    return summary


def stamp_of(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Controllers:
    """The probe as every robot's controller in lockstep: for each step k, once the odometry
    of step k is in, ``forged(k)`` (StepCommands of another run, first) then the genuine
    command ``commands(k) (2, N)`` stamped ``run_id``."""

    def __init__(self, probe: Probe, scenario: Scenario) -> None:
        self.probe = probe
        self.ids = scenario.robot_ids
        self.period_ns = scenario.period_ns
        qos = profile(ifc.STEP_CMD)
        self.pubs = {
            i: probe.node.create_publisher(StepCommand, f'/robot{i}/step_cmd', qos)
            for i in self.ids
        }
        self.odom = {
            i: probe.collect(Odometry, f'/robot{i}/odom', depth=10_000, transient_local=True)
            for i in self.ids
        }

    def run(
        self,
        steps: int,
        commands: Callable[[int], np.ndarray],
        run_id: int = 0,
        forged: Callable[[int], list[StepCommand]] = lambda k: [],
    ) -> None:
        self.probe.wait_for(
            lambda: all(p.get_subscription_count() for p in self.pubs.values()),
            30,
            'the simulator to subscribe to every step_cmd',
        )
        for k in range(steps):
            self.probe.wait_for(partial(self.arrived, k), 30, f'the odometry of step {k}')
            for msg in forged(k):
                self.pubs[msg.robot_id].publish(msg)
            u = commands(k)
            for col, i in enumerate(self.ids):
                self.pubs[i].publish(
                    StepCommand(
                        robot_id=i, run_id=run_id, step=k, v=float(u[0, col]),
                        omega=float(u[1, col]),
                    )
                )  # fmt: skip

    def arrived(self, k: int) -> bool:
        """Whether every robot's odometry of step k is in."""
        return all(len(self.odom[i]) > k for i in self.ids)

    def poses(self) -> np.ndarray:
        """``(K, 3, N)``: x, y and the heading (unwrapped) of every robot at every step."""
        out = []
        for i in self.ids:
            msgs = self.odom[i]
            for k, m in enumerate(msgs):
                assert stamp_of(m) == k * self.period_ns, f'robot {i}: odometry {k} out of order'
            yaw = np.unwrap([2 * math.atan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w)
                             for m in msgs])  # fmt: skip
            out.append([(m.pose.pose.position.x, m.pose.pose.position.y, a)
                        for m, a in zip(msgs, yaw, strict=True)])  # fmt: skip
        return np.transpose(np.array(out), (1, 2, 0))

    def twists(self) -> np.ndarray:
        """``(K, 2, N)``: the twist (v, omega) each odometry reports."""
        return np.transpose(
            np.array(
                [[(m.twist.twist.linear.x, m.twist.twist.angular.z) for m in self.odom[i]]
                 for i in self.ids]
            ),
            (1, 2, 0),
        )  # fmt: skip


def expected_run(scenario: Scenario, steps: int, commands: Callable[[int], np.ndarray]) -> Any:
    """The poses ``(steps + 1, 3, N)`` and held commands ``(steps, 2, N)`` of ``commands``
    after the robot limits, each step the exact arc; and the saturated steps per robot."""
    limits = scenario.fleet_limits()
    q = np.array([r.initial_pose for r in scenario.robots], dtype=float).T
    poses, held, cut = [q], [], np.zeros(len(scenario.robot_ids), dtype=int)
    for k in range(steps):
        u, acted = limits.apply(commands(k))
        held.append(u)
        cut += acted
        q = arc_step(q, u[0], u[1], scenario.period_ns * 1e-9)
        poses.append(q)
    return np.array(poses), np.array(held), cut


def above_the_limits(k: int) -> np.ndarray:
    """Robot 1 too fast, robot 2 inside the limits, robot 3 turning too fast (every step)."""
    return np.array([[2.0 + 0.01 * k, 0.5, 0.3], [0.2, -1.0, -5.0 - 0.1 * k]])


def read_summary(path: Path) -> dict[str, Any]:
    data = json.loads(path.read_text())
    assert data['format'] == 3
    return data


# --- 1. robot limits --------------------------------------------------------------------------


def test_lockstep_commands_above_the_robot_limits_move_the_robots_only_as_fast_as_they_can(
    stack: Stack, probe: Probe
) -> None:
    scenario = load_scenario(LIMITED)
    steps = 20  # 0.4 s at 50 Hz
    controllers = Controllers(probe, scenario)
    summary = start_sim(stack, LIMITED, 'lockstep:=true', 'real_time_factor:=0.0', 'duration:=0.4')
    controllers.run(steps, above_the_limits)
    assert stack.wait('sim', 60) == 0, stack.log('sim')
    probe.wait_for(lambda: all(len(o) > steps for o in controllers.odom.values()), 10, 'the end')
    poses, held, cut = expected_run(scenario, steps, above_the_limits)
    got = controllers.poses()
    np.testing.assert_array_equal(got[:, :2], poses[:, :2])
    assert np.max(np.abs(got[:, 2] - poses[:, 2])) < 1e-12
    twists = controllers.twists()
    np.testing.assert_array_equal(twists[1:], held)
    assert np.all(np.abs(twists[:, 0]) <= 0.7) and np.all(np.abs(twists[:, 1]) <= math.pi)
    step = np.hypot(*np.diff(got[:, :2], axis=0).transpose(1, 0, 2))
    assert np.all(step <= 0.7 * 0.02 * (1 + 1e-12)), 'a robot moved faster than 0.7 m/s'
    assert cut.tolist() == [steps, 0, steps]
    saturation = read_summary(summary)['saturation']
    assert saturation == {
        'steps': steps,
        'robots': {'1': steps, '2': 0, '3': steps},
        'share': {'1': 1.0, '2': 0.0, '3': 1.0},
    }
    assert 'robot limits: the simulator saturated' in stack.log('sim')


def test_a_lockstep_stack_with_robot_limits_equals_the_reference_and_the_simulator_cuts_nothing(
    stack: Stack, probe: Probe
) -> None:
    """The controllers saturate into the scenario's limits first: the simulator's limits are
    then a no-op (as in the reference), so the run is the reference's and nothing is counted."""
    scenario = load_scenario(LIMITED)
    duration = 4.0
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    summary = stack.tmp_path / 'summary.json'
    start_stack(stack, LIMITED, scenario, lockstep=True, duration=duration, summary=summary)
    steps = round(duration * 1e9 / scenario.period_ns)
    assert run_to_end(stack, probe, 300, recorder, steps + 1) == 0, stack.logs()
    reference = simulate_sampled(scenario, t_end=duration)
    assert reference.saturated is not None and reference.saturated.any(), 'no limit ever acted'
    for col, i in enumerate(scenario.robot_ids):
        t, poses = recorder.poses(i)
        np.testing.assert_array_equal(t, reference.t)
        deviation = np.max(np.abs(poses - reference.poses[:, :, col]))
        assert deviation < 1e-9, f'robot {i}: largest pose deviation {deviation:.3g}'
    saturation = read_summary(summary)['saturation']
    assert saturation['steps'] == steps and set(saturation['robots'].values()) == {0}


def test_real_time_twists_above_the_robot_limits_move_the_robots_only_as_fast_as_they_can(
    stack: Stack, probe: Probe
) -> None:
    scenario = load_scenario(LIMITED)
    odom = {
        i: probe.collect(Odometry, f'/robot{i}/odom', depth=10_000, transient_local=True)
        for i in scenario.robot_ids
    }
    twist_pubs = {
        i: probe.node.create_publisher(Twist, f'/robot{i}/cmd_vel', LATEST_QOS)
        for i in scenario.robot_ids
    }
    summary = start_sim(stack, LIMITED, 'twist_commands:=true', 'cmd_timeout:=600.0')
    probe.wait_for(
        lambda: all(p.get_subscription_count() for p in twist_pubs.values()), 30, 'cmd_vel'
    )

    def drive() -> bool:
        """Send every robot's Twist (again: the simulator drops those before its start)."""
        for i, pub in twist_pubs.items():
            msg = Twist()
            msg.linear.x, msg.angular.z = 3.0 * i, -7.0
            pub.publish(msg)
        return all(len(o) > 30 for o in odom.values())

    probe.wait_for(drive, 30, '30 real-time steps')
    stack.signal('sim', signal.SIGINT)
    stack.wait('sim', 30)
    for i in scenario.robot_ids:
        twists = [(m.twist.twist.linear.x, m.twist.twist.angular.z) for m in odom[i]]
        moving = [t for t in twists if t != (0.0, 0.0)]
        assert moving, f'robot {i} never moved'
        assert all(abs(v) <= 0.7 and abs(w) <= math.pi for v, w in twists), twists
        assert moving[-1] == (0.7, -math.pi)
    data = read_summary(summary)['saturation']
    assert all(data['robots'][str(i)] > 0 for i in scenario.robot_ids), data


# --- 5. run ids -------------------------------------------------------------------------------


def test_forged_step_commands_of_another_run_or_no_message_change_nothing_and_are_counted(
    stack: Stack, probe: Probe
) -> None:
    scenario = load_scenario(LIMITED)
    steps = 20

    def inside(k: int) -> np.ndarray:
        return np.array([[0.3, 0.2, 0.1], [0.1 * k, -0.2, 0.4]])

    garbage = probe.node.create_publisher(StepCommand, '/robot1/step_cmd', profile(ifc.STEP_CMD))

    def forged(k: int) -> list[StepCommand]:
        """Before every genuine command: each robot's command of step k from run 78 (and, on
        another publisher, bytes that are no StepCommand)."""
        garbage.publish(b'\x00\x01\x00\x00' + bytes([k]) * 9)
        return [StepCommand(robot_id=i, run_id=78, step=k, v=0.7, omega=3.0) for i in (1, 2, 3)]

    controllers = Controllers(probe, scenario)
    summary = start_sim(
        stack, LIMITED, 'lockstep:=true', 'real_time_factor:=0.0', 'duration:=0.4', 'run_id:=77'
    )
    controllers.run(steps, inside, run_id=77, forged=forged)
    assert stack.wait('sim', 60) == 0, stack.log('sim')
    probe.wait_for(lambda: all(len(o) > steps for o in controllers.odom.values()), 10, 'the end')
    poses, _, _ = expected_run(scenario, steps, inside)
    got = controllers.poses()
    np.testing.assert_array_equal(got[:, :2], poses[:, :2])
    data = read_summary(summary)
    assert data['stray_messages'] == 3 * steps
    assert data['malformed_messages'] == steps
    log = stack.log('sim')
    malformed = r'ignoring a step_cmd message: \d+ bytes are not a StepCommand'
    assert len(re.findall(malformed, log)) == 1
    for i in (1, 2, 3):
        warnings = re.findall(
            rf'robot {i}: ignoring StepCommands of run 78 \(this run is 77\)', log
        )
        assert len(warnings) == 1, log[-3000:]


# --- 2. /tf -----------------------------------------------------------------------------------


def test_tf_gives_every_robots_pose_of_every_tenth_step_stamped_with_its_sim_time(
    stack: Stack, probe: Probe
) -> None:
    scenario = load_scenario(PAPER)
    steps = 40  # 0.2 s at 200 Hz; tf_rate 20 Hz: every 10th step

    def moving(k: int) -> np.ndarray:
        return np.array([[0.3, 0.2, 0.1], [0.5, -0.2, 0.4]])

    frames = probe.collect(TFMessage, '/tf', depth=1000)
    controllers = Controllers(probe, scenario)
    start_sim(stack, PAPER, 'lockstep:=true', 'real_time_factor:=0.0', 'duration:=0.2')
    probe.wait_for(lambda: probe.matched('/tf') >= 1, 30, 'the simulator to publish /tf')
    controllers.run(steps, moving)
    assert stack.wait('sim', 60) == 0, stack.log('sim')
    probe.wait_for(lambda: len(frames) >= 5, 10, '/tf of steps 0, 10, 20, 30 and 40')
    probe.wait_for(lambda: all(len(o) > steps for o in controllers.odom.values()), 10, 'the end')
    assert [stamp_of(f.transforms[0]) for f in frames] == [
        k * scenario.period_ns for k in (0, 10, 20, 30, 40)
    ]
    for message in frames:
        k = stamp_of(message.transforms[0]) // scenario.period_ns
        assert [t.child_frame_id for t in message.transforms] == [
            f'robot{i}/base_link' for i in scenario.robot_ids
        ]
        for t, i in zip(message.transforms, scenario.robot_ids, strict=True):
            odom = controllers.odom[i][k].pose.pose
            assert t.header.frame_id == 'world' and stamp_of(t) == stamp_of(controllers.odom[i][k])
            assert (t.transform.translation.x, t.transform.translation.y) == (
                odom.position.x,
                odom.position.y,
            )
            assert t.transform.rotation.z == pytest.approx(odom.orientation.z, abs=1e-15)
            assert t.transform.rotation.w == pytest.approx(odom.orientation.w, abs=1e-15)


def test_tf_rate_0_publishes_no_tf(stack: Stack, probe: Probe) -> None:
    scenario = load_scenario(PAPER)
    controllers = Controllers(probe, scenario)
    start_sim(stack, PAPER, 'lockstep:=true', 'real_time_factor:=0.0', 'duration:=0.05',
              'tf_rate:=0.0')  # fmt: skip
    controllers.run(10, lambda k: np.zeros((2, 3)))
    assert stack.wait('sim', 60) == 0, stack.log('sim')
    topics = dict(probe.node.get_topic_names_and_types())
    assert '/tf' not in topics or not probe.node.count_publishers('/tf')


# --- 3. /diagnostics --------------------------------------------------------------------------


def test_diagnostics_report_the_run_once_a_second_with_the_simulators_saturation_and_strays(
    stack: Stack, probe: Probe
) -> None:
    scenario = load_scenario(LIMITED)
    steps = 150  # 3 s of sim time, paced at the wall-clock rate: 2 or 3 windows

    def forged(k: int) -> list[StepCommand]:
        return [StepCommand(robot_id=2, run_id=5, step=k)] if k % 10 == 0 else []

    diagnostics = probe.collect(DiagnosticArray, '/diagnostics')
    controllers = Controllers(probe, scenario)
    start_sim(
        stack, LIMITED, 'lockstep:=true', 'real_time_factor:=1.0', 'duration:=3.0', 'run_id:=9'
    )
    controllers.run(steps, above_the_limits, run_id=9, forged=forged)
    assert stack.wait('sim', 60) == 0, stack.log('sim')

    def running() -> list[Any]:
        return [
            s
            for d in diagnostics
            for s in d.status
            if s.name == 'formation/simulator' and s.message != 'idle'
        ]

    probe.wait_for(lambda: len(running()) >= 2, 10, 'two windows of the run on /diagnostics')
    for status in running():
        values = {kv.key: kv.value for kv in status.values}
        assert status.level == bytes([WARN]) and status.hardware_id == 'simulator'
        assert 'commands outside the limits of robots 1, 3 saturated by the simulator' in (
            status.message
        )
        assert float(values['step_rate [1/s]']) > 0 and int(values['saturated_steps']) > 0
    strays = sum(
        int({kv.key: kv.value for kv in s.values}['stray_messages'])
        for d in diagnostics
        for s in d.status
        if s.name == 'formation/simulator'
    )
    assert 0 < strays <= 15
    assert any('StepCommands of another run ignored' in s.message for s in running())


# --- 4. /perturb ------------------------------------------------------------------------------

#: Requests per client, and clients.
BURST, CLIENTS = 1000, 3


@pytest.mark.parametrize('lockstep', [True, False])
def test_a_burst_of_requests_from_three_clients_gets_every_reply(
    stack: Stack, probe: Probe, lockstep: bool
) -> None:
    start_sim(
        stack, PAPER, f'lockstep:={str(lockstep).lower()}', 'step_timeout:=600.0',
        'startup_timeout:=600.0', 'contact_distance:=0.0',
    )  # fmt: skip
    clients = [probe.node.create_client(Perturb, '/perturb', qos_profile=PERTURB_QOS)]
    clients += [
        probe.node.create_client(Perturb, '/perturb', qos_profile=PERTURB_QOS)
        for _ in range(CLIENTS - 1)
    ]
    for client in clients:
        probe.wait_for(client.service_is_ready, 30, 'the /perturb service')
    futures = [
        client.call_async(Perturb.Request(robot_id=(n % 4) + 1, dx=1e-6 * (n % 7)))
        for n in range(BURST)
        for client in clients
    ]
    try:
        probe.wait_for(lambda: all(f.done() for f in futures), 60, 'every reply')
    except AssertionError as err:
        answered = sum(f.done() for f in futures)
        raise AssertionError(f'{err}: {answered} of {len(futures)} answered') from None
    replies = [f.result() for f in futures]
    assert all(r.success or r.message.startswith('rejected: ') for r in replies)
    assert sum(r.success for r in replies) == len(futures) * 3 // 4
    refused = [r for r in replies if not r.success]
    assert all('unknown robot 4' in r.message for r in refused)


#: Requests out of range and what the refusal must name (uint32's largest id: an unknown
#: robot; the float bounds just above MAX_SHIFT and MAX_TURN; the largest float; non-finite).
OUT_OF_RANGE = [
    ({'robot_id': MAX_ROBOT_ID, 'dx': 1.0}, 'unknown robot 4294967295'),
    ({'robot_id': 0, 'dx': 1.0}, 'robot_id=0 is not a robot id'),
    ({'robot_id': 1, 'dx': math.nextafter(MAX_SHIFT, math.inf)}, 'dx=1000 is out of range'),
    ({'robot_id': 2, 'dy': -1.7976931348623157e308}, 'dy=-1.79769e+308 is out of range'),
    ({'robot_id': 3, 'dtheta': math.nextafter(MAX_TURN, math.inf)}, 'dtheta=3 is out of'),
    ({'robot_id': 1, 'dx': math.nan}, 'dx=nan is not a finite number'),
    ({'robot_id': 1, 'dtheta': -math.inf}, 'dtheta=-inf is not a finite number'),
]


def test_a_request_outside_the_range_is_refused_naming_the_value(
    stack: Stack, probe: Probe
) -> None:
    start_sim(stack, PAPER, 'startup_timeout:=600.0')
    for request, fragment in OUT_OF_RANGE:
        reply = probe.call(Perturb, '/perturb', Perturb.Request(**request))
        assert not reply.success and fragment in reply.message, (request, reply.message)
        assert reply.message.endswith('nothing changed'), reply.message
    edge = Perturb.Request(robot_id=1, dx=MAX_SHIFT, dy=-MAX_SHIFT, dtheta=MAX_TURN)
    reply = probe.call(Perturb, '/perturb', edge)
    assert reply.success and (reply.x, reply.theta) == (4.65 + MAX_SHIFT, 0.43 + MAX_TURN)
