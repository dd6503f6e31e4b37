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

import signal
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.recording.reader import open_bag, read_messages

from .conftest import CONFIG, PEERS, Probe, Stack
from .stack_helpers import StackRecorder, run_to_end, start_stack

POSE_TOLERANCE = 1e-9
PAPER = CONFIG / 'paper_tracking_connected.yaml'


def server_port(domain_id: int) -> int:
    """A Discovery Server port for this test's domain (11811 + domain id: test domains are
    110..209, so the port is below every DDS port of those domains and unique per domain)."""
    return 11811 + domain_id


@pytest.fixture
def client_probe(monkeypatch, domain_id: int) -> Iterator[Probe]:
    """A super-client probe of the test's Discovery Server (the environment is read when its
    participant is created)."""
    monkeypatch.setenv('ROS_DISCOVERY_SERVER', f'127.0.0.1:{server_port(domain_id)}')
    monkeypatch.setenv('ROS_SUPER_CLIENT', 'TRUE')
    probe = Probe(domain_id)
    yield probe
    probe.close()


def run_paper(stack: Stack, probe: Probe, duration: float, **options: Any) -> StackRecorder:
    scenario = load_scenario(PAPER)
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    start_stack(stack, PAPER, scenario, lockstep=True, duration=duration, **options)
    steps = round(duration * scenario.control_rate) + 1
    assert run_to_end(stack, probe, 300, recorder, steps) == 0, stack.logs()
    return recorder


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


#: Extra participants beside the stack: CROWD_PROCESSES processes of CROWD_EACH contexts.
CROWD_PROCESSES, CROWD_EACH = 4, 12


def test_with_a_discovery_server_the_gate_the_recorder_and_a_probe_see_50_participants(
    stack, client_probe, domain_id, tmp_path
):
    port = server_port(domain_id)
    crowd = [f'/crowd{i}/crowd' for i in range(CROWD_PROCESSES * CROWD_EACH)]
    for k in range(CROWD_PROCESSES):
        stack.python(
            f'crowd{k}',
            PEERS / 'crowd_peer.py',
            str(k * CROWD_EACH),
            str(CROWD_EACH),
            ROS_DISCOVERY_SERVER=f'127.0.0.1:{port}',
            ROS_SUPER_CLIENT='FALSE',
        )
    bag = tmp_path / 'bag'
    duration = 2.0
    # The simulator waits for every crowd node too: its gate must see all of them.
    recorder = run_paper(
        stack,
        client_probe,
        duration,
        discovery=f'server:{port}',
        record=True,
        bag=bag,
        wait_for=('/test_probe', *crowd),
    )
    stack.signal('recorder', signal.SIGINT)
    assert stack.wait('recorder', 60) == 0, stack.log('recorder')
    names = {
        ns.rstrip('/') + '/' + n for n, ns in client_probe.node.get_node_names_and_namespaces()
    }
    participants = 3 + 1 + 1 + 1 + len(crowd) + 1  # controllers, centre, sim, recorder, probe
    assert participants > 50
    assert set(crowd) <= names, sorted(set(crowd) - names)[:5]
    assert 'every participant is up' in stack.log('sim')
    info = open_bag(bag)
    steps = round(duration * 200) + 1
    for i in (1, 2, 3):
        topic = f'/robot{i}/odom'
        assert info.topics[topic].count == steps, (topic, info.topics[topic].count)
        recorded = [m.data for m in read_messages(info, [topic])]
        assert recorded == recorder.raw[topic][:steps], topic
