"""With ``--discovery server`` the Fast DDS Discovery Server replaces LOCALHOST discovery (which
probes about 32 participant ports per host): with 50+ participants on the host, the simulator's
start-up gate sees every node it waits for, the recorder records every step, and a super-client
probe sees the whole graph.

Run by tests/process/test_scale.py in a pytest process of its own (collected only there, see
tests/process/conftest.py): the super-client probe's ROS_DISCOVERY_SERVER setting stays with
the process and would break the LOCALHOST discovery of every later test.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator

import pytest

from formation_ctrl.recording.reader import open_bag, read_messages

from ..conftest import PEERS, Probe
from ..stack_helpers import run_paper


def server_port(domain_id: int) -> int:
    """A Discovery Server port for this test's domain (11811 + domain id: test domains are
    50..99, so the port is below every DDS port of those domains and unique per domain)."""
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
