"""What one message of the step path costs: publish, take and deserialize, per message type.

For every message type a lockstep or real-time step sends (Odometry, TrackingError,
StepCommand, VirtualCenter, /clock, Twist, ControllerStatus) this times, with the stack's QoS
and one matched subscriber in another process (as in the stack; Twist with none, as when no
driver listens):

* build: ``typed``, the message object as formation_ctrl.ros.convert builds or fills it (the
  nodes' way up to commit 682d572), or ``wire``, its bytes written by formation_ctrl.ros.wire
  (the nodes' way now);
* publish: ``Publisher.publish`` of the typed message (rclpy converts it to C and serializes
  it) or of the bytes, then Fast DDS's synchronous write to the matched reader;
* take (in the subscriber's process, the messages already delivered): ``typed`` (rcl take,
  CDR deserialization, conversion into Python message objects) and ``wire`` (rcl take of the
  bytes and the numbers the nodes read, unpacked by formation_ctrl.ros.wire).

Typed and wire calls alternate, each after a pause of ``--spacing`` (the processes of a step sleep
between its hops, and a call after a pause costs several times one in a tight loop). Each
figure is the median wall time of one call [us] and, in brackets, the mean CPU time of the
calling thread per call [us]. Then the cost of one lockstep step of the paper case (3 robots)
for the simulator and controller 2, from the messages each handles per step (PER_STEP).
Prints one JSON line per message type, and with ``--markdown`` the tables.

usage: python benchmarks/message_costs.py [--count N] [--spacing S] [--markdown]
       (with scripts/env.sh sourced; uses the caller's ROS_DOMAIN_ID)
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from formation_ctrl.core.controller_core import Command, ErrorSample
from formation_ctrl.core.trajectory import DesiredState, Reference
from formation_ctrl.ros import wire
from formation_ctrl.ros.convert import (
    controller_status_msg,
    fill_odometry,
    reference_to_msg,
    step_command_msg,
    time_msg,
    tracking_error_msg,
    twist_msg,
)
from formation_ctrl.ros.qos import STACK_QOS
from formation_msgs.msg import ControllerStatus, StepCommand, TrackingError, VirtualCenter

_COMMAND = Command(0.3, -0.2, 0.3, -0.2, np.array((0.1, 0.2)), 0.5, (), False)
_DESIRED = DesiredState(np.zeros(2), np.zeros(2), np.zeros(2), 0.1, 0.3, 0.0)
_SAMPLE = ErrorSample(5, 0.025, np.zeros(3), _DESIRED, np.array((0.01, 0.02)), 0.003)
_REFERENCE = Reference(np.ones(2), np.ones(2), np.ones(2), 0.1, 0.2, 0.3)


@dataclass(frozen=True)
class Kind:
    """One message type: how the old code built it, how the new code writes and reads it."""

    name: str
    msg_type: type
    typed: Callable[[int], Any]
    wire: Callable[[int], bytes] | None
    read: Callable[[bytes], Any] | None


def _kinds() -> list[Kind]:
    odom = Odometry()
    odom.header.frame_id = 'world'
    odom.child_frame_id = 'robot1/base_link'
    pose = np.array((1.0, 2.0, 0.3))
    odom_writer = wire.OdometryWriter('world', 'robot1/base_link')
    error_writer = wire.TRACKING_ERROR.writer(
        {'header.frame_id': 'world'},
        ('header.stamp.sec', 'header.stamp.nanosec', 'robot_id', 'step', 'ex', 'ey', 'theta_e'),
    )
    command_writer = wire.STEP_COMMAND.writer(
        {'header.frame_id': 'robot1/base_link'},
        ('header.stamp.sec', 'header.stamp.nanosec', 'robot_id', 'step', 'v', 'omega',
         'error_sent_ns', 'sent_ns'),
    )  # fmt: skip
    clock_writer = wire.CLOCK.writer({}, ('clock.sec', 'clock.nanosec'))
    twist_writer = wire.TWIST.writer({}, ('linear.x', 'angular.z'))
    stamp = ('header.stamp.sec', 'header.stamp.nanosec')

    def clock_msg(k: int) -> Clock:
        msg = Clock()
        msg.clock = time_msg(k * 5_000_000)
        return msg

    return [
        Kind(
            'Odometry',
            Odometry,
            lambda k: fill_odometry(odom, k * 5_000_000, pose, 0.3, -0.2),
            lambda k: odom_writer.encode(k * 5_000_000, 1.0, 2.0, 0.3, 0.3, -0.2),
            wire.ODOMETRY.reader(
                (
                    *stamp,
                    'pose.pose.position.x',
                    'pose.pose.position.y',
                    'pose.pose.orientation.z',
                    'pose.pose.orientation.w',
                )
            ),  # fmt: skip
        ),
        Kind(
            'TrackingError',
            TrackingError,
            lambda k: tracking_error_msg(1, k, k * 5_000_000, np.array((0.1, 0.2)), 0.3),
            lambda k: error_writer(*divmod(k * 5_000_000, 10**9), 1, k, 0.1, 0.2, 0.3),
            wire.TRACKING_ERROR.reader((*stamp, 'robot_id', 'step', 'ex', 'ey')),
        ),
        Kind(
            'StepCommand',
            StepCommand,
            lambda k: step_command_msg(1, k, k * 5_000_000, _COMMAND),
            lambda k: command_writer(*divmod(k * 5_000_000, 10**9), 1, k, 0.3, -0.2, 0, 0),
            wire.STEP_COMMAND.reader(
                ('robot_id', 'step', 'v', 'omega', 'error_sent_ns', 'sent_ns')
            ),
        ),
        Kind(
            'VirtualCenter',
            VirtualCenter,
            lambda k: reference_to_msg(_REFERENCE, k, k * 5_000_000),
            None,
            wire.VIRTUAL_CENTER.reader(
                ('step', 'x', 'y', 'theta', 'dx', 'dy', 'dtheta', 'ddx', 'ddy', 'ddtheta')
            ),
        ),
        Kind(
            'Clock',
            Clock,
            clock_msg,
            lambda k: clock_writer(*divmod(k * 5_000_000, 10**9)),
            wire.CLOCK.reader(('clock.sec', 'clock.nanosec')),
        ),
        Kind(
            'Twist', Twist, lambda k: twist_msg(_COMMAND), lambda k: twist_writer(0.3, -0.2), None
        ),
        Kind(
            'ControllerStatus',
            ControllerStatus,
            lambda k: controller_status_msg(1, _SAMPLE, _COMMAND, k * 5_000_000),
            None,
            None,
        ),
    ]


def _stats(wall_ns: list[int], cpu_ns: int) -> dict[str, float]:
    return {
        'median_us': round(statistics.median(wall_ns) * 1e-3, 2),
        'cpu_us': round(cpu_ns * 1e-3 / len(wall_ns), 2),
    }


def _topic(kind: Kind) -> str:
    return f'/message_costs/{kind.name}'


def reader_main(spacing: float) -> None:
    """The subscriber process: on ``take NAME COUNT`` (stdin) takes COUNT messages of NAME,
    typed and wire alternately, and answers with the statistics of both (stdout)."""
    rclpy.init()
    node = rclpy.create_node('message_costs_reader')
    kinds = {k.name: k for k in _kinds()}
    subs = {
        name: node.create_subscription(k.msg_type, _topic(k), lambda _: None, STACK_QOS)
        for name, k in kinds.items()
        if name != 'Twist'
    }
    while not all(s.get_publisher_count() for s in subs.values()):
        time.sleep(0.01)
    print('ready', flush=True)
    for line in sys.stdin:
        _, name, count_text = line.split()
        kind, sub, count = kinds[name], subs[name], int(count_text)
        walls: dict[str, list[int]] = {'typed': [], 'wire': []}
        cpu = {'typed': 0, 'wire': 0}
        end = time.monotonic() + 60
        while len(walls['wire']) < count // 2 and time.monotonic() < end:
            mode = 'typed' if len(walls['typed']) <= len(walls['wire']) else 'wire'
            c0 = time.thread_time_ns()
            t0 = time.perf_counter_ns()
            with sub.handle:
                taken = sub.handle.take_message(kind.msg_type, mode == 'wire')
            if taken is not None and mode == 'wire' and kind.read is not None:
                kind.read(taken[0])
            t1 = time.perf_counter_ns()
            c1 = time.thread_time_ns()
            if taken is None:
                time.sleep(0.001)
                continue
            walls[mode].append(t1 - t0)
            cpu[mode] += c1 - c0
            time.sleep(spacing)
        print(
            json.dumps({m: _stats(w, cpu[m]) if w else {} for m, w in walls.items()}), flush=True
        )
    node.destroy_node()
    rclpy.try_shutdown()


#: Default pause [s] between two measured calls (--spacing): the processes of a step sleep
#: between its hops, and a call after a pause costs more (cold caches) than one of a tight loop.
SPACING = 0.0005


def _publish_batch(
    pub: Any, makers: dict[str, Callable[[int], Any]], count: int, spacing: float
) -> dict[str, Any]:
    """``count`` publications, the makers' messages in turn; the statistics of each maker."""
    walls: dict[str, list[int]] = {m: [] for m in makers}
    cpu = dict.fromkeys(makers, 0)
    for k in range(count):
        mode, make = list(makers.items())[k % len(makers)]
        message = make(k)
        c0 = time.thread_time_ns()
        t0 = time.perf_counter_ns()
        pub.publish(message)
        t1 = time.perf_counter_ns()
        c1 = time.thread_time_ns()
        walls[mode].append(t1 - t0)
        cpu[mode] += c1 - c0
        time.sleep(spacing)
    return {m: _stats(w, cpu[m]) for m, w in walls.items()}


def _build_batch(makers: dict[str, Callable[[int], Any]], count: int) -> dict[str, Any]:
    """The cost of building (or writing) each maker's message alone, in turn."""
    walls: dict[str, list[int]] = {m: [] for m in makers}
    cpu = dict.fromkeys(makers, 0)
    for k in range(count):
        mode, make = list(makers.items())[k % len(makers)]
        c0 = time.thread_time_ns()
        t0 = time.perf_counter_ns()
        make(k)
        t1 = time.perf_counter_ns()
        c1 = time.thread_time_ns()
        walls[mode].append(t1 - t0)
        cpu[mode] += c1 - c0
    return {m: _stats(w, cpu[m]) for m, w in walls.items()}


#: Messages one process handles per lockstep step of the paper case (3 robots; controller 2
#: has two neighbours): (process, message, build+publish or take, per step).
PER_STEP = (
    ('sim', 'Odometry', 'publish', 3),
    ('sim', 'StepCommand', 'take', 3),
    ('sim', 'Clock', 'publish', 0.1),
    ('controller 2', 'Odometry', 'take', 1),
    ('controller 2', 'VirtualCenter', 'take', 1),
    ('controller 2', 'TrackingError', 'publish', 1),
    ('controller 2', 'TrackingError', 'take', 2),
    ('controller 2', 'StepCommand', 'publish', 1),
    ('controller 2', 'ControllerStatus', 'publish', 0.1),
    ('controller 2', 'Clock', 'take', 0.1),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or '').splitlines()[0])
    parser.add_argument('--count', type=int, default=2000, help='calls per measurement')
    parser.add_argument('--spacing', type=float, default=SPACING, help='pause between calls [s]')
    parser.add_argument('--markdown', action='store_true')
    parser.add_argument('--role', choices=('writer', 'reader'), default='writer')
    args = parser.parse_args()
    if args.role == 'reader':
        reader_main(args.spacing)
        return
    rclpy.init()
    node = rclpy.create_node('message_costs_writer')
    kinds = _kinds()
    pubs = {k.name: node.create_publisher(k.msg_type, _topic(k), STACK_QOS) for k in kinds}
    reader = subprocess.Popen(
        [sys.executable, __file__, '--role', 'reader', '--spacing', str(args.spacing)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert reader.stdin is not None and reader.stdout is not None
    rows: list[dict[str, Any]] = []
    try:
        if reader.stdout.readline().strip() != 'ready':
            raise SystemExit('message_costs: the reader did not start')
        while not all(p.get_subscription_count() for n, p in pubs.items() if n != 'Twist'):
            time.sleep(0.01)
        for kind in kinds:
            pub = pubs[kind.name]
            makers = {'typed': kind.typed}
            if kind.wire is not None:
                makers['wire'] = kind.wire
            row: dict[str, Any] = {
                'message': kind.name,
                'readers': pub.get_subscription_count(),
                'build': _build_batch(makers, args.count),
                'publish': _publish_batch(pub, makers, args.count * len(makers), args.spacing),
            }
            if row['readers']:
                reader.stdin.write(f'take {kind.name} {args.count * len(makers)}\n')
                reader.stdin.flush()
                row['take'] = json.loads(reader.stdout.readline())
                if kind.read is None:
                    row['take'].pop('wire', None)
            rows.append(row)
            print(json.dumps(row), flush=True)
    finally:
        reader.stdin.close()
        reader.wait(timeout=30)
        node.destroy_node()
        rclpy.try_shutdown()
    if args.markdown:
        print(markdown(rows))


def _cell(row: dict[str, Any], what: str, mode: str) -> str:
    stats = row.get(what, {}).get(mode)
    return f'{stats["median_us"]:.1f} ({stats["cpu_us"]:.1f})' if stats else '-'


def _cost(row: dict[str, Any], what: str, mode: str) -> float:
    """Median [us] of ``what`` in ``mode``, the typed figure where there is no wire path."""
    stats = row.get(what, {})
    chosen = stats.get(mode) or stats.get('typed') or {}
    if what == 'publish':  # a publication includes building its message
        chosen_build = row['build'].get(mode) or row['build']['typed']
        return float(chosen.get('median_us', 0.0)) + float(chosen_build['median_us'])
    return float(chosen.get('median_us', 0.0))


def markdown(rows: list[dict[str, Any]]) -> str:
    """Medians (CPU means) per message [us], and the cost of one step per process."""
    lines = [
        '| message | readers | build typed | build wire | publish typed | publish wire '
        '| take typed | take wire |',
        '|---|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        lines.append(
            f'| {r["message"]} | {r["readers"]} | {_cell(r, "build", "typed")} '
            f'| {_cell(r, "build", "wire")} | {_cell(r, "publish", "typed")} '
            f'| {_cell(r, "publish", "wire")} | {_cell(r, "take", "typed")} '
            f'| {_cell(r, "take", "wire")} |'
        )
    by = {r['message']: r for r in rows}
    lines += ['', '| process (paper case, one lockstep step) | typed [us] | wire [us] |',
              '|---|---|---|']  # fmt: skip
    totals: dict[str, dict[str, float]] = {}
    for process, name, what, count in PER_STEP:
        for mode in ('typed', 'wire'):
            cost = _cost(by[name], what, mode) if name in by else 0.0
            totals.setdefault(process, {'typed': 0.0, 'wire': 0.0})[mode] += count * cost
    for process, t in totals.items():
        lines.append(f'| {process} | {t["typed"]:.0f} | {t["wire"]:.0f} |')
    return '\n'.join(lines)


if __name__ == '__main__':
    main()
