"""The stack at scale: several robots per process, and discovery past LOCALHOST's limit.

* Several controllers in one process (``--robots-per-process K``) are still one node per robot
  talking through topics only: a lockstep run publishes, message for message, what one
  process per robot publishes, and equals the sampled reference.
* With ``--discovery server`` the Fast DDS Discovery Server replaces LOCALHOST discovery (which
  probes about 32 participant ports per host): with 50+ participants on the host, the
  simulator's start-up gate sees every node it waits for, the recorder records every step of the
  reference run, and a super client sees the whole graph.
"""

from __future__ import annotations

import signal

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.recording.reader import open_bag, read_messages
from formation_ctrl.ros.convert import odometry_pose

from .conftest import PEERS, wait_until
from .stack_helpers import PAPER, run_paper, start_stack

POSE_TOLERANCE = 1e-9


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
            assert grouped.same_as(topic, payloads[topic]), topic
    reference = simulate_sampled(scenario, t_end=duration)
    for col, i in enumerate(scenario.robot_ids):
        _, poses = grouped.poses(i)
        assert np.max(np.abs(poses - reference.poses[:, :, col])) < POSE_TOLERANCE
        _, errors = grouped.errors(i)
        assert np.max(np.abs(errors - reference.errors[:, :, col])) < POSE_TOLERANCE


def server_port(domain_id: int) -> int:
    """A Discovery Server port for this test's domain (11811 + domain id: test domains are
    50..99, so the port is below every DDS port of those domains and unique per domain)."""
    return 11811 + domain_id


#: Extra participants beside the stack: CROWD_PROCESSES processes of CROWD_EACH contexts.
CROWD_PROCESSES, CROWD_EACH = 4, 12


def test_with_a_discovery_server_the_gate_the_recorder_and_a_super_client_see_50_participants(
    stack, domain_id, tmp_path
):
    """No participant of this test's process: one created with ROS_DISCOVERY_SERVER set
    changes discovery for every later participant of its process (Fast DDS keeps the
    setting), so the super client is a process of its own (peers/graph_peer.py)."""
    port = server_port(domain_id)
    server = f'127.0.0.1:{port}'
    crowd = [f'/crowd{i}/crowd' for i in range(CROWD_PROCESSES * CROWD_EACH)]
    for k in range(CROWD_PROCESSES):
        stack.python(
            f'crowd{k}',
            PEERS / 'crowd_peer.py',
            str(k * CROWD_EACH),
            str(CROWD_EACH),
            ROS_DISCOVERY_SERVER=server,
            ROS_SUPER_CLIENT='FALSE',
        )
    scenario = load_scenario(PAPER)
    stack_nodes = ['/virtual_center', '/recorder'] + [
        f'/robot{i}/controller' for i in scenario.robot_ids
    ]
    stack.python(
        'graph',
        PEERS / 'graph_peer.py',
        '120',
        *stack_nodes,
        *crowd,
        ROS_DISCOVERY_SERVER=server,
        ROS_SUPER_CLIENT='TRUE',
    )
    bag = tmp_path / 'bag'
    duration = 2.0
    # The simulator waits for every crowd node and the super client: its gate must see them.
    start_stack(
        stack,
        PAPER,
        scenario,
        lockstep=True,
        duration=duration,
        discovery=f'server:{port}',
        record=True,
        bag=bag,
        wait_for=('/graph_probe', *crowd),
    )
    assert stack.wait('sim', 300) == 0, stack.logs()
    assert 'every participant is up' in stack.log('sim')
    participants = 3 + 1 + 1 + 1 + len(crowd) + 1  # controllers, centre, sim, recorder, graph
    assert participants > 50
    wait_until(lambda: 'graph: ' in stack.log('graph'), 150, 'the super client')
    assert f'graph: all {len(stack_nodes) + len(crowd)} nodes seen' in stack.log('graph')
    stack.signal('recorder', signal.SIGINT)
    assert stack.wait('recorder', 60) == 0, stack.log('recorder')
    info = open_bag(bag)
    reference = simulate_sampled(scenario, t_end=duration)
    steps = round(duration * scenario.control_rate) + 1
    for col, i in enumerate(scenario.robot_ids):
        topic = f'/robot{i}/odom'
        assert info.topics[topic].count == steps, (topic, info.topics[topic].count)
        odom = [deserialize_message(m.data, Odometry) for m in read_messages(info, [topic])]
        poses = np.array([odometry_pose(m)[1:] for m in odom])
        poses[:, 2] = np.unwrap(poses[:, 2])
        assert np.max(np.abs(poses - reference.poses[:, :, col])) < POSE_TOLERANCE, topic
