"""The stack at scale: several robots per process, and discovery past LOCALHOST's limit.

* Several controllers in one process (``--robots-per-process K``) are still one node per robot
  talking through topics only: a lockstep run publishes byte for byte what one process per
  robot publishes, and equals the sampled reference.
* With ``--discovery server`` the Fast DDS Discovery Server replaces LOCALHOST discovery (which
  probes about 32 participant ports per host): with 50+ participants on the host, the
  simulator's start-up gate sees every node it waits for, the recorder records every step, and a
  super-client probe sees the whole graph.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario

from .conftest import CONFIG, assert_passes_alone
from .stack_helpers import run_paper

POSE_TOLERANCE = 1e-9
ISOLATED = Path(__file__).resolve().parent / 'isolated'
PAPER = CONFIG / 'paper_tracking_connected.yaml'


def test_three_robots_in_one_process_publish_exactly_what_three_processes_do(stack, probe):
    duration = 3.0
    alone = run_paper(stack, probe, duration)
    stack.stop_all()
    payloads = {topic: list(raw) for topic, raw in alone.raw.items()}
    for raw in alone.raw.values():
        raw.clear()
    grouped = run_paper(stack, probe, duration, robots_per_process=3)
    assert 'controllers1-3' in stack.procs
    scenario = load_scenario(PAPER)
    for i in scenario.robot_ids:
        for topic in (f'/robot{i}/odom', f'/robot{i}/tracking_error', f'/robot{i}/step_cmd'):
            assert len(payloads[topic]) > 500, topic
            assert grouped.raw[topic][: len(payloads[topic])] == payloads[topic], topic
    reference = simulate_sampled(scenario, t_end=duration)
    for col, i in enumerate(scenario.robot_ids):
        _, poses = grouped.poses(i)
        assert np.max(np.abs(poses - reference.poses[:, :, col])) < POSE_TOLERANCE
        _, errors = grouped.errors(i)
        assert np.max(np.abs(errors - reference.errors[:, :, col])) < POSE_TOLERANCE


def test_with_a_discovery_server_the_gate_the_recorder_and_a_probe_see_50_participants():
    """Runs tests/process/isolated/test_discovery_server.py in a pytest process of its own: once
    a participant of a process was created with ROS_DISCOVERY_SERVER set, the process's later
    participants no longer discover anyone by LOCALHOST discovery (Fast DDS keeps the setting),
    so its super-client probe would break every later test of this process."""
    assert_passes_alone(ISOLATED / 'test_discovery_server.py')
