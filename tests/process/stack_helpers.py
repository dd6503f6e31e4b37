"""Starting the real stack from the per-node scripts, and collecting what it publishes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from formation_msgs.msg import ControllerStatus, StepCommand, TrackingError
from nav_msgs.msg import Odometry

from formation_ctrl.scenario import Scenario

from .conftest import SCRIPTS, Probe, Stack


def start_stack(
    stack: Stack,
    scenario_path: Path,
    scenario: Scenario,
    *,
    lockstep: bool,
    duration: float | None = None,
    wait_for: tuple[str, ...] = ('/test_probe',),
    sim_params: tuple[str, ...] = (),
    controller_params: tuple[str, ...] = (),
    robots: tuple[int, ...] | None = None,
) -> None:
    """Start the virtual centre, the controllers (of ``robots``, default all) and the sim."""
    mode = ['--lockstep'] if lockstep else []
    stack.start('virtual_center', [str(SCRIPTS / 'virtual_center.sh'), str(scenario_path), *mode])
    for i in scenario.robot_ids if robots is None else robots:
        params = [arg for p in controller_params for arg in ('--param', p)]
        stack.start(
            f'controller{i}',
            [str(SCRIPTS / 'controller.sh'), str(scenario_path), str(i), *mode, *params],
        )
    params = [f'wait_for_nodes:=[{",".join(wait_for)}]' if wait_for else 'wait_for_nodes:=[""]']
    if duration is not None:
        params.append(f'duration:={float(duration)}')
    if lockstep:
        params.append('real_time_factor:=0.0')
    params += list(sim_params)
    stack.start(
        'sim',
        [str(SCRIPTS / 'sim.sh'), str(scenario_path), *mode]
        + [arg for p in params for arg in ('--param', p)],
    )


class StackRecorder:
    """Collects odometry, tracking errors, commands and status of every robot in the probe."""

    def __init__(self, probe: Probe, robot_ids: tuple[int, ...], lockstep: bool) -> None:
        self.ids = robot_ids
        self.odom = {i: probe.collect(Odometry, f'/robot{i}/odom', depth=100) for i in robot_ids}
        self.errors = {
            i: probe.collect(TrackingError, f'/robot{i}/tracking_error', depth=100)
            for i in robot_ids
        }
        self.status = {
            i: probe.collect(ControllerStatus, f'/robot{i}/status', depth=100) for i in robot_ids
        }
        if lockstep:
            self.commands = {
                i: probe.collect(StepCommand, f'/robot{i}/step_cmd', depth=100) for i in robot_ids
            }

    def poses(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """``(t (K,), poses (K, 3))`` of robot i from its odometry (heading unwrapped)."""
        msgs = self.odom[i]
        t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs])
        xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in msgs])
        yaw = np.unwrap(
            [2 * np.arctan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w) for m in msgs]
        )
        return t, np.column_stack((xy, yaw))
