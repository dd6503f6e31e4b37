"""scripts/replay.sh republishes a bag into a fresh graph: the same bytes, in order, on time.

Timing is checked through what the replayer itself records about its schedule (replay.sh
--schedule: when each message was due by timing.Pacing, and when it went out), never against
the wall clock of the test, so the tests hold on a busy machine; how late a replay runs on a
given machine is what its last line reports ("at most N ms behind schedule").
"""

from __future__ import annotations

import json
import math
import signal
import time
from collections import defaultdict
from pathlib import Path

import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from formation_ctrl.recording.reader import BagMessage, read_messages
from formation_ctrl.recording.types import MessageTypes, stamp_ns
from formation_ctrl.recording.writer import BagWriter
from formation_ctrl.ros.interfaces import stack_topic_table, topic_of

from ..conftest import SCRIPTS
from .conftest import ROBOTS, SCENARIO, start_synthetic, wait_for_file
from .peers.synthetic_messages import step_messages, topics

PERIOD_NS = 5_000_000
#: Longest wait for replayed messages [s]: only a bound for a hang, never a speed requirement.
WAIT = 180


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


def latest_only(topic: str) -> bool:
    """A topic whose publishers keep only their newest sample (LATEST QoS: /clock), so that a
    slow subscriber may miss older ones: a busy machine may drop them, by design."""
    known = topic_of(topic)
    return known is not None and known.qos.depth == 1


def arrived(topic: str, received: list[bytes], recorded: list[bytes]) -> bool:
    """Everything recorded has arrived (of a latest-only topic: the last sample)."""
    if latest_only(topic) and recorded:
        return bool(received) and received[-1] == recorded[-1]
    return len(received) >= len(recorded)


def assert_delivered(topic: str, received: list[bytes], recorded: list[bytes]) -> None:
    """The recorded bytes, in order: all of them, or of a latest-only topic a subsequence
    ending with the last."""
    if not latest_only(topic) or not recorded:
        assert received == recorded, topic
        return
    rest = iter(recorded)
    assert all(any(r == m for m in rest) for r in received), topic
    assert received[-1] == recorded[-1], topic


def schedule_of(path: Path) -> list[dict]:
    """The replayer's record of what it published when (replay.sh --schedule)."""
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_replay_into_a_fresh_graph_delivers_the_recorded_bytes_in_order_on_its_schedule(
    stack, probe, tmp_path
):
    steps = 40  # 680 messages on 17 topics: a busy machine delivers them in time too
    recorded = write_bag(tmp_path / 'bag', steps)
    received = collect_raw(probe, recorded)
    schedule = tmp_path / 'schedule.jsonl'
    stack.start(
        'replay',
        [str(SCRIPTS / 'replay.sh'), str(tmp_path / 'bag'), '--wait-for-subscribers', '1']
        + ['--schedule', str(schedule), '--ack-timeout', str(WAIT)],
    )
    sent = {name: [m.data for m in messages] for name, messages in recorded.items()}
    probe.wait_for(
        lambda: all(arrived(t, [d for _, d in received[t]], sent[t]) for t in sent),
        WAIT,
        f'the replayed messages\n{stack.logs()}',
    )
    assert stack.wait('replay', WAIT) == 0, stack.log('replay')
    for name, data in sent.items():
        assert_delivered(name, [d for _, d in received[name]], data)
    # Timing through the replayer's own account, never the machine's speed: every message in
    # the bag's order, due at its log-time spacing (rate 1, timing.Pacing), none sent early.
    published = [e for e in schedule_of(schedule) if e['kind'] == 'message']
    in_order = list(read_messages(tmp_path / 'bag'))
    assert [(e['topic'], e['log_time']) for e in published] == [
        (m.topic, m.log_time) for m in in_order
    ]
    first = published[0]['log_time']
    for entry in published:
        assert entry['due'] == pytest.approx((entry['log_time'] - first) * 1e-9, abs=1e-9)
        assert entry['at'] >= entry['due'], entry
    assert published[-1]['due'] == pytest.approx((steps - 1) * PERIOD_NS * 1e-9, abs=1e-9)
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
    schedule = tmp_path / 'schedule.jsonl'
    stack.start(
        'replay',
        [
            str(SCRIPTS / 'replay.sh'),
            str(tmp_path / 'bag'),
            *('--topics', *chosen),
            *('--start-offset', str(offset), '--rate', '0', '--clock'),
            *('--wait-for-subscribers', '1', '--schedule', str(schedule)),
            *('--ack-timeout', str(WAIT)),
        ],
    )
    first = int(offset * 1e9)
    expected = {n: [m for m in recorded[n] if m.log_time >= first] for n in chosen}
    probe.wait_for(
        lambda: all(len(received[n]) >= len(expected[n]) for n in chosen),
        WAIT,
        f'the replayed topics\n{stack.logs()}',
    )
    last = (steps - 1) * PERIOD_NS
    probe.wait_for(
        lambda: clock and clock[-1].clock.sec * 10**9 + clock[-1].clock.nanosec == last,
        WAIT,
        f'/clock to reach {last} ns\n{stack.logs()}',
    )
    assert stack.wait('replay', WAIT) == 0, stack.log('replay')
    for name in chosen:
        assert [d for _, d in received[name]] == [m.data for m in expected[name]], name
    assert not received['/robot3/odom']
    # The clock the replayer published (its own record): from the offset to the last message,
    # strictly increasing, and at each message's log time before that message goes out.
    entries = schedule_of(schedule)
    published = [e['log_time'] for e in entries if e['kind'] == 'clock']
    assert published[0] == first and published[-1] == last
    assert all(a < b for a, b in zip(published, published[1:], strict=False))
    clock_so_far = 0
    for entry in entries:
        if entry['kind'] == 'clock':
            clock_so_far = entry['log_time']
        else:
            assert entry['due'] is None and clock_so_far >= entry['log_time'], entry
    # A subscriber of the latched, depth-1 /clock may miss values on a busy machine, never get
    # one that was not published, nor one out of order.
    values = [c.clock.sec * 10**9 + c.clock.nanosec for c in clock]
    rest = iter(published)
    assert all(any(v == p for p in rest) for v in values), values[:5]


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
            *('--ack-timeout', str(WAIT)),
        ],
    )
    assert {t: len(recorded[t]) for t in published} == published
    probe.wait_for(
        lambda: all(arrived(t, [d for _, d in received[t]], recorded[t]) for t in published),
        WAIT,
        f'the replay of the recorded run (received '
        f'{ {t: len(v) for t, v in received.items()} } of {published})\n{stack.logs()}',
    )
    assert stack.wait('replay', WAIT) == 0, stack.log('replay')
    for name in published:
        assert_delivered(name, [d for _, d in received[name]], recorded[name])


def set_parameters(probe, *params: Parameter) -> list:
    request = SetParameters.Request(parameters=[p.to_parameter_msg() for p in params])
    return probe.call(SetParameters, '/replayer/set_parameters', request, timeout=WAIT).results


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
            *('--wait-for-subscribers', '1', '--ack-timeout', str(WAIT)),
        ],
    )
    # At rate 0.01 one pass takes 60 s: the changes below reach a replay that is playing.
    probe.wait_for(lambda: len(received) >= 2, WAIT, f'the replay to play\n{stack.logs()}')
    (refused,) = set_parameters(probe, Parameter('clock_rate', value=50.0))
    assert not refused.successful and 'read-only' in refused.reason
    (not_a_rate,) = set_parameters(probe, Parameter('rate', value=math.nan))
    assert not not_a_rate.successful and 'rate' in not_a_rate.reason  # rclpy's range check
    rate, loop = set_parameters(
        probe, Parameter('rate', value=0.0), Parameter('loop', value=False)
    )
    assert rate.successful and loop.successful
    assert stack.wait('replay', WAIT) == 0, stack.log('replay')
    probe.wait_for(lambda: len(received) >= steps, WAIT, f'the rest of the pass\n{stack.logs()}')
    assert [data for _, data in received] == [m.data for m in recorded]
    assert f'replay: done, {steps} messages' in stack.log('replay')  # no second pass
    assert 'rate 0.01 -> 0' in stack.log('replay')
