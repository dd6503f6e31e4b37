"""Starting the real stack from the launcher's description, and collecting what it publishes."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message

from formation_ctrl.core.scenario import Scenario, load_scenario
from formation_ctrl.launch.spec import StackSpec, processes
from formation_msgs.msg import ControllerStatus, PerturbationEvent, StepCommand, TrackingError

from .conftest import CONFIG, Probe, Stack

PAPER = CONFIG / 'paper_tracking_connected.yaml'


def start_stack(
    stack: Stack,
    scenario_path: Path,
    scenario: Scenario,
    *,
    lockstep: bool,
    duration: float | None = None,
    rate: float | None = None,
    wait_for: tuple[str, ...] = ('/test_probe',),
    sim_params: tuple[str, ...] = (),
    controller_params: tuple[str, ...] = (),
    **options: Any,
) -> StackSpec:
    """Start the stack of ``scenario_path`` as scripts/run.sh would, without a recorder: the
    virtual centre, the controllers and the simulator, which also waits for ``wait_for``.

    ``scenario`` is what the test compares against; its robots must be the file's.
    ``sim_params`` and ``controller_params`` are ``NAME:=VALUE`` texts (run.sh's --param).
    ``options`` are further StackSpec.create options (``robots_per_process``, ``discovery``,
    ``record`` with ``bag``, ...).
    """
    spec = StackSpec.create(
        scenario_path,
        lockstep=lockstep,
        duration=duration,
        rate=rate,
        logs=stack.tmp_path,
        wait_for=wait_for,
        params=[f'sim:{p}' for p in sim_params] + [f'controller:{p}' for p in controller_params],
        **{'record': False, **options},
    )
    assert spec.robot_ids == scenario.robot_ids, "the scenario is not the file's"
    stack.launch(processes(spec))
    return spec


class StackRecorder:
    """Collects (raw) odometry, tracking errors, commands, status and perturbation events.

    ``raw`` is keyed by the topics' names in the root namespace (``/robot1/odom``); the
    subscriptions are to those names in ``stack_ns``, or to ``renamed[name]`` (absolute) for a
    topic remapped elsewhere.
    """

    def __init__(
        self,
        probe: Probe,
        robot_ids: tuple[int, ...],
        lockstep: bool,
        stack_ns: str = '/',
        renamed: Mapping[str, str] | None = None,
    ) -> None:
        self.ids = robot_ids
        depth = 100_000
        prefix = stack_ns.rstrip('/')
        moved = dict(renamed or {})

        def raw(msg_type: type, topic: str) -> list:
            name = moved.get(topic, prefix + topic)
            return probe.collect(msg_type, name, raw=True, depth=depth, transient_local=True)

        self.raw = {}
        for i in robot_ids:
            self.raw[f'/robot{i}/odom'] = raw(Odometry, f'/robot{i}/odom')
            self.raw[f'/robot{i}/tracking_error'] = raw(TrackingError, f'/robot{i}/tracking_error')
            self.raw[f'/robot{i}/status'] = raw(ControllerStatus, f'/robot{i}/status')
            if lockstep:
                self.raw[f'/robot{i}/step_cmd'] = raw(StepCommand, f'/robot{i}/step_cmd')
        self.raw['/perturbations'] = raw(PerturbationEvent, '/perturbations')
        self.types = {
            'odom': Odometry,
            'tracking_error': TrackingError,
            'status': ControllerStatus,
            'step_cmd': StepCommand,
            'perturbations': PerturbationEvent,
        }

    def same_as(self, topic: str, payloads: list[bytes]) -> bool:
        """Whether this recorder's first ``len(payloads)`` messages on ``topic`` are, field by
        field and in size, those of ``payloads`` (raw messages of the same topic). Not byte
        for byte: Fast CDR leaves the alignment padding (e.g. after a header's frame_id)
        uninitialised, so two publications of one message may differ there."""
        mine = self.raw[topic][: len(payloads)]
        msg_type = self.types[topic.rsplit('/', 1)[1]]
        return [len(b) for b in mine] == [len(b) for b in payloads] and [
            deserialize_message(b, msg_type) for b in mine
        ] == [deserialize_message(b, msg_type) for b in payloads]

    def messages(self, topic: str) -> list:
        msg_type = self.types[topic.rsplit('/', 1)[1]]
        return [deserialize_message(b, msg_type) for b in self.raw[topic]]

    def poses(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(t (K,) [s], poses (K, 3))`` of robot i from its odometry (heading unwrapped)."""
        msgs = self.messages(f'/robot{i}/odom')
        t = np.array([(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) * 1e-9 for m in msgs])
        xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in msgs])
        yaw = np.unwrap(
            [2 * np.arctan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w) for m in msgs]
        )
        return t, np.column_stack((xy, yaw)).reshape(-1, 3)

    def errors(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(steps (K,), e (K, 2) [m])`` robot i published."""
        msgs = self.messages(f'/robot{i}/tracking_error')
        return np.array([m.step for m in msgs]), np.array([(m.ex, m.ey) for m in msgs])


def run_to_end(
    stack: Stack, probe: Probe, timeout: float, recorder: StackRecorder, odom_count: int | None
) -> int:
    """Spin the probe until the simulator exits and, if ``odom_count`` is given, until every
    robot's odometry count reached it; return the simulator's exit code."""
    sim = stack.procs['sim']
    probe.wait_for(lambda: sim.poll() is not None, timeout, 'the simulator to finish the run')
    if odom_count is not None:
        probe.wait_for(
            lambda: all(
                len(recorder.raw[f'/robot{i}/{topic}']) >= odom_count
                for i in recorder.ids
                for topic in ('odom', 'tracking_error')
            ),
            10,
            f'{odom_count} odometry and tracking-error messages per robot',
        )
    return sim.returncode


def run_paper(stack: Stack, probe: Probe, duration: float, **options: Any) -> StackRecorder:
    """A lockstep run of config/paper_tracking_connected.yaml for ``duration`` [s] (``options``
    as for :func:`start_stack`), recorded by the probe until its last step."""
    scenario = load_scenario(PAPER)
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    start_stack(stack, PAPER, scenario, lockstep=True, duration=duration, **options)
    steps = round(duration * scenario.control_rate) + 1
    assert run_to_end(stack, probe, 300, recorder, steps) == 0, stack.logs()
    return recorder
