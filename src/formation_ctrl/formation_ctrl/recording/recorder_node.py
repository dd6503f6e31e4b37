"""Recorder node: writes the topics of a run, exactly as received, to a rosbag2 bag.

Subscribes without deserializing (``raw=True``) to the topics of the ``topics`` parameter and,
with ``scenario``, to every topic of the stack for the scenario's robots (/clock,
/virtual_center, /perturbations, /robot{i}/{odom,cmd_vel,step_cmd,tracking_error,status}); with
``all_topics`` it also picks up topics that appear in the graph later. Each message goes to
``bags/<scenario>-<YYYYmmdd-HHMMSS>/`` (or ``output``) through
:class:`formation_ctrl.recording.bag_io.BagWriter`, which is flushed every ``flush_period``
seconds, so a SIGKILL loses at most that much (scripts/bag_repair.sh then rebuilds the index; see
docs/recording.md).

Once every requested topic has its subscription, the node publishes the bag path on
``/recorder/ready`` (std_msgs/String, transient local): scripts wait for it before they start a
run. ``/recorder/counts`` (std_msgs/String, JSON, transient local) reports the messages written
per topic every ``report_period`` seconds; the same report is printed and written to
``counts.json`` in the bag when the recorder stops.

log time of a message, with ``log_time: stamp`` (default): its header stamp if it has one (odom,
tracking_error, status, step_cmd, virtual_center, perturbations), the clock value for /clock,
and for messages without a header (Twist) the latest /clock value received (else the latest
header stamp, else the receive time). With ``log_time: receive``: the node clock at reception
(rosbag2's convention; ROS time if ``use_sim_time``). publish_time is the sender's source
timestamp (wall clock).

SIGINT or SIGTERM stops it cleanly: it keeps taking messages until none has arrived for
``drain_quiet`` seconds (at most ``drain_timeout``), then closes the bag. A second signal stops
it at once (still closing the bag).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import shutil
import signal
import sys
import time
from datetime import datetime
from pathlib import Path
from types import FrameType
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from std_msgs.msg import String

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.paths import repository_root

# Imported before the node exists: the node must subscribe soon after it appears.
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.recording import bag_io
from formation_ctrl.recording.bag_io import code_version
from formation_ctrl.recording.errors import BagError

READY_TOPIC = '/recorder/ready'
COUNTS_TOPIC = '/recorder/counts'
#: Never recorded with ``all_topics`` (besides the recorder's own topics).
DEFAULT_EXCLUDE = ['/rosout', '/parameter_events']
_OWN_PREFIX = '/recorder/'
_LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


class _Subscribed:
    """One recorded topic: its subscription and how its log times are found."""

    __slots__ = (
        'is_clock',
        'name',
        'offered',
        'qos_checked',
        'stamped',
        'subscription',
        'type_name',
    )

    def __init__(
        self, name: str, type_name: str, stamped: bool, offered: list[bag_io.QosSpec]
    ) -> None:
        self.name = name
        self.type_name = type_name
        self.stamped = stamped
        self.offered = offered
        self.is_clock = name == '/clock'
        self.qos_checked = False
        self.subscription: Any = None


def scenario_summary(path: Path) -> tuple[str, list[int], str]:
    """``(name, robot ids, YAML text)`` of a scenario file.

    The file is validated by formation_ctrl.core.scenario.load_scenario.
    """
    try:
        text = path.read_text()
    except OSError as exc:
        raise BagError(f'cannot read scenario file {path}: {exc}') from exc
    scenario = load_scenario(path)
    return scenario.name, list(scenario.robot_ids), text


def import_message_type(type_name: str) -> Any:
    """The Python class of ``pkg/msg/Name`` (raises BagError naming the type if missing)."""
    package, kind, name = type_name.split('/')
    try:
        return getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f'cannot import message type {type_name}: {exc}') from exc


def _spec(profile: QoSProfile) -> bag_io.QosSpec:
    return bag_io.QosSpec(
        reliability=(
            'reliable' if profile.reliability == ReliabilityPolicy.RELIABLE else 'best_effort'
        ),
        durability=(
            'transient_local'
            if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
            else 'volatile'
        ),
        history='keep_all' if profile.history == HistoryPolicy.KEEP_ALL else 'keep_last',
        depth=int(profile.depth),
    )


class Recorder(Node):
    """Records topics, raw, into one rosbag2 bag (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        p = self.declare_parameter
        p('topics', Parameter.Type.STRING_ARRAY, _describe('topics to record, by full name'))
        p('scenario', '', _describe('scenario YAML: record every stack topic of its robots'))
        p('all_topics', False, _describe('also record every topic that appears in the graph'))
        p('exclude', DEFAULT_EXCLUDE, _describe('topics all_topics never records'))
        p('discovery_period', 0.5, _describe('how often to look for new topics [s]'))
        p('output', '', _describe('bag directory (default bags/<scenario>-<timestamp>)'))
        p('bags_root', '', _describe('parent of default bag directories (default <repo>/bags)'))
        p('name', '', _describe('bag name prefix without a scenario (default "recording")'))
        p('log_time', 'stamp', _describe('"stamp" (header stamp, /clock) or "receive"'))
        p('flush_period', 0.25, _describe('longest time data stays in memory [s]'))
        p('compression', 'none', _describe('MCAP chunk compression: "none" or "lz4"'))
        p('chunk_size', 1 << 20, _describe('MCAP chunk size bound [bytes]'))
        p('qos_depth', 1000, _describe('history depth of the recording subscriptions'))
        p('report_period', 1.0, _describe('period of /recorder/counts [s]'))
        p('drain_quiet', 0.2, _describe('on stop: close after this long without a message [s]'))
        p('drain_timeout', 2.0, _describe('on stop: close after this long at most [s]'))

        policy = self._text('log_time')
        if policy not in ('stamp', 'receive'):
            raise BagError(f'log_time must be "stamp" or "receive", not {policy!r}')
        self._stamp_policy = policy == 'stamp'
        self._flush_period = float(self.get_parameter('flush_period').value)
        self._depth = int(self.get_parameter('qos_depth').value)
        self._types = bag_io.MessageTypes()
        self._topics: dict[str, _Subscribed] = {}
        self._pending = set(self._strings('topics'))
        self._exclude = set(self._strings('exclude'))
        self._last_clock: int | None = None
        self._last_stamp: int | None = None
        self._next_flush = time.monotonic() + self._flush_period
        self._last_message = time.monotonic()
        self._stop_requested: float | None = None
        self._stop_now = False
        self._ready_sent = False
        self._lost: dict[str, int] = {}
        self.writer: bag_io.BagWriter | None = None

        requested = self._requested_stack_topics()
        for topic, type_name in requested.items():
            self._subscribe(topic, type_name)
            self._pending.discard(topic)
        self.writer = bag_io.BagWriter(
            self._bag_path(),
            self._types,
            self._custom_data,
            compression=self._text('compression'),
            chunk_size=int(self.get_parameter('chunk_size').value),
            library=f'formation_ctrl recorder ({self._custom_data["code_version"]})',
        )
        for state in self._topics.values():
            self.writer.add_topic(state.name, state.type_name, state.offered)
        if self._scenario_path is not None:
            shutil.copyfile(self._scenario_path, self.writer.path / 'scenario.yaml')
        self._ready_publisher = self.create_publisher(String, READY_TOPIC, _LATCHED)
        self._counts_publisher = self.create_publisher(String, COUNTS_TOPIC, _LATCHED)
        self.discovery_callback()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(
            float(self.get_parameter('discovery_period').value),
            self.discovery_callback,
            clock=steady,
        )
        self.create_timer(min(0.1, self._flush_period), self.housekeeping_callback, clock=steady)
        self.create_timer(
            float(self.get_parameter('report_period').value), self.report_callback, clock=steady
        )
        self.get_logger().info(f'recording {len(self._topics)} topics to {self.writer.path}')

    # --- set-up ---

    def _text(self, name: str) -> str:
        return str(self.get_parameter(name).value)

    def _strings(self, name: str) -> list[str]:
        try:
            return [str(v) for v in self.get_parameter(name).value]
        except ParameterUninitializedException:
            return []

    def _requested_stack_topics(self) -> dict[str, str]:
        """Stack topics of the scenario's robots; fills ``_custom_data`` and the bag name."""
        scenario = self._text('scenario')
        root = repository_root()
        self._scenario_path: Path | None = None
        self._name = self._text('name') or 'recording'
        self._custom_data = {
            'code_version': code_version(root),
            'log_time_policy': self._text('log_time'),
            'recorder': 'formation_ctrl recorder',
            'started_at': datetime.now().astimezone().isoformat(timespec='seconds'),
        }
        if not scenario:
            if not self._pending and not self.get_parameter('all_topics').value:
                raise BagError('nothing to record: give topics, scenario or all_topics')
            return {}
        self._scenario_path = Path(scenario).resolve()
        name, robot_ids, text = scenario_summary(self._scenario_path)
        self._name = self._text('name') or name
        self._custom_data.update(
            scenario_name=name,
            scenario_file=str(self._scenario_path),
            scenario_yaml=text,
            robot_ids=','.join(str(i) for i in robot_ids),
        )
        return bag_io.stack_topics(robot_ids)

    def _bag_path(self) -> Path:
        output = self._text('output')
        if output:
            return Path(output).resolve()
        root = Path(self._text('bags_root') or repository_root() / 'bags')
        stamp = datetime.now().strftime('%Y%m%d-%H%M%S')
        path = root / f'{self._name}-{stamp}'
        suffix = 2
        while path.exists():
            path = root / f'{self._name}-{stamp}-{suffix}'
            suffix += 1
        return path.resolve()

    def _graph_type(self, topic: str) -> str | None:
        types = dict(self.get_topic_names_and_types()).get(topic)
        if not types:
            return None
        if len(types) > 1:
            self.get_logger().warning(f'{topic} has several types {types}; recording {types[0]}')
        return str(types[0])

    def _offered(self, topic: str) -> list[bag_io.QosSpec]:
        return [_spec(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]

    def _subscription_qos(self, topic: str) -> tuple[QoSProfile, list[bag_io.QosSpec]]:
        """Reliable and transient local only if every publisher offers it (else the publishers
        would not match); without publishers, what the stack offers on that topic."""
        offered = self._offered(topic)
        if offered:
            reliable = all(s.reliability == 'reliable' for s in offered)
            latched = all(s.durability == 'transient_local' for s in offered)
        else:
            spec = bag_io.stack_qos(topic) if bag_io.stack_type(topic) else bag_io.QosSpec()
            reliable = spec.reliability == 'reliable'
            latched = spec.durability == 'transient_local'
            offered = [spec]
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self._depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        return qos, offered

    def _subscribe(self, topic: str, type_name: str) -> None:
        """Subscribe (raw) and, once the bag is open, declare the topic in it."""
        msg_type = import_message_type(type_name)
        qos, offered = self._subscription_qos(topic)
        state = _Subscribed(topic, type_name, self._types.has_stamp(type_name), offered)
        if self.writer is not None:
            self.writer.add_topic(topic, type_name, offered)
        self._topics[topic] = state
        events = SubscriptionEventCallbacks(
            incompatible_qos=functools.partial(self.incompatible_qos_callback, topic),
            message_lost=functools.partial(self.message_lost_callback, topic),
        )
        state.subscription = self.create_subscription(
            msg_type,
            topic,
            functools.partial(self.message_callback, state),
            qos,
            raw=True,
            event_callbacks=events,
        )

    # --- callbacks ---

    def message_callback(self, state: _Subscribed, data: bytes, info: dict[str, int]) -> None:
        """Write one serialized message (see the module docstring for its log time)."""
        if not state.qos_checked:
            state.qos_checked = True
            offered = self._offered(state.name)
            if offered:
                self.writer.set_offered_qos(state.name, offered)
        if self._stamp_policy:
            if state.stamped:
                log_time = bag_io.stamp_ns(data)
                if state.is_clock:
                    self._last_clock = log_time
                else:
                    self._last_stamp = log_time
            elif self._last_clock is not None:
                log_time = self._last_clock
            elif self._last_stamp is not None:
                log_time = self._last_stamp
            else:
                log_time = self.get_clock().now().nanoseconds
        else:
            log_time = self.get_clock().now().nanoseconds
        self.writer.write(state.name, data, max(log_time, 0), int(info['source_timestamp']))
        now = time.monotonic()
        self._last_message = now
        if now >= self._next_flush:
            self._flush(now)

    def incompatible_qos_callback(self, topic: str, event: Any) -> None:
        self.get_logger().warning(
            f'{topic}: a publisher offers a QoS incompatible with the recorder '
            f'(policy {event.last_policy_kind}); its messages are not recorded'
        )

    def message_lost_callback(self, topic: str, event: Any) -> None:
        self._lost[topic] = self._lost.get(topic, 0) + int(event.total_count_change)
        self.get_logger().warning(
            f'{topic}: {event.total_count_change} messages lost in transport'
        )

    def discovery_callback(self) -> None:
        """Subscribe to pending and (with all_topics) newly seen topics; announce readiness."""
        if self._pending or self.get_parameter('all_topics').value:
            for topic, types in self.get_topic_names_and_types():
                take = topic in self._pending or (
                    self.get_parameter('all_topics').value
                    and topic not in self._exclude
                    and not topic.startswith(_OWN_PREFIX)
                )
                if topic in self._topics or not take or not types:
                    continue
                self._subscribe_logged(topic, self._graph_type(topic) or str(types[0]))
            for topic in sorted(self._pending - set(self._topics)):
                known = bag_io.stack_type(topic)
                if known is not None:
                    self._subscribe_logged(topic, known)
            self._pending -= set(self._topics)
        if not self._ready_sent and not self._pending:
            self._ready_sent = True
            self._ready_publisher.publish(String(data=str(self.writer.path)))
            self.get_logger().info(f'ready: {len(self._topics)} subscriptions')

    def _subscribe_logged(self, topic: str, type_name: str) -> None:
        try:
            self._subscribe(topic, type_name)
        except BagError as exc:
            self._exclude.add(topic)
            self._pending.discard(topic)
            self.get_logger().error(f'not recording {topic}: {exc}')
        else:
            self.get_logger().info(f'recording {topic} ({type_name})')

    def housekeeping_callback(self) -> None:
        """Flush when due; finish a requested stop once the topics are drained."""
        now = time.monotonic()
        if now >= self._next_flush:
            self._flush(now)
        if self._stop_requested is None:
            return
        quiet = now - self._last_message >= float(self.get_parameter('drain_quiet').value)
        late = now - self._stop_requested >= float(self.get_parameter('drain_timeout').value)
        if quiet or late or self._stop_now:
            raise SystemExit(0)

    def report_callback(self) -> None:
        self._counts_publisher.publish(String(data=json.dumps(self.report())))

    def stop_signal_callback(self, signum: int, frame: FrameType | None) -> None:
        """SIGINT/SIGTERM: drain, then stop; a second signal stops at the next timer tick."""
        if self._stop_requested is not None:
            self._stop_now = True
            return
        self._stop_requested = time.monotonic()
        self.get_logger().info(f'{signal.Signals(signum).name}: draining, then closing the bag')

    # --- output ---

    def _flush(self, now: float) -> None:
        self.writer.flush()
        self._next_flush = now + self._flush_period

    def report(self) -> dict[str, Any]:
        counts = self.writer.counts
        return {
            'bag': str(self.writer.path),
            'total': sum(counts.values()),
            'topics': counts,
            'lost': dict(self._lost),
        }

    def destroy_node(self) -> None:
        """Close the bag (summary, metadata.yaml, counts.json), print the counts, then destroy."""
        if not self.writer.closed:
            counts = self.writer.close()
            lines = [f'recorder: {n:>8} messages on {t}' for t, n in sorted(counts.items())]
            lines.append(
                f'recorder: {sum(counts.values()):>8} messages in total, written to '
                f'{self.writer.path}'
            )
            print('\n'.join(lines), flush=True)
        super().destroy_node()


def _describe(text: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=text)


def _cli_overrides(argv: list[str]) -> list[Parameter]:
    """Parameters from friendly command-line flags (see ``recorder --help``)."""
    parser = argparse.ArgumentParser(
        prog='recorder',
        description='Record topics of a formation-control run into a rosbag2 bag (MCAP). '
        'ROS parameters can also be given with --ros-args -p name:=value.',
    )
    parser.add_argument('--scenario', help='scenario YAML: record every stack topic')
    parser.add_argument('--topics', nargs='+', help='topics to record')
    parser.add_argument('--all', action='store_true', help='record every topic in the graph')
    parser.add_argument('--output', '-o', help='bag directory')
    parser.add_argument('--bags-root', help='parent of the default bag directory')
    parser.add_argument('--name', help='bag name prefix (default: scenario name)')
    parser.add_argument('--log-time', choices=('stamp', 'receive'), help='log time policy')
    parser.add_argument('--flush-period', type=float, help='flush period [s] (default 0.25)')
    parser.add_argument('--compression', choices=('none', 'lz4'), help='chunk compression')
    parser.add_argument('--qos-depth', type=int, help='subscription depth (default 1000)')
    args = parser.parse_args(argv)
    values: dict[str, Any] = {
        'scenario': args.scenario,
        'topics': args.topics,
        'all_topics': True if args.all else None,
        'output': args.output,
        'bags_root': args.bags_root,
        'name': args.name,
        'log_time': args.log_time,
        'flush_period': args.flush_period,
        'compression': args.compression,
        'qos_depth': args.qos_depth,
    }
    overrides = []
    for name, value in values.items():
        if value is None:
            continue
        if name == 'topics':
            overrides.append(Parameter(name, Parameter.Type.STRING_ARRAY, list(value)))
        else:
            overrides.append(Parameter(name, value=value))
    return overrides


def main(args: list[str] | None = None) -> None:
    argv = list(sys.argv if args is None else args)
    overrides = _cli_overrides(remove_ros_args(argv)[1:])
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Recorder(parameter_overrides=overrides)
    except FormationError as exc:
        print(f'recorder: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)
    signal.signal(signal.SIGINT, node.stop_signal_callback)
    signal.signal(signal.SIGTERM, node.stop_signal_callback)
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
