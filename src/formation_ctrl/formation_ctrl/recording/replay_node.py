"""Replayer node (/replayer): republishes a recorded bag into a live ROS graph, byte for byte.

Every message is published from its recorded serialized bytes (no deserialization) on a
publisher of the recorded type, in log-time order (messages with equal log times in the order
they were written), with the original spacing of log times divided by ``rate`` (``rate: 0``
publishes as fast as possible; see :class:`formation_ctrl.recording.timing.Pacing`).
``topics`` limits the replay to some topics, ``start_offset`` skips the first seconds of the
bag, ``loop`` starts again at the end. With ``clock`` the node publishes /clock
(rosgraph_msgs/Clock) from the log times: before every message whose log time is later than the
last clock value, and every 1/``clock_rate`` seconds of replay in between; the recorded /clock
topic is then not replayed. ``rate`` and ``loop`` can be changed while the bag plays.

QoS: the first profile the recording says the publishers offered, else the stack's table
(:mod:`formation_ctrl.ros.interfaces`). Start: after every publisher has matched
``wait_for_subscribers`` subscribers, or after ``wait_timeout`` seconds (then with a warning);
the default ``wait_for_subscribers: 0`` starts at once. The replay runs in slices on a
steady-clock timer (each publishes what is due, at most :data:`SLICE` seconds of work), so the
node serves its parameter services and signals while it plays. At the end it waits (at most
``ack_timeout`` s) until reliable subscribers have acknowledged everything, then finishes
with exit code 0. Progress goes to stderr every ``progress_period`` seconds.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, NoReturn

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock as ClockMsg

from formation_ctrl.core.errors import ParameterError
from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.reader import BagInfo, BagMessage, BagTopic, open_bag, read_messages
from formation_ctrl.recording.timing import ClockSchedule, Pacing
from formation_ctrl.ros.convert import import_message_type, time_msg
from formation_ctrl.ros.interfaces import CLOCK, STACK, topic_of
from formation_ctrl.ros.params import Param, load_parameters, on_change
from formation_ctrl.ros.qos import profile
from formation_ctrl.ros.runner import EXIT_OK, StackNode, run

#: Period of the replay timer [s]: a message is published at most this late.
TICK = 0.005
#: Longest work of one timer callback [s]; the executor serves other work in between.
SLICE = 0.05


@dataclass(frozen=True)
class ReplayParams:
    """The node's parameters (see :data:`PARAMETERS`)."""

    bag: str
    rate: float
    loop: bool
    topics: tuple[str, ...]
    start_offset: float
    clock: bool
    clock_rate: float
    wait_for_subscribers: int
    wait_timeout: float
    progress_period: float
    schedule: str
    ack_timeout: float


def _nonempty(value: str) -> str | None:
    return None if value else 'is empty: give the bag (replay.sh BAG, or -p bag:=DIR)'


_LONG = 1e9
PARAMETERS = (
    Param('bag', '', 'bag directory or MCAP file', check=_nonempty),
    Param(
        'rate',
        1.0,
        'replay speed factor; 0 = as fast as possible',
        low=0.0,
        high=1e6,
        read_only=False,
    ),
    Param('loop', False, 'start again at the end', read_only=False),
    Param('topics', [''], 'replay only these topics (empty strings are ignored; none: all)'),
    Param(
        'start_offset', 0.0, 'skip this much of the bag from its start [s]', low=0.0, high=_LONG
    ),
    Param('clock', False, 'publish /clock from the log times'),
    Param(
        'clock_rate', 100.0, '/clock publications per second of replay [Hz]', low=1e-3, high=1e4
    ),
    Param('wait_for_subscribers', 0, 'start once each topic has this many', low=0, high=1000),
    Param(
        'wait_timeout', 10.0, 'start anyway after this long [s]; 0 = never', low=0.0, high=_LONG
    ),
    Param('progress_period', 1.0, 'progress report period [s]; 0 = none', low=0.0, high=_LONG),
    Param(
        'schedule',
        '',
        'write every publication to this JSON-lines file (kind, topic, log time, due and actual '
        'wall time since the pass began); empty: none',
    ),
    Param(
        'ack_timeout',
        5.0,
        'at the end, wait this long at most for reliable subscribers to acknowledge [s]',
        low=0.0,
        high=_LONG,
    ),
)


def _recorded_profile(topic: BagTopic) -> QoSProfile:
    """The first recorded offered profile of a topic, else the stack table's (else STACK)."""
    known = topic_of(topic.name)
    fallback = profile(known.qos if known is not None else STACK)
    if not topic.offered_qos:
        return fallback
    try:
        return profile(topic.offered_qos[0])
    except KeyError:  # a policy rclpy has no name for (recorded by another tool)
        return fallback


class Replayer(StackNode):
    """Replays one bag (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('replayer', **kwargs)
        self.params = load_parameters(self, PARAMETERS, ReplayParams)
        self.info: BagInfo = open_bag(Path(self.params.bag))
        self.selected = self._selected_topics()
        self.publishers_by_topic = {
            name: self.create_publisher(
                import_message_type(self.info.topics[name].type_name),
                name,
                _recorded_profile(self.info.topics[name]),
            )
            for name in self.selected
        }
        self.clock_publisher = (
            self.create_publisher(ClockMsg, CLOCK.name, profile(CLOCK))
            if self.params.clock
            else None
        )
        self.published = 0
        self._created = time.monotonic()
        self._messages: Iterator[BagMessage] = iter(())
        self._next: BagMessage | None = None
        self._pacing = Pacing(self.params.rate, 0.0, 0)
        self._last_log = 0
        self._ticks = ClockSchedule(1.0 / self.params.clock_rate, 0.0)
        self._pass_start = 0.0
        self._passes = 0
        self._behind = 0.0
        self._schedule: IO[str] | None = None
        if self.params.schedule:
            try:
                self._schedule = open(self.params.schedule, 'w')  # noqa: SIM115 (on_finish)
            except OSError as exc:
                raise ParameterError(
                    f'parameter schedule: cannot write a file there: {exc}'
                ) from exc
        self._next_report = float('inf')
        self._passed = 0
        self._ack_deadline = 0.0
        self._phase: Callable[[float], None] = self._wait_phase
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        tick = min(TICK, 1.0 / self.params.clock_rate) if self.params.clock else TICK
        self._timer = self.create_timer(tick, self.tick_callback, clock=steady)
        on_change(self, PARAMETERS, lambda: self.params, self._apply)

    def _selected_topics(self) -> list[str]:
        wanted = [t for t in self.params.topics if t]
        missing = [t for t in wanted if t not in self.info.topics]
        if missing:
            raise BagError(
                f'bag {self.info.path} has no topic {", ".join(missing)}; '
                f'it has {", ".join(sorted(self.info.topics))}'
            )
        names = wanted or sorted(self.info.topics)
        if self.params.clock:
            names = [n for n in names if n != CLOCK.name]
        return names

    def _replay_publishers(self) -> list[Publisher]:
        publishers = list(self.publishers_by_topic.values())
        if self.clock_publisher is not None:
            publishers.append(self.clock_publisher)
        return publishers

    def _apply(self, params: ReplayParams) -> None:
        """A run-time change of ``rate`` or ``loop`` (the others are read-only)."""
        if params.rate != self.params.rate:
            self._pacing = self._pacing.at_rate(params.rate, time.monotonic(), self._last_log)
            self.get_logger().info(f'rate {self.params.rate:g} -> {params.rate:g}')
        self.params = params

    def tick_callback(self) -> None:
        self._phase(time.monotonic())

    # --- phases: wait for subscribers, play (in slices), wait for acknowledgements ---

    def _wait_phase(self, now: float) -> None:
        need = self.params.wait_for_subscribers
        timeout = self.params.wait_timeout
        matched = all(p.get_subscription_count() >= need for p in self._replay_publishers())
        if not matched and (timeout <= 0 or now - self._created < timeout):
            return
        if not matched:
            self.get_logger().warning(
                f'starting after {timeout} s although not every topic has {need} subscribers'
            )
        self._start_pass(now)

    def _start_pass(self, now: float) -> None:
        start_ns = self.info.start_ns + int(round(self.params.start_offset * 1e9))
        self._messages = read_messages(self.info, self.selected, start_ns=start_ns)
        self._next = next(self._messages, None)
        first = self._next.log_time if self._next is not None else start_ns
        self._pacing = Pacing(self.params.rate, now, first)
        self._last_log = first
        self._ticks = ClockSchedule(1.0 / self.params.clock_rate, now)
        self._pass_start = now
        self._passes += 1
        period = self.params.progress_period
        self._next_report = now + period if period > 0 else float('inf')
        self._passed = 0
        self._phase = self._play_phase

    def _play_phase(self, now: float) -> None:
        """Publish every message that is due, for at most SLICE seconds; /clock in between."""
        end = now + SLICE
        while self._next is not None:
            msg = self._next
            due = self._pacing.due(msg.log_time)
            if due > now:
                break
            if self.clock_publisher is not None:
                self._publish_clock(self._ticks.before(msg.log_time), now)
            self.publishers_by_topic[msg.topic].publish(msg.data)
            self._note('message', msg.log_time, due, now, msg.topic)
            self.published += 1
            self._passed += 1
            self._last_log = msg.log_time
            self._next = next(self._messages, None)
            now = time.monotonic()
            if now >= self._next_report:
                self._next_report += self.params.progress_period
                self._report(msg.log_time)
            if now >= end:
                return
        if self._next is not None:
            if self.clock_publisher is not None:
                self._publish_clock(self._ticks.waiting(now, self._pacing.position(now)), now)
            return
        if self.params.loop and self._passed:
            self._start_pass(now)
            return
        self._ack_deadline = now + self.params.ack_timeout
        self._phase = self._ack_phase

    def _ack_phase(self, now: float) -> None:
        acked = all(p.wait_for_all_acked(Duration()) for p in self._replay_publishers())
        if acked or now >= self._ack_deadline:
            if not acked:
                self.get_logger().warning(
                    f'not every reliable subscriber acknowledged the replay within '
                    f'{self.params.ack_timeout:g} s (ack_timeout): it may have missed messages'
                )
            behind = (
                f', at most {self._behind * 1e3:.1f} ms behind schedule' if self._behind else ''
            )
            print(f'replay: done, {self.published} messages{behind}', file=sys.stderr, flush=True)
            self.destroy_timer(self._timer)
            self.finish(EXIT_OK)

    # --- output ---

    def _publish_clock(self, value: int | None, now: float) -> None:
        if value is not None and self.clock_publisher is not None:
            self.clock_publisher.publish(ClockMsg(clock=time_msg(value)))
            self._note('clock', value, None, now, CLOCK.name)

    def _note(self, kind: str, log_ns: int, due: float | None, now: float, topic: str) -> None:
        """Keep what was published when (the schedule file) and how late (the last line)."""
        if due is not None and math.isfinite(due):
            self._behind = max(self._behind, now - due)
        if self._schedule is None:
            return
        entry: dict[str, Any] = {
            'pass': self._passes,
            'kind': kind,
            'topic': topic,
            'log_time': log_ns,
            'at': now - self._pass_start,
        }
        if due is not None:
            entry['due'] = due - self._pass_start if math.isfinite(due) else None
        self._schedule.write(json.dumps(entry) + '\n')

    def on_finish(self) -> None:
        if self._schedule is not None:
            self._schedule.close()
            self._schedule = None

    def destroy_node(self) -> None:
        """Destroy the node; the schedule file is closed even if spinning ended by an error."""
        self.on_finish()
        super().destroy_node()

    def _report(self, log_time: int) -> None:
        done = (log_time - self.info.start_ns) * 1e-9
        total = (self.info.end_ns - self.info.start_ns) * 1e-9
        print(
            f'replay: {done:.2f} s of {total:.2f} s, {self.published} messages',
            file=sys.stderr,
            flush=True,
        )


def _cli_overrides(argv: list[str]) -> list[Parameter]:
    """Parameters from the command line of scripts/replay.sh (see ``--help``)."""
    parser = argparse.ArgumentParser(
        prog='replay.sh',
        description='Republish a recorded bag into the live ROS graph from the serialized '
        'bytes, with the original timing. ROS parameters can also be given with --ros-args '
        '-p name:=value.',
        epilog='See docs/recording.md.',
    )
    parser.add_argument('bag', nargs='?', help='bag directory (or MCAP file)')
    parser.add_argument('--rate', type=float, help='speed factor (default 1; 0 = no waiting)')
    parser.add_argument('--loop', action='store_true', help='start again at the end')
    parser.add_argument('--topics', nargs='+', help='replay only these topics')
    parser.add_argument('--start-offset', type=float, help='skip the first S seconds')
    parser.add_argument(
        '--clock',
        action='store_true',
        help='publish /clock from log times (the recorded one is dropped)',
    )
    parser.add_argument('--clock-rate', type=float, help='/clock rate [Hz] (default 100)')
    parser.add_argument(
        '--wait-for-subscribers',
        type=int,
        metavar='N',
        help='start once every topic has N subscribers (default 0: at once) ...',
    )
    parser.add_argument(
        '--wait-timeout', type=float, metavar='S', help='... or after S s (default 10)'
    )
    parser.add_argument('--quiet', action='store_true', help='no progress reports')
    parser.add_argument(
        '--schedule', metavar='FILE', help='write every publication and its timing to FILE'
    )
    parser.add_argument(
        '--ack-timeout',
        type=float,
        metavar='S',
        help='at the end, wait at most S s for subscribers to acknowledge (default 5)',
    )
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
        'schedule': args.schedule,
        'ack_timeout': args.ack_timeout,
    }
    rows = {p.name: p for p in PARAMETERS}
    for name, value in values.items():
        if value is None:
            continue
        try:
            rows[name].validate(value)
        except ParameterError as err:
            parser.error(f'--{name.replace("_", "-")} {value!r}: {err}')
    overrides = [Parameter(k, value=v) for k, v in values.items() if v is not None]
    if args.topics:
        overrides.append(Parameter('topics', Parameter.Type.STRING_ARRAY, list(args.topics)))
    return overrides


def main(args: list[str] | None = None) -> NoReturn:
    argv = list(sys.argv if args is None else args)
    overrides = _cli_overrides(remove_ros_args(argv)[1:])
    sys.exit(run([lambda: Replayer(parameter_overrides=overrides)], prog='replay', args=argv))


if __name__ == '__main__':
    main()
