"""Recorder node (/recorder): writes the topics of a run, exactly as received, to a rosbag2 bag.

Subscribes without deserializing (``raw=True``) to the topics of the ``topics`` parameter and,
with ``scenario``, to every topic of the stack for the scenario's robots
(:func:`formation_ctrl.ros.interfaces.stack_topic_table`); with ``all_topics`` it also picks up
topics that appear in the graph later. Each message goes to
``bags/<scenario>-<YYYYmmdd-HHMMSS>/`` (or ``output``) through
:class:`formation_ctrl.recording.writer.BagWriter`, which is flushed every ``flush_period``
seconds, so a SIGKILL loses at most that much (scripts/bag_repair.sh then rebuilds the index;
see docs/recording.md). The recorded QoS of a topic is what its publishers offer (the
stack's table until a publisher is seen).

Once every requested topic has its subscription, the node publishes the bag path on
``/recorder/ready`` (std_msgs/String, latched): scripts wait for it before they start a run.
``/recorder/counts`` (std_msgs/String, JSON, latched) reports the messages written per topic
every ``report_period`` seconds; the same report is printed and written to ``counts.json`` in
the bag when the recorder stops.

Log times follow :class:`formation_ctrl.recording.timing.LogTimes` (``log_time`` parameter);
publish_time is the sender's source timestamp (wall clock).

SIGINT or SIGTERM: the node keeps taking messages until none has arrived for ``drain_quiet``
seconds (at most ``drain_timeout``), then closes the bag; a second signal closes it at once.
"""

from __future__ import annotations

import argparse
import functools
import json
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, NoReturn

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args
from std_msgs.msg import String

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.paths import repository_root

# Imported before the node exists: the node must subscribe soon after it appears.
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.provenance import code_version
from formation_ctrl.recording.timing import LOG_TIME_POLICIES, LogTimes, drained
from formation_ctrl.recording.types import MessageTypes
from formation_ctrl.recording.writer import COMPRESSIONS, BagWriter
from formation_ctrl.ros.convert import import_message_type
from formation_ctrl.ros.interfaces import RECORDER_NODE, QosSpec, stack_topic_table, topic_of
from formation_ctrl.ros.params import DIGEST_HELP, Param, load_parameters
from formation_ctrl.ros.qos import LATCHED_QOS, profile, spec_of
from formation_ctrl.ros.runner import EXIT_OK, StackNode, run

READY_TOPIC = '/recorder/ready'
COUNTS_TOPIC = '/recorder/counts'
#: Latched, republished on every change: how many publishers each stack topic's subscription
#: has matched (JSON ``{topic: count}``); the simulator's start-up gate waits until that is
#: every publisher of the stack it sees (unicycle_sim.gate.MATCHED_TOPIC).
MATCHED_TOPIC = '/recorder/matched'
#: Never recorded with ``all_topics`` (besides the recorder's own topics).
DEFAULT_EXCLUDE = ['/rosout', '/parameter_events']
_OWN_PREFIX = '/recorder/'


@dataclass(frozen=True)
class RecorderParams:
    """The node's parameters (see :data:`PARAMETERS`)."""

    topics: tuple[str, ...]
    scenario: str
    scenario_digest: str
    all_topics: bool
    exclude: tuple[str, ...]
    discovery_period: float
    output: str
    bags_root: str
    name: str
    log_time: str
    flush_period: float
    compression: str
    chunk_size: int
    qos_depth: int
    report_period: float
    drain_quiet: float
    drain_timeout: float


def _log_time_policy(value: str) -> str | None:
    return None if value in LOG_TIME_POLICIES else f'is not one of {", ".join(LOG_TIME_POLICIES)}'


def _compression(value: str) -> str | None:
    return None if value in COMPRESSIONS else f'is not one of {", ".join(COMPRESSIONS)}'


_DAY = 86400.0
PARAMETERS = (
    Param('topics', [''], 'topics to record, by full name (empty strings are ignored)'),
    Param('scenario', '', 'scenario YAML: record every stack topic of its robots'),
    Param('scenario_digest', '', DIGEST_HELP),
    Param('all_topics', False, 'also record every topic that appears in the graph'),
    Param('exclude', DEFAULT_EXCLUDE, 'topics all_topics never records'),
    Param('discovery_period', 0.5, 'how often to look for new topics [s]', low=1e-3, high=_DAY),
    Param('output', '', 'bag directory (default <bags_root>/<scenario or name>-<timestamp>)'),
    Param('bags_root', '', 'parent of default bag directories (default <repo>/bags)'),
    Param('name', '', 'bag name prefix (default: the scenario name, else "recording")'),
    Param(
        'log_time', 'stamp', '"stamp" (header stamp, /clock) or "receive"', check=_log_time_policy
    ),
    Param('flush_period', 0.25, 'longest time data stays in memory [s]', low=1e-3, high=_DAY),
    Param(
        'compression',
        'none',
        'MCAP chunk compression: "none", "lz4" or "zstd"',
        check=_compression,
    ),
    Param('chunk_size', 1 << 20, 'MCAP chunk size bound [bytes]', low=1, high=1e9),
    Param('qos_depth', 1000, 'history depth of the recording subscriptions', low=1, high=1e6),
    Param('report_period', 1.0, 'period of /recorder/counts [s]', low=1e-3, high=_DAY),
    Param(
        'drain_quiet',
        0.2,
        'on stop: close after this long without a message [s]',
        low=0.0,
        high=_DAY,
    ),
    Param('drain_timeout', 2.0, 'on stop: close after this long at most [s]', low=0.0, high=_DAY),
)


class _Subscribed:
    """One recorded topic: its subscription and how its log times are found."""

    __slots__ = ('is_clock', 'name', 'offered', 'qos_checked', 'stamped', 'subscription')

    def __init__(self, name: str, stamped: bool, offered: list[QosSpec]) -> None:
        self.name = name
        self.stamped = stamped
        self.offered = offered
        self.is_clock = name == '/clock'
        self.qos_checked = False
        self.subscription: Any = None


def scenario_summary(path: Path, digest: str = '') -> tuple[str, list[int], str]:
    """``(name, robot ids, YAML text)`` of a scenario file.

    The file is validated by formation_ctrl.core.scenario.load_scenario.
    """
    try:
        text = path.read_text()
    except OSError as exc:
        raise BagError(f'cannot read scenario file {path}: {exc}') from exc
    scenario = load_scenario(path, trusted_digest=digest or None)
    return scenario.name, list(scenario.robot_ids), text


class Recorder(StackNode):
    """Records topics, raw, into one rosbag2 bag (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(RECORDER_NODE, **kwargs)
        self.params = load_parameters(self, PARAMETERS, RecorderParams)
        p = self.params
        self._types = MessageTypes()
        self._log_times = LogTimes(p.log_time)
        self._topics: dict[str, _Subscribed] = {}
        self._pending = {t for t in p.topics if t}
        self._exclude = set(p.exclude)
        self._lost: dict[str, int] = {}
        self._stop_at: float | None = None
        self._ready_sent = False
        self._stack_topics: tuple[str, ...] = ()
        self._matched_sent: dict[str, int] | None = None

        scenario_path = Path(p.scenario).resolve() if p.scenario else None
        custom_data = {
            'code_version': code_version(repository_root()),
            'log_time_policy': p.log_time,
            'recorder': 'formation_ctrl recorder',
            'started_at': datetime.now().astimezone().isoformat(timespec='seconds'),
        }
        requested: dict[str, str] = {}
        name = p.name or 'recording'
        if scenario_path is not None:
            scenario_name, robot_ids, text = scenario_summary(scenario_path, p.scenario_digest)
            name = p.name or scenario_name
            custom_data.update(
                scenario_name=scenario_name,
                scenario_file=str(scenario_path),
                scenario_yaml=text,
                robot_ids=','.join(str(i) for i in robot_ids),
            )
            requested = {n: t.type_name for n, t in stack_topic_table(robot_ids).items()}
        elif not self._pending and not p.all_topics:
            raise BagError('nothing to record: give topics, scenario or all_topics')
        self.writer = BagWriter(
            self._bag_path(name),
            self._types,
            custom_data,
            compression=p.compression,
            chunk_size=p.chunk_size,
            library=f'formation_ctrl recorder ({custom_data["code_version"]})',
        )
        for topic, type_name in requested.items():
            self._subscribe(topic, type_name)
            self._pending.discard(topic)
        self._stack_topics = tuple(t for t in requested if t in self._topics)
        if scenario_path is not None:
            shutil.copyfile(scenario_path, self.writer.path / 'scenario.yaml')
        self._ready_publisher = self.create_publisher(String, READY_TOPIC, LATCHED_QOS)
        self._counts_publisher = self.create_publisher(String, COUNTS_TOPIC, LATCHED_QOS)
        self._matched_publisher = self.create_publisher(String, MATCHED_TOPIC, LATCHED_QOS)
        now = time.monotonic()
        self._next_flush = now + p.flush_period
        self._last_message = now
        self.discovery_callback()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p.discovery_period, self.discovery_callback, clock=steady)
        self.create_timer(min(0.1, p.flush_period), self.housekeeping_callback, clock=steady)
        self.create_timer(p.report_period, self.report_callback, clock=steady)
        self.get_logger().info(f'recording {len(self._topics)} topics to {self.writer.path}')

    # --- set-up ---

    def _bag_path(self, name: str) -> Path:
        if self.params.output:
            return Path(self.params.output).resolve()
        root = Path(self.params.bags_root or repository_root() / 'bags')
        stamp = datetime.now().strftime('%Y%m%d-%H%M%S')
        path = root / f'{name}-{stamp}'
        suffix = 2
        while path.exists():
            path = root / f'{name}-{stamp}-{suffix}'
            suffix += 1
        return path.resolve()

    def _graph_type(self, topic: str) -> str | None:
        types = dict(self.get_topic_names_and_types()).get(topic)
        if not types:
            return None
        if len(types) > 1:
            self.get_logger().warning(f'{topic} has several types {types}; recording {types[0]}')
        return str(types[0])

    def _offered(self, topic: str) -> list[QosSpec]:
        return [spec_of(info.qos_profile) for info in self.get_publishers_info_by_topic(topic)]

    def _subscription_qos(self, topic: str) -> tuple[QosSpec, list[QosSpec]]:
        """``(what to subscribe with, what is offered)``: reliable and transient local only if
        every publisher offers it (else the publishers would not match); without publishers,
        what the stack's table says the topic offers."""
        offered = self._offered(topic)
        if not offered:
            known = topic_of(topic)
            offered = [known.qos if known is not None else QosSpec()]
        reliable = all(s.reliability == 'reliable' for s in offered)
        latched = all(s.durability == 'transient_local' for s in offered)
        wanted = QosSpec(
            'reliable' if reliable else 'best_effort',
            'transient_local' if latched else 'volatile',
            'keep_last',
            self.params.qos_depth,
        )
        return wanted, offered

    def _subscribe(self, topic: str, type_name: str) -> None:
        """Subscribe (raw) and declare the topic in the bag."""
        msg_type = import_message_type(type_name)
        wanted, offered = self._subscription_qos(topic)
        self.writer.add_topic(topic, type_name, offered)
        state = _Subscribed(topic, self._types.has_stamp(type_name), offered)
        self._topics[topic] = state
        events = SubscriptionEventCallbacks(
            incompatible_qos=functools.partial(self.incompatible_qos_callback, topic),
            message_lost=functools.partial(self.message_lost_callback, topic),
        )
        state.subscription = self.create_subscription(
            msg_type,
            topic,
            functools.partial(self.message_callback, state),
            profile(wanted),
            raw=True,
            event_callbacks=events,
        )

    def _subscribe_logged(self, topic: str, type_name: str) -> None:
        try:
            self._subscribe(topic, type_name)
        except FormationError as exc:
            self._exclude.add(topic)
            self._pending.discard(topic)
            self.get_logger().error(f'not recording {topic}: {exc}')
        else:
            self.get_logger().info(f'recording {topic} ({type_name})')

    # --- callbacks ---

    def message_callback(self, state: _Subscribed, data: bytes, info: dict[str, int]) -> None:
        """Write one serialized message (its log time: see the module docstring)."""
        if not state.qos_checked:
            state.qos_checked = True
            offered = self._offered(state.name)
            if offered:
                self.writer.set_offered_qos(state.name, offered)
        log_time = self._log_times.of(data, state.stamped, state.is_clock, self._receive_ns)
        self.writer.write(state.name, data, log_time, int(info['source_timestamp']))
        now = time.monotonic()
        self._last_message = now
        if now >= self._next_flush:
            self._flush(now)

    def _receive_ns(self) -> int:
        return self.get_clock().now().nanoseconds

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
        if self._pending or self.params.all_topics:
            for topic, types in self.get_topic_names_and_types():
                take = topic in self._pending or (
                    self.params.all_topics
                    and topic not in self._exclude
                    and not topic.startswith(_OWN_PREFIX)
                )
                if topic in self._topics or not take or not types:
                    continue
                self._subscribe_logged(topic, self._graph_type(topic) or str(types[0]))
            for topic in sorted(self._pending - set(self._topics)):
                known = topic_of(topic)
                if known is not None:
                    self._subscribe_logged(topic, known.type_name)
            self._pending -= set(self._topics)
        matched = {
            self._topics[t].subscription.topic_name: self._topics[
                t
            ].subscription.get_publisher_count()
            for t in self._stack_topics
        }
        if matched != self._matched_sent:
            self._matched_sent = matched
            self._matched_publisher.publish(String(data=json.dumps(matched)))
        if not self._ready_sent and not self._pending:
            self._ready_sent = True
            self._ready_publisher.publish(String(data=str(self.writer.path)))
            self.get_logger().info(f'ready: {len(self._topics)} subscriptions')

    def housekeeping_callback(self) -> None:
        """Flush when due; finish a requested stop once the topics are drained."""
        now = time.monotonic()
        if now >= self._next_flush:
            self._flush(now)
        if self._stop_at is not None and drained(
            now,
            self._stop_at,
            self._last_message,
            self.params.drain_quiet,
            self.params.drain_timeout,
        ):
            self.finish(EXIT_OK)

    def report_callback(self) -> None:
        self._counts_publisher.publish(String(data=json.dumps(self.report())))

    def stop_requested(self, signum: int) -> None:
        """SIGINT/SIGTERM: drain, then finish (a second signal finishes at once: the runner)."""
        if self._stop_at is None:
            self._stop_at = time.monotonic()
            name = signal.Signals(signum).name
            self.get_logger().info(f'{name}: draining, then closing the bag')

    # --- output ---

    def _flush(self, now: float) -> None:
        self.writer.flush()
        self._next_flush = now + self.params.flush_period

    def report(self) -> dict[str, Any]:
        counts = self.writer.counts
        return {
            'bag': str(self.writer.path),
            'total': sum(counts.values()),
            'topics': counts,
            'lost': dict(self._lost),
        }

    def _close_bag(self) -> None:
        """Close the bag (summary, metadata.yaml, counts.json) and print the counts."""
        if self.writer.closed:
            return
        counts = self.writer.close()
        lines = [f'recorder: {n:>8} messages on {t}' for t, n in sorted(counts.items())]
        lines.append(
            f'recorder: {sum(counts.values()):>8} messages in total, written to {self.writer.path}'
        )
        print('\n'.join(lines), flush=True)

    def on_finish(self) -> None:
        self._close_bag()

    def destroy_node(self) -> None:
        """Destroy the node; the bag is closed even if spinning ended by an exception."""
        self._close_bag()
        super().destroy_node()


def _cli_overrides(argv: list[str]) -> list[Parameter]:
    """Parameters from friendly command-line flags (see ``scripts/record.sh --help``)."""
    parser = argparse.ArgumentParser(
        prog='record.sh',
        description='Record topics of a formation-control run into a rosbag2 bag (MCAP). '
        'ROS parameters can also be given with --ros-args -p name:=value.',
        epilog='scripts/record.sh records everything (--all) unless --scenario, --topics or '
        '--ros-args is given. Stop with Ctrl-C (or SIGTERM): the bag is closed and the counts '
        'per topic are printed; a bag of a recorder killed with SIGKILL is made whole by '
        'scripts/bag_repair.sh. See docs/recording.md.',
    )
    parser.add_argument('--scenario', help='scenario YAML: record every stack topic, store it')
    parser.add_argument('--topics', nargs='+', help='topics to record')
    parser.add_argument('--all', action='store_true', help='record every topic in the graph')
    parser.add_argument('--output', '-o', help='bag directory')
    parser.add_argument('--bags-root', help='parent of the default bag directory')
    parser.add_argument('--name', help='bag name prefix (default: scenario name)')
    parser.add_argument('--log-time', choices=LOG_TIME_POLICIES, help='log time policy')
    parser.add_argument('--flush-period', type=float, help='flush period [s] (default 0.25)')
    parser.add_argument('--compression', choices=list(COMPRESSIONS), help='chunk compression')
    parser.add_argument('--qos-depth', type=int, help='subscription depth (default 1000)')
    args = parser.parse_args(argv)
    values: dict[str, Any] = {
        'scenario': args.scenario,
        'all_topics': True if args.all else None,
        'output': args.output,
        'bags_root': args.bags_root,
        'name': args.name,
        'log_time': args.log_time,
        'flush_period': args.flush_period,
        'compression': args.compression,
        'qos_depth': args.qos_depth,
    }
    overrides = [Parameter(k, value=v) for k, v in values.items() if v is not None]
    if args.topics:
        overrides.append(Parameter('topics', Parameter.Type.STRING_ARRAY, list(args.topics)))
    return overrides


def main(args: list[str] | None = None) -> NoReturn:
    argv = list(sys.argv if args is None else args)
    overrides = _cli_overrides(remove_ros_args(argv)[1:])
    sys.exit(run([lambda: Recorder(parameter_overrides=overrides)], prog='recorder', args=argv))


if __name__ == '__main__':
    main()
