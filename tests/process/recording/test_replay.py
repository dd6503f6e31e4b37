"""scripts/replay.sh republishes a bag into a fresh graph: the same bytes, in order, on time."""

from __future__ import annotations

import signal
import time
from collections import defaultdict
from pathlib import Path

from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from formation_ctrl.recording.reader import BagMessage, read_messages
from formation_ctrl.recording.types import MessageTypes, stamp_ns
from formation_ctrl.recording.writer import BagWriter
from formation_ctrl.ros.interfaces import stack_topic_table

from ..conftest import SCRIPTS
from .conftest import ROBOTS, SCENARIO, start_synthetic, wait_for_file
from .peers.synthetic_messages import step_messages, topics

PERIOD_NS = 5_000_000


def wire_bytes(msg: object) -> bytes:
    """The bytes a subscriber in another process receives for ``msg`` (what a recorder stores).

    Fast DDS pads the serialized payload with zeros to a multiple of 4 bytes on the wire;
    serialize_message() in this process does not.
    """
    data = serialize_message(msg)
    return data + bytes(-len(data) % 4)


def write_bag(path: Path, steps: int) -> dict[str, list[BagMessage]]:
    """A bag of ``steps`` synthetic steps written with BagWriter; returns its messages by topic.

    Log times: the header stamp (or the clock value), and t_k for the header-less Twist.
    """
    types = MessageTypes()
    table = stack_topic_table(ROBOTS)
    with BagWriter(path, types) as writer:
        for topic, spec in table.items():
            writer.add_topic(topic, spec.type_name, [spec.qos])
        for k in range(steps):
            for topic, msg in step_messages(ROBOTS, k, PERIOD_NS, perturb_step=steps // 2):
                data = wire_bytes(msg)
                stamped = types.has_stamp(table[topic].type_name)
                writer.write(topic, data, stamp_ns(data) if stamped else k * PERIOD_NS, 0)
    by_topic: dict[str, list[BagMessage]] = defaultdict(list)
    for message in read_messages(path):
        by_topic[message.topic].append(message)
    return by_topic


def collect_raw(probe, names) -> dict[str, list[tuple[float, bytes]]]:
    """Raw subscriptions (reliable, volatile) that note each message's arrival time."""
    received: dict[str, list[tuple[float, bytes]]] = defaultdict(list)
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    for name in names:
        msg_type = topics(ROBOTS)[name]
        probe.node.create_subscription(
            msg_type,
            name,
            lambda data, name=name: received[name].append((time.monotonic(), data)),
            qos,
            raw=True,
        )
    return received


def test_replay_into_a_fresh_graph_delivers_the_recorded_bytes_in_order_with_their_timing(
    stack, probe, tmp_path
):
    steps = 120
    recorded = write_bag(tmp_path / 'bag', steps)
    received = collect_raw(probe, recorded)
    stack.start(
        'replay',
        [str(SCRIPTS / 'replay.sh'), str(tmp_path / 'bag'), '--wait-for-subscribers', '1'],
    )
    total = sum(len(v) for v in recorded.values())
    probe.wait_for(
        lambda: sum(len(v) for v in received.values()) >= total,
        60,
        f'{total} replayed messages\n{stack.logs()}',
    )
    assert stack.wait('replay', 30) == 0, stack.log('replay')
    for name, messages in recorded.items():
        assert [data for _, data in received[name]] == [m.data for m in messages], name
    arrivals = [t for t, _ in received['/robot2/status']]
    span = (steps - 1) * PERIOD_NS * 1e-9  # 0.595 s of log time at rate 1
    assert 0.8 * span <= arrivals[-1] - arrivals[0] <= span + 0.5
    assert 'replay: done' in stack.log('replay')


def test_replay_of_some_topics_from_an_offset_as_fast_as_possible_with_a_clock(
    stack, probe, tmp_path
):
    steps = 100
    recorded = write_bag(tmp_path / 'bag', steps)
    chosen = ['/robot1/odom', '/robot2/status']
    received = collect_raw(probe, [*chosen, '/robot3/odom'])
    clock: list[Clock] = []
    probe.node.create_subscription(Clock, '/clock', clock.append, 100)
    offset = 0.25
    stack.start(
        'replay',
        [
            str(SCRIPTS / 'replay.sh'),
            str(tmp_path / 'bag'),
            *('--topics', *chosen),
            *('--start-offset', str(offset), '--rate', '0', '--clock'),
            *('--wait-for-subscribers', '1'),
        ],
    )
    first = int(offset * 1e9)
    expected = {n: [m for m in recorded[n] if m.log_time >= first] for n in chosen}
    probe.wait_for(
        lambda: all(len(received[n]) >= len(expected[n]) for n in chosen),
        60,
        f'the replayed topics\n{stack.logs()}',
    )
    last = (steps - 1) * PERIOD_NS
    probe.wait_for(
        lambda: clock and clock[-1].clock.sec * 10**9 + clock[-1].clock.nanosec == last,
        30,
        f'/clock to reach {last} ns\n{stack.logs()}',
    )
    assert stack.wait('replay', 30) == 0, stack.log('replay')
    for name in chosen:
        assert [d for _, d in received[name]] == [m.data for m in expected[name]], name
    assert not received['/robot3/odom']
    values = [c.clock.sec * 10**9 + c.clock.nanosec for c in clock]
    assert values == sorted(values)
    assert values[0] == first and values[-1] == last


def test_a_recorded_run_replays_as_the_bytes_the_stack_published(stack, probe, recorder, tmp_path):
    recorder.start('--scenario', str(SCENARIO))
    manifest = tmp_path / 'manifest.json'
    start_synthetic(stack, '--steps', '60', '--rate', '200', '--manifest', str(manifest))
    published = wait_for_file(probe, manifest, 60, stack)['counts']
    recorder.wait_counts(lambda c: all(c.get(t, 0) >= n for t, n in published.items()), 60)
    stack.signal('recorder', signal.SIGINT)
    assert stack.wait('recorder', 30) == 0
    stack.signal('synthetic', signal.SIGINT)
    stack.wait('synthetic', 30)
    recorded: dict[str, list[bytes]] = defaultdict(list)
    for message in read_messages(recorder.bag):
        recorded[message.topic].append(message.data)
    received = collect_raw(probe, list(published))
    stack.start(
        'replay',
        [
            str(SCRIPTS / 'replay.sh'),
            str(recorder.bag),
            '--wait-for-subscribers',
            '1',
            '--rate',
            '4',
        ],
    )
    probe.wait_for(
        lambda: all(len(received[t]) >= n for t, n in published.items()),
        60,
        f'the replay of the recorded run\n{stack.logs()}',
    )
    assert stack.wait('replay', 30) == 0
    for name in published:
        assert [d for _, d in received[name]] == recorded[name], name


def set_parameters(probe, *params: Parameter) -> list:
    request = SetParameters.Request(parameters=[p.to_parameter_msg() for p in params])
    return probe.call(SetParameters, '/replayer/set_parameters', request).results


def test_a_playing_replay_takes_a_new_rate_and_loop_and_refuses_a_read_only_change(
    stack, probe, tmp_path
):
    steps = 120
    recorded = write_bag(tmp_path / 'bag', steps)['/robot1/odom']
    received = collect_raw(probe, ['/robot1/odom'])['/robot1/odom']
    stack.start(
        'replay',
        [
            str(SCRIPTS / 'replay.sh'),
            str(tmp_path / 'bag'),
            *('--topics', '/robot1/odom', '--rate', '0.01', '--loop'),
            *('--wait-for-subscribers', '1'),
        ],
    )
    # At rate 0.01 one pass takes 60 s: the changes below reach a replay that is playing.
    probe.wait_for(lambda: len(received) >= 2, 60, f'the replay to play\n{stack.logs()}')
    (refused,) = set_parameters(probe, Parameter('clock_rate', value=50.0))
    assert not refused.successful and 'read-only' in refused.reason
    rate, loop = set_parameters(
        probe, Parameter('rate', value=0.0), Parameter('loop', value=False)
    )
    assert rate.successful and loop.successful
    assert stack.wait('replay', 30) == 0, stack.log('replay')
    probe.wait_for(lambda: len(received) >= steps, 30, f'the rest of the pass\n{stack.logs()}')
    assert [data for _, data in received] == [m.data for m in recorded]
    assert f'replay: done, {steps} messages' in stack.log('replay')  # no second pass
    assert 'rate 0.01 -> 0' in stack.log('replay')
