"""The node runner's executors: every kind of entity served, changes picked up, clean stops.

In-process tests run one executor of each kind (``lean``, ``single``, ``events``: see
formation_ctrl.ros.runner.EXECUTORS) on a Context of their own on the test's domain; the
two-process tests run tests/process/peers/executor_peer.py through the runner with
FORMATION_EXECUTOR set. Everything waits on conditions with generous time limits: nothing
here measures speed.
"""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from functools import partial
from typing import Any

import pytest
import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.guard_condition import GuardCondition
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rclpy.waitable import NumberOfEntities, Waitable
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from formation_ctrl.ros.executors import LeanExecutor
from formation_ctrl.ros.runner import EXECUTORS, make_executor

from .conftest import PEERS, ROOT, Probe, Stack
from .peers.executor_peer import BURST

KINDS = list(EXECUTORS)
#: Longest wait for anything that should happen [s] (a busy machine is slow, never this slow).
LIMIT = 30.0
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
STEADY = Clock(clock_type=ClockType.STEADY_TIME)


class Rig:
    """One executor of one kind on a private context, with the nodes it spins."""

    def __init__(self, kind: str, domain_id: int) -> None:
        self.kind = kind
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.executor: Executor = make_executor(kind, self.context)
        self.nodes: list[Node] = []

    def node(self, name: str, **kwargs: Any) -> Node:
        node = Node(name, context=self.context, **kwargs)
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, predicate: Callable[[], object], what: str) -> None:
        """spin_once until ``predicate()`` holds; fail naming ``what`` after LIMIT seconds."""
        end = time.monotonic() + LIMIT
        while not predicate():
            if time.monotonic() > end:
                raise AssertionError(f'{self.kind}: timed out waiting for {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        for node in self.nodes:
            node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def rig(
    request: pytest.FixtureRequest, domain_id: int, monkeypatch: pytest.MonkeyPatch
) -> Iterator[Rig]:
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    r = Rig(request.param, domain_id)
    yield r
    r.close()


every_executor = pytest.mark.parametrize('rig', KINDS, indirect=True)


def all_but_events(reason: str) -> pytest.MarkDecorator:
    """Every executor but the events executor, which fails this test for ``reason``.

    These cases are not run as expected failures: an EventsExecutor left with a callback it
    never completed aborts the whole interpreter when it is destroyed (rclpy 7.1.6, C++
    "Destroying callback manager with callbacks remaining"), which took a CI run down with it.
    """
    del reason  # documentation: the rclpy 7.1.6 defect, in the decorator where it applies
    return pytest.mark.parametrize('rig', [k for k in KINDS if k != 'events'], indirect=True)


def ticker(node: Node, topic: str, period: float = 0.01) -> Any:
    """A steady timer publishing String messages numbered from 0 on ``topic``."""
    publisher = node.create_publisher(String, topic, QOS)
    count = iter(range(10**9))
    node.create_timer(
        period, lambda: publisher.publish(String(data=str(next(count)))), clock=STEADY
    )
    return publisher


# --- subscriptions, timers, services, events, tasks ----------------------------------------


@every_executor
@pytest.mark.parametrize('raw', [False, True], ids=['typed', 'raw'])
def test_a_published_message_reaches_the_subscription(rig: Rig, raw: bool) -> None:
    node = rig.node('pubsub')
    got: list[Any] = []
    node.create_subscription(String, 'chatter', got.append, QOS, raw=raw)
    publisher = node.create_publisher(String, 'chatter', QOS)
    rig.spin_until(lambda: publisher.get_subscription_count() == 1, 'the match')
    publisher.publish(String(data='hello'))
    rig.spin_until(lambda: got, 'the message')
    if raw:
        assert isinstance(got[0], bytes) and b'hello' in got[0]
    else:
        assert got[0].data == 'hello'


@all_but_events('rclpy 7.1.6 EventsExecutor: SystemError calling a message+info callback')
def test_a_message_and_info_callback_gets_the_info(rig: Rig) -> None:
    node = rig.node('info')
    got: list[tuple[Any, Any]] = []

    def with_info(msg: String, info: Any) -> None:
        got.append((msg, info))

    callback: Any = with_info  # rclpy's annotation names only the message-only kind
    node.create_subscription(String, 'chatter', callback, QOS)
    ticker(node, 'chatter')
    rig.spin_until(lambda: len(got) >= 2, 'two messages')
    (first, info), (second, _) = got[:2]
    assert (first.data, second.data) == ('0', '1')
    assert info['source_timestamp'] > 0 and info['publication_sequence_number'] > 0


@every_executor
def test_a_steady_timer_fires_until_it_is_cancelled(rig: Rig) -> None:
    node = rig.node('timer')
    fired: list[int] = []
    timer = node.create_timer(0.01, lambda: fired.append(len(fired)), clock=STEADY)
    rig.spin_until(lambda: len(fired) >= 3, 'three firings')
    timer.cancel()
    after_cancel = len(fired)
    marker = rig.node('marker')
    ticks: list[Any] = []
    marker.create_subscription(String, 'tick', ticks.append, QOS)
    ticker(marker, 'tick')
    rig.spin_until(lambda: len(ticks) >= 10, 'ten ticks of another timer')  # 10 periods on
    assert len(fired) == after_cancel


@every_executor
def test_a_ros_time_timer_follows_the_clock_topic(rig: Rig) -> None:
    node = rig.node('sim_timer', parameter_overrides=[Parameter('use_sim_time', value=True)])
    fired: list[int] = []
    node.create_timer(0.1, lambda: fired.append(node.get_clock().now().nanoseconds))
    clock = rig.node('clock').create_publisher(ClockMsg, '/clock', QOS)
    rig.spin_until(lambda: clock.get_subscription_count() == 1, 'the /clock match')

    def at(ns: int) -> Callable[[], bool]:
        return lambda: node.get_clock().now().nanoseconds == ns

    def fired_by(ns: int) -> Callable[[], bool]:
        return lambda: len(fired) >= ns // 100_000_000

    for ns in range(50_000_000, 350_000_000, 50_000_000):  # sim time one 50 ms step at a time
        msg = ClockMsg()
        msg.clock.nanosec = ns
        clock.publish(msg)
        rig.spin_until(at(ns), f'sim time {ns} ns')
        rig.spin_until(fired_by(ns), f'the firings due by {ns} ns')
    assert fired == [100_000_000, 200_000_000, 300_000_000]


@every_executor
def test_a_service_call_from_another_node_of_the_executor_is_answered(rig: Rig) -> None:
    server = rig.node('server')

    def flip(request: Any, response: Any) -> Any:
        response.success = not request.data
        return response

    server.create_service(SetBool, 'flip', flip)
    client = rig.node('client').create_client(SetBool, 'flip')
    rig.spin_until(client.service_is_ready, 'the service')
    future = client.call_async(SetBool.Request(data=False))
    rig.spin_until(future.done, 'the reply')
    assert future.result().success is True


@every_executor
def test_an_incompatible_qos_event_reaches_its_callback(rig: Rig) -> None:
    node = rig.node('events')
    events: list[Any] = []
    node.create_subscription(
        String,
        'mismatch',
        lambda m: None,
        QOS,
        event_callbacks=SubscriptionEventCallbacks(incompatible_qos=events.append),
    )
    node.create_publisher(
        String, 'mismatch', QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    )
    rig.spin_until(lambda: events, 'the incompatible-QoS event')
    assert events[0].total_count >= 1


@every_executor
def test_an_event_wakes_an_executor_waiting_with_a_long_timeout(rig: Rig) -> None:
    node = rig.node('idle_events')
    events: list[Any] = []
    callbacks = SubscriptionEventCallbacks(incompatible_qos=events.append)
    node.create_subscription(
        String, 'late_mismatch', lambda m: None, QOS, event_callbacks=callbacks
    )
    for _ in range(3):  # the wait set is built and the executor is idle
        rig.executor.spin_once(timeout_sec=0.05)
    node.create_publisher(
        String, 'late_mismatch', QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
    )
    deadline = time.monotonic() + LIMIT
    while not events and time.monotonic() < deadline:
        rig.executor.spin_once(timeout_sec=LIMIT / 3)
    assert events, 'the event did not end a long wait'


class TriggeredWaitable(Waitable):
    """A minimal custom Waitable: one guard condition; execute() records the data taken."""

    def __init__(self, node: Node) -> None:
        super().__init__(node.default_callback_group)
        self.guard = GuardCondition(None, None, context=node.context)
        self.index: int | None = None
        self.ready = False
        self.executed: list[str] = []

    def get_num_entities(self) -> NumberOfEntities:
        return NumberOfEntities(num_gcs=1)

    def add_to_wait_set(self, wait_set: Any) -> None:
        self.index = wait_set.add_guard_condition(self.guard.handle)

    def is_ready(self, wait_set: Any) -> bool:
        self.ready = self.index is not None and wait_set.is_ready('guard_condition', self.index)
        return self.ready

    def take_data(self) -> str | None:
        return 'taken' if self.ready else None

    async def execute(self, taken_data: str | None) -> None:
        if taken_data is not None:
            self.executed.append(taken_data)


@all_but_events('rclpy 7.1.6 EventsExecutor: a waitable with a guard condition is refused')
def test_a_custom_waitable_is_served(rig: Rig) -> None:
    node = rig.node('waitable')
    waitable = TriggeredWaitable(node)
    node.add_waitable(waitable)
    rig.executor.spin_once(timeout_sec=0.05)  # the waitable is in the wait set now
    waitable.guard.trigger()
    rig.spin_until(lambda: waitable.executed, 'the waitable to execute')
    assert waitable.executed == ['taken']


@every_executor
def test_a_task_and_a_coroutine_task_complete(rig: Rig) -> None:
    node = rig.node('tasks')
    gate = Future()
    node.create_timer(0.01, lambda: gate.done() or gate.set_result(41), clock=STEADY)

    async def waiter() -> int:
        return await gate + 1

    plain = rig.executor.create_task(lambda: 7)
    awaiting = rig.executor.create_task(waiter)
    rig.spin_until(lambda: plain.done() and awaiting.done(), 'both tasks')
    assert (plain.result(), awaiting.result()) == (7, 42)


@pytest.mark.parametrize('rig', ['lean', 'single'], indirect=True)
def test_done_callbacks_of_an_executor_future_run_in_the_executor(rig: Rig) -> None:
    node = rig.node('futures')
    future = Future(executor=rig.executor)
    seen: list[int] = []
    future.add_done_callback(lambda f: seen.append(f.result()))
    node.create_timer(0.01, lambda: future.done() or future.set_result(5), clock=STEADY)
    rig.spin_until(lambda: seen, 'the done callback')
    assert seen == [5]


@all_but_events('rclpy 7.1.6 EventsExecutor: a coroutine callback is never awaited')
def test_a_coroutine_subscription_callback_is_driven_to_its_end(rig: Rig) -> None:
    node = rig.node('coroutines')
    release = Future()
    ended: list[str] = []

    async def callback(msg: String) -> None:
        await release
        ended.append(msg.data)

    coroutine_callback: Any = callback
    node.create_subscription(String, 'chatter', coroutine_callback, QoSProfile(depth=1))
    ticker(node, 'chatter', period=0.05)
    node.create_timer(
        0.2,
        lambda: release.done() or release.set_result(None),
        clock=STEADY,
        callback_group=MutuallyExclusiveCallbackGroup(),  # rclpy holds back the callback's group
    )
    rig.spin_until(lambda: ended, 'a coroutine callback to end')


@pytest.mark.parametrize('rig', ['lean', 'single'], indirect=True)
def test_a_user_guard_condition_runs_its_callback(rig: Rig) -> None:
    node = rig.node('guards')
    called: list[bool] = []
    guard = node.create_guard_condition(lambda: called.append(True))
    guard.trigger()
    rig.spin_until(lambda: called, 'the guard condition callback')


@pytest.mark.parametrize('rig', ['events'], indirect=True)
def test_the_events_executor_refuses_guard_conditions(rig: Rig) -> None:
    node = rig.node('guards')
    node.create_guard_condition(lambda: None)
    with pytest.raises(RuntimeError, match='Guard conditions not supported'):
        for _ in range(20):
            rig.executor.spin_once(timeout_sec=0.05)


# --- entities changing while spinning, shutdown ---------------------------------------------


@every_executor
def test_entities_created_by_a_callback_are_picked_up(rig: Rig) -> None:
    """The start-up gate pattern: a polling timer cancels itself and creates the run's entities."""
    node = rig.node('gate')
    late: list[Any] = []
    gate_calls: list[int] = []

    def gate_callback() -> None:
        gate_calls.append(1)
        gate.cancel()
        node.create_subscription(String, 'late', late.append, QOS)
        ticker(node, 'late')

    gate = node.create_timer(0.02, gate_callback, clock=STEADY)
    rig.spin_until(lambda: len(late) >= 3, 'messages on the subscription made by the gate')
    assert len(gate_calls) == 1


@all_but_events(
    'rclpy 7.1.6 EventsExecutor: a message queued for a destroyed subscription is delivered'
)
def test_entities_destroyed_by_a_callback_are_skipped_and_let_go(rig: Rig) -> None:
    node = rig.node('destroyer')
    kept: list[Any] = []
    doomed: list[Any] = []
    at_destruction: list[int] = []
    timer_calls: list[int] = []

    def keeper(msg: String) -> None:
        kept.append(msg)
        if len(kept) == 3:
            at_destruction.append(len(doomed))
            node.destroy_subscription(victim)

    def self_destroying() -> None:
        timer_calls.append(1)
        node.destroy_timer(timer)

    node.create_subscription(String, 'dup', keeper, QOS)
    victim = node.create_subscription(String, 'dup', doomed.append, QOS)
    timer = node.create_timer(0.01, self_destroying, clock=STEADY)
    publisher = ticker(node, 'dup')
    rig.spin_until(lambda: len(kept) >= 10, 'messages after the destruction')
    rig.spin_until(lambda: publisher.get_subscription_count() == 1, 'the victim to leave')
    assert len(doomed) == at_destruction[0]
    assert timer_calls == [1]


@every_executor
def test_a_context_shut_down_by_a_callback_ends_the_spin(rig: Rig) -> None:
    node = rig.node('quitter')
    node.create_timer(0.02, rig.context.shutdown, clock=STEADY)
    start = time.monotonic()
    with contextlib.suppress(ExternalShutdownException):
        rig.executor.spin_until_future_complete(Future(), timeout_sec=LIMIT)
    assert not rig.context.ok()
    assert time.monotonic() - start < LIMIT  # it ended for the shutdown, not the timeout


@pytest.mark.parametrize('rig', ['lean', 'single'], indirect=True)
def test_an_executor_shut_down_by_a_callback_ends_the_spin(rig: Rig) -> None:
    node = rig.node('quitter')
    node.create_timer(0.02, lambda: rig.executor.shutdown(timeout_sec=0.0), clock=STEADY)
    start = time.monotonic()
    rig.executor.spin_until_future_complete(Future(), timeout_sec=LIMIT)
    assert time.monotonic() - start < LIMIT
    rig.executor.spin_once(timeout_sec=LIMIT)  # returns at once: the executor is shut down
    assert time.monotonic() - start < LIMIT


@pytest.mark.parametrize('rig', ['lean'], indirect=True)
def test_the_lean_executor_keeps_its_wait_set_until_the_entities_change(rig: Rig) -> None:
    assert isinstance(rig.executor, LeanExecutor)
    node = rig.node('stable')
    got: list[Any] = []
    node.create_subscription(String, 'chatter', got.append, QOS)
    ticker(node, 'chatter')
    rig.spin_until(lambda: got, 'a first message')
    wait_set = rig.executor._ws
    rig.spin_until(lambda: len(got) >= 10, 'ten messages')
    assert rig.executor._ws is wait_set
    node.create_subscription(String, 'other', lambda m: None, QOS)
    rig.executor.spin_once(timeout_sec=0.05)
    assert rig.executor._ws is not wait_set and rig.executor._ws is not None


@pytest.mark.parametrize('rig', ['lean'], indirect=True)
def test_the_lean_executor_refuses_to_spin_from_its_own_callback(rig: Rig) -> None:
    node = rig.node('nested')
    node.create_timer(0.01, lambda: rig.executor.spin_once(timeout_sec=0.0), clock=STEADY)
    with pytest.raises(RuntimeError, match='from one of its own callbacks'):
        rig.spin_until(lambda: False, 'the refusal')


# --- other processes: services, signals, exit codes, a flooded subscription -------------------


def start_server(stack: Stack, kind: str, *ros_args: str) -> None:
    stack.python(
        'server',
        PEERS / 'executor_peer.py',
        'serve',
        '--ros-args',
        *ros_args,
        FORMATION_EXECUTOR=kind,
    )


def count(probe: Probe) -> int:
    # Counting changes nothing: resent until answered (a first reply can be lost, see warm_up).
    reply = probe.warm_up(Trigger, '/executor_peer/count', Trigger.Request(), timeout=LIMIT)
    return int(reply.message)


@pytest.mark.parametrize('kind', KINDS)
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_signal_stops_a_runner_process_cleanly(
    stack: Stack, probe: Probe, kind: str, signum: int
) -> None:
    start_server(stack, kind)
    assert count(probe) == 0  # a service call from a second process is answered
    stack.signal('server', signum)
    assert stack.wait('server', timeout=LIMIT) == 0, stack.logs()
    assert 'executor_peer: on_finish ran' in stack.log('server')


@pytest.mark.parametrize('kind', KINDS)
def test_a_node_finishing_itself_sets_the_exit_code(stack: Stack, probe: Probe, kind: str) -> None:
    start_server(stack, kind, '-p', 'exit_code:=3')
    # A first call proves the service's reply path matched: the reply to a call made right
    # after discovery can be lost (the server's response writer has not matched the client's
    # reader yet), and this reply is the last thing the server sends.
    assert count(probe) == 0
    reply = probe.call(Trigger, '/executor_peer/finish', Trigger.Request(), timeout=LIMIT)
    assert reply.success
    assert stack.wait('server', timeout=LIMIT) == 3, stack.logs()
    assert 'executor_peer: on_finish ran' in stack.log('server')


@pytest.mark.parametrize('kind', KINDS)
def test_parameter_services_answer_while_a_subscription_is_flooded(
    stack: Stack, probe: Probe, kind: str
) -> None:
    start_server(stack, kind, '-p', 'exit_code:=4')
    stack.python('flooder', PEERS / 'executor_peer.py', 'flood', FORMATION_EXECUTOR=kind)
    probe.wait_for(lambda: count(probe) > 0, LIMIT, 'the flood to arrive')
    before = count(probe)
    request = GetParameters.Request(names=['exit_code'])
    reply = probe.call(GetParameters, '/executor_peer/get_parameters', request, timeout=LIMIT)
    assert [v.integer_value for v in reply.values] == [4]
    probe.wait_for(lambda: count(probe) > before, LIMIT, 'the flood to go on')
    assert stack.procs['flooder'].poll() is None, stack.logs()


def test_a_finished_process_waits_until_a_stalled_subscriber_has_every_message(
    stack: Stack, probe: Probe
) -> None:
    """The burster publishes more than the stopped subscriber's buffers hold and finishes at
    once; the subscriber resumes after that: it still gets all of them (the runner waits for
    the acknowledgements before the publisher goes away). The subscriber is stopped once the
    graph is complete (a participant stopped during discovery stalls everyone's discovery),
    within the burster's GO_DELAY of its go (later, part of the burst arrives first: the test
    then shows less, never fails wrongly)."""
    start_server(stack, 'lean')
    stack.python('burster', PEERS / 'executor_peer.py', 'burst')
    probe.wait_for(lambda: 'burster: matched' in stack.log('burster'), LIMIT, 'the match')
    assert count(probe) == 0  # the server is up
    probe.warm_up(Trigger, '/burster/go', Trigger.Request(), timeout=LIMIT)
    stack.signal('server', signal.SIGSTOP)
    try:
        probe.wait_for(lambda: 'burster: sent' in stack.log('burster'), LIMIT, 'the burst')
    finally:
        stack.signal('server', signal.SIGCONT)
    assert stack.wait('burster', timeout=LIMIT) == 0, stack.logs()
    assert 'XMLPARSER' not in stack.logs()  # Fast DDS took config/dds/fastdds.xml
    bursts = partial(probe.warm_up, Trigger, '/executor_peer/bursts', Trigger.Request())
    probe.wait_for(lambda: int(bursts().message) >= BURST, LIMIT, f'{BURST} messages')
    assert int(bursts().message) == BURST


def test_an_unknown_executor_is_bad_input(stack: Stack) -> None:
    start_server(stack, 'turbo')
    assert stack.wait('server', timeout=LIMIT) == 2
    assert 'FORMATION_EXECUTOR' in stack.log('server')


def test_the_bare_chain_floor_runs_on_every_executor(stack: Stack) -> None:
    """benchmarks/bare_chain.py, tiny: one JSON line per executor, and a Markdown table."""
    out = subprocess.run(
        [sys.executable, str(ROOT / 'benchmarks' / 'bare_chain.py'), '--robots', '2',
         '--steps', '20', '--warmup', '5', '--executor', 'all', '--markdown'],
        env=stack.env, capture_output=True, text=True, timeout=300, check=True,
    ).stdout.splitlines()  # fmt: skip
    rows = [json.loads(line) for line in out if line.startswith('{')]
    assert [r['executor'] for r in rows] == KINDS
    assert all(r['steps'] == 20 and r['steps_per_s'] > 0 for r in rows)
    assert {*rows[0]['cpu_ms_per_step_by_process']} == {'sim', 'controller1', 'controller2'}
    assert sum(line.startswith('| ') for line in out) == 1 + len(KINDS)
