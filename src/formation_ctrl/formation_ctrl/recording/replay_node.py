"""Replayer node: republishes a recorded bag into a live ROS graph, byte for byte.

Every message is published from its recorded serialized bytes (no deserialization) on a
publisher of the recorded type, in log-time order (messages with equal log times in the order
they were written), with the original spacing of log times divided by ``rate`` (``rate: 0``
publishes as fast as possible). ``topics`` limits the replay to some topics, ``start_offset``
skips the first seconds of the bag, ``loop`` starts again at the end. With ``clock`` the node
publishes /clock (rosgraph_msgs/Clock) from the log times: before every message whose log time
is later than the last clock value, and every 1/``clock_rate`` seconds of replay in between;
the recorded /clock topic is then not replayed.

QoS: what the recording says the publishers offered (the stack's STACK_QOS, /clock CLOCK_QOS)
or STACK_QOS if the bag does not say. Start: after every publisher has matched
``wait_for_subscribers`` subscribers, or after ``wait_timeout`` seconds (then with a warning);
the default ``wait_for_subscribers: 0`` starts at once. At the end the node waits (at most 5 s)
until reliable subscribers have acknowledged everything, then exits with status 0. Progress goes
to stderr every ``progress_period`` seconds.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock as ClockMsg

from formation_ctrl.core.errors import FormationError
from formation_ctrl.recording import bag_io
from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.recorder_node import import_message_type
from formation_ctrl.ros.qos import CLOCK_QOS, STACK_QOS

#: Longest sleep between checks for a stop request [s].
_SLICE = 0.05


def _qos(topic: bag_io.BagTopic) -> QoSProfile:
    """The first recorded offered profile of a topic, else the stack's profile."""
    if not topic.offered_qos:
        return CLOCK_QOS if topic.name == '/clock' else STACK_QOS
    spec = topic.offered_qos[0]
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if spec.history == 'keep_all' else HistoryPolicy.KEEP_LAST,
        depth=max(1, spec.depth),
        reliability=(
            ReliabilityPolicy.BEST_EFFORT
            if spec.reliability == 'best_effort'
            else ReliabilityPolicy.RELIABLE
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL
            if spec.durability == 'transient_local'
            else DurabilityPolicy.VOLATILE
        ),
    )


def _clock_message(ns: int) -> ClockMsg:
    msg = ClockMsg()
    msg.clock.sec = ns // 1_000_000_000
    msg.clock.nanosec = ns % 1_000_000_000
    return msg


class Replayer(Node):
    """Replays one bag (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('replayer', **kwargs)
        p = self.declare_parameter
        p('bag', '', _describe('bag directory or MCAP file'))
        p('rate', 1.0, _describe('replay speed factor; 0 = as fast as possible'))
        p('loop', False, _describe('start again at the end'))
        p('topics', Parameter.Type.STRING_ARRAY, _describe('replay only these topics'))
        p('start_offset', 0.0, _describe('skip this much of the bag from its start [s]'))
        p('clock', False, _describe('publish /clock from the log times'))
        p('clock_rate', 100.0, _describe('/clock publications per second of replay [Hz]'))
        p('wait_for_subscribers', 0, _describe('start once each topic has this many'))
        p('wait_timeout', 10.0, _describe('start anyway after this long [s]; 0 = never'))
        p('progress_period', 1.0, _describe('progress report period [s]; 0 = none'))

        self.info = bag_io.open_bag(Path(self._value('bag')))
        self.rate = float(self._value('rate'))
        if self.rate < 0:
            raise BagError(f'rate must be >= 0, not {self.rate}')
        self.clock = bool(self._value('clock'))
        self.selected = self._selected_topics()
        self.publishers_by_topic = {
            name: self.create_publisher(
                import_message_type(self.info.topics[name].type_name),
                name,
                _qos(self.info.topics[name]),
            )
            for name in self.selected
        }
        self.clock_publisher = (
            self.create_publisher(ClockMsg, '/clock', CLOCK_QOS) if self.clock else None
        )
        self.published = 0
        self.started_at = time.monotonic()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.start_timer = self.create_timer(0.02, self.start_callback, clock=steady)

    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _selected_topics(self) -> list[str]:
        try:
            wanted = [str(t) for t in self._value('topics')]
        except ParameterUninitializedException:
            wanted = []
        missing = [t for t in wanted if t not in self.info.topics]
        if missing:
            raise BagError(
                f'bag {self.info.path} has no topic {", ".join(missing)}; '
                f'it has {", ".join(sorted(self.info.topics))}'
            )
        names = wanted or sorted(self.info.topics)
        if self.clock:
            names = [n for n in names if n != '/clock']
        return names

    def start_callback(self) -> None:
        """Wait for subscribers (or the timeout), then replay; exit when done."""
        need = int(self._value('wait_for_subscribers'))
        timeout = float(self._value('wait_timeout'))
        waited = time.monotonic() - self.started_at
        publishers = list(self.publishers_by_topic.values())
        if self.clock_publisher is not None:
            publishers.append(self.clock_publisher)
        matched = all(p.get_subscription_count() >= need for p in publishers)
        if not matched and (timeout <= 0 or waited < timeout):
            return
        if not matched:
            self.get_logger().warning(
                f'starting after {timeout} s although not every topic has {need} subscribers'
            )
        self.destroy_timer(self.start_timer)
        self.play()
        deadline = time.monotonic() + 5.0
        for publisher in publishers:
            left = max(0.0, deadline - time.monotonic())
            publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
        print(f'replay: done, {self.published} messages', file=sys.stderr, flush=True)
        raise SystemExit(0)

    def play(self) -> None:
        """Publish the bag (once, or again and again with ``loop``) until done or shut down."""
        offset_ns = int(round(float(self._value('start_offset')) * 1e9))
        start_ns = self.info.start_ns + offset_ns
        while self.context.ok():
            self._play_once(start_ns)
            if not self._value('loop'):
                return

    def _play_once(self, start_ns: int) -> None:
        wall0 = time.monotonic()
        period = float(self._value('progress_period'))
        next_report = wall0 + period if period > 0 else float('inf')
        clock_step = 1.0 / float(self._value('clock_rate'))
        last_clock: int | None = None
        log0: int | None = None
        for msg in bag_io.read_messages(self.info, self.selected, start_ns=start_ns):
            if log0 is None:
                log0 = msg.log_time
            if self.rate > 0:
                due = wall0 + (msg.log_time - log0) * 1e-9 / self.rate
                while True:
                    now = time.monotonic()
                    if not self.context.ok():
                        return
                    if now >= due:
                        break
                    if self.clock_publisher is not None:
                        replay_ns = log0 + int((now - wall0) * self.rate * 1e9)
                        if last_clock is None or replay_ns > last_clock:
                            self.clock_publisher.publish(_clock_message(replay_ns))
                            last_clock = replay_ns
                        time.sleep(min(_SLICE, clock_step, due - now))
                    else:
                        time.sleep(min(_SLICE, due - now))
            elif not self.context.ok():
                return
            if self.clock_publisher is not None and (
                last_clock is None or msg.log_time > last_clock
            ):
                self.clock_publisher.publish(_clock_message(msg.log_time))
                last_clock = msg.log_time
            self.publishers_by_topic[msg.topic].publish(msg.data)
            self.published += 1
            if time.monotonic() >= next_report:
                next_report += period
                self._report(msg.log_time)

    def _report(self, log_time: int) -> None:
        done = (log_time - self.info.start_ns) * 1e-9
        total = (self.info.end_ns - self.info.start_ns) * 1e-9
        print(
            f'replay: {done:.2f} s of {total:.2f} s, {self.published} messages',
            file=sys.stderr,
            flush=True,
        )


def _describe(text: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=text)


def _cli_overrides(argv: list[str]) -> list[Parameter]:
    """Parameters from the command line of scripts/replay.sh (see ``--help``)."""
    parser = argparse.ArgumentParser(
        prog='replay.sh',
        description='Republish a recorded bag with its original timing (serialized bytes).',
    )
    parser.add_argument('bag', nargs='?', help='bag directory (or MCAP file)')
    parser.add_argument('--rate', type=float, help='speed factor (default 1; 0 = no waiting)')
    parser.add_argument('--loop', action='store_true', help='replay again and again')
    parser.add_argument('--topics', nargs='+', help='replay only these topics')
    parser.add_argument('--start-offset', type=float, help='skip the first S seconds')
    parser.add_argument('--clock', action='store_true', help='publish /clock from log times')
    parser.add_argument('--clock-rate', type=float, help='/clock rate [Hz] (default 100)')
    parser.add_argument(
        '--wait-for-subscribers',
        type=int,
        metavar='N',
        help='start once every topic has N subscribers (default 0: at once)',
    )
    parser.add_argument(
        '--wait-timeout', type=float, metavar='S', help='start anyway after S s (default 10)'
    )
    parser.add_argument('--quiet', action='store_true', help='no progress reports')
    args = parser.parse_args(argv)
    values: dict[str, Any] = {
        'bag': args.bag,
        'rate': args.rate,
        'loop': True if args.loop else None,
        'start_offset': args.start_offset,
        'clock': True if args.clock else None,
        'clock_rate': args.clock_rate,
        'wait_for_subscribers': args.wait_for_subscribers,
        'wait_timeout': args.wait_timeout,
        'progress_period': 0.0 if args.quiet else None,
    }
    overrides = [Parameter(k, value=v) for k, v in values.items() if v is not None]
    if args.topics:
        overrides.append(Parameter('topics', Parameter.Type.STRING_ARRAY, list(args.topics)))
    return overrides


def main(args: list[str] | None = None) -> None:
    argv = list(sys.argv if args is None else args)
    overrides = _cli_overrides(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    try:
        node = Replayer(parameter_overrides=overrides)
    except FormationError as exc:
        print(f'replay: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)
    # Shut our own executor down before destroy_node (see controller_node.main).
    executor = SingleThreadedExecutor()
    try:
        rclpy.spin(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
