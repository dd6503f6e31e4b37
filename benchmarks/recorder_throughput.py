"""Recorder throughput: the highest message rate the recorder writes with zero loss.

usage: python benchmarks/recorder_throughput.py [--rates R ...] [--duration S] [--topics T]
                                                [--type tracking_error|odom|mix]
                                                [--compression none|lz4] [--markdown]

For each total rate R [messages/s] (ascending; stops after the first rate with a loss or that
the publisher cannot sustain): starts a recorder process (scripts/record.sh, on a private
ROS_DOMAIN_ID, topics /robot1..T/tracking_error or /robot1..T/odom, the stack's QoS), waits
for /recorder/ready and for one warm-up message per topic, publishes from this process at R
messages/s spread over the T topics for
S seconds with formation_ctrl.ros.qos.STACK_QOS, waits until the recorder reports every
message or 2 s pass without progress, stops it with SIGINT, and counts the messages in the bag
with formation_ctrl.recording.reader. Reports per rate: the achieved publish rate, messages
published and recorded, loss, and the recorder's CPU use (user+system time over the publishing
window, in cores). The result is "zero loss up to R" for the highest such R.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import rclpy
from nav_msgs.msg import Odometry
from rclpy.node import Node
from std_msgs.msg import String

from formation_ctrl.recording.reader import open_bag
from formation_ctrl.ros.qos import LATCHED_QOS, STACK_QOS
from formation_msgs.msg import TrackingError

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Result:
    rate: float
    achieved: float
    published: int
    recorded: int
    cpu: float

    @property
    def lost(self) -> int:
        return self.published - self.recorded


def _cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _message(kind: str, robot: int, k: int) -> object:
    if kind == 'odom':
        msg = Odometry()
        msg.header.frame_id = 'world'
        msg.child_frame_id = f'robot{robot}/base_link'
        msg.pose.pose.position.x = 0.001 * k
    else:
        msg = TrackingError(robot_id=robot, step=k, ex=0.001 * k)
        msg.header.frame_id = 'world'
    msg.header.stamp.sec = k // 1000
    msg.header.stamp.nanosec = (k % 1000) * 1_000_000
    return msg


def run_rate(node: Node, rate: float, args: argparse.Namespace, work: Path) -> Result:
    kinds = ['tracking_error', 'odom'] if args.type == 'mix' else [args.type]
    names = [
        (f'/robot{j + 1}/{kinds[j % len(kinds)]}', kinds[j % len(kinds)])
        for j in range(args.topics)
    ]
    bag = work / f'rate-{int(rate)}'
    counts: list[String] = []
    ready: list[String] = []
    subs = [
        node.create_subscription(String, '/recorder/counts', counts.append, LATCHED_QOS),
        node.create_subscription(String, '/recorder/ready', ready.append, LATCHED_QOS),
    ]
    recorder = subprocess.Popen(
        [
            str(ROOT / 'scripts' / 'record.sh'),
            *('--topics', *(n for n, _ in names)),
            *('--output', str(bag), '--compression', args.compression),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        publishers = [
            node.create_publisher(Odometry if kind == 'odom' else TrackingError, name, STACK_QOS)
            for name, kind in names
        ]
        deadline = time.monotonic() + 60
        while not (ready and all(p.get_subscription_count() >= 1 for p in publishers)):
            if time.monotonic() > deadline:
                raise RuntimeError('the recorder did not come up within 60 s')
            rclpy.spin_once(node, timeout_sec=0.05)
        messages = [
            [_message(kind, j + 1, k) for k in range(64)] for j, (_, kind) in enumerate(names)
        ]
        for j, publisher in enumerate(publishers):  # warm-up: schemas and channels get written
            publisher.publish(messages[j][0])
        warm = len(publishers)
        deadline = time.monotonic() + 30
        while not (counts and json.loads(counts[-1].data)['total'] >= warm):
            if time.monotonic() > deadline:
                raise RuntimeError('the recorder did not record the warm-up messages')
            rclpy.spin_once(node, timeout_sec=0.05)
        total = int(rate * args.duration)
        cpu0 = _cpu_seconds(recorder.pid)
        start = time.monotonic()
        sent = 0
        while sent < total:
            due = min(total, int((time.monotonic() - start) * rate) + 1)
            while sent < due:
                j = sent % len(publishers)
                publishers[j].publish(messages[j][(sent // len(publishers)) % 64])
                sent += 1
            ahead = sent / rate - (time.monotonic() - start)
            if ahead > 0.0005:
                time.sleep(ahead)
        elapsed = time.monotonic() - start
        cpu = (_cpu_seconds(recorder.pid) - cpu0) / elapsed
        last, last_change = -1, time.monotonic()
        while time.monotonic() - last_change < 2.0:
            rclpy.spin_once(node, timeout_sec=0.05)
            seen = json.loads(counts[-1].data)['total'] if counts else 0
            if seen != last:
                last, last_change = seen, time.monotonic()
            if seen >= total + warm:
                break
        os.killpg(recorder.pid, signal.SIGINT)
        recorder.wait(timeout=30)
        for p in publishers:
            node.destroy_publisher(p)
    finally:
        if recorder.poll() is None:
            os.killpg(recorder.pid, signal.SIGKILL)
            recorder.wait()
        for s in subs:
            node.destroy_subscription(s)
    recorded = open_bag(bag).message_count - warm
    return Result(rate, total / elapsed, total, recorded, cpu)


def machine() -> str:
    model = next(
        (
            line.split(':', 1)[1].strip()
            for line in Path('/proc/cpuinfo').read_text().splitlines()
            if line.startswith('model name')
        ),
        'unknown',
    )
    mem_kb = next(
        int(line.split()[1])
        for line in Path('/proc/meminfo').read_text().splitlines()
        if line.startswith('MemTotal')
    )
    return (
        f'{os.cpu_count()} CPUs (`nproc`), {model}, {mem_kb / 2**20:.1f} GiB RAM, '
        f'Python {platform.python_version()}, rclpy {version("ros-jazzy-rclpy")} '
        f'({os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")}), '
        f'load average {os.getloadavg()[0]:.2f} at the start'
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        '--rates',
        type=float,
        nargs='+',
        default=[1000, 2000, 4000, 6000, 8000, 10000, 11000, 12000, 13000, 14000, 16000],
    )
    parser.add_argument('--duration', type=float, default=5.0, help='seconds per rate')
    parser.add_argument('--topics', type=int, default=10)
    parser.add_argument('--type', choices=('tracking_error', 'odom', 'mix'), default='mix')
    parser.add_argument('--compression', choices=('none', 'lz4'), default='none')
    parser.add_argument('--markdown', action='store_true', help='print a markdown table')
    args = parser.parse_args()
    os.environ['ROS_DOMAIN_ID'] = str(150 + os.getpid() % 50)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    header = machine()
    rclpy.init()
    node = Node('recorder_benchmark')
    results: list[Result] = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for rate in sorted(args.rates):
                result = run_rate(node, rate, args, Path(tmp))
                results.append(result)
                print(
                    f'rate {rate:8.0f}/s: published {result.published} at '
                    f'{result.achieved:8.0f}/s, recorded {result.recorded}, lost {result.lost}, '
                    f'recorder CPU {result.cpu:.2f} cores',
                    file=sys.stderr,
                    flush=True,
                )
                if result.lost or result.achieved < 0.95 * rate:
                    break
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    clean = [r for r in results if r.lost == 0 and r.achieved >= 0.95 * r.rate]
    best = max((r.achieved for r in clean), default=0.0)
    if args.markdown:
        print(f'Machine: {header}.\n')
        print(
            f'Setup: {args.topics} topics ({args.type}), {args.duration:g} s per rate, '
            f'compression {args.compression}; publisher in another process.\n'
        )
        print(
            '| target [msg/s] | achieved [msg/s] | published | recorded | lost | '
            'recorder CPU [cores] |'
        )
        print('|---|---|---|---|---|---|')
        for r in results:
            print(
                f'| {r.rate:.0f} | {r.achieved:.0f} | {r.published} | {r.recorded} | '
                f'{r.lost} | {r.cpu:.2f} |'
            )
        print(f'\nZero loss up to {best:.0f} messages/s.')
    else:
        print(json.dumps({'machine': header, 'zero_loss_rate': best}))
    return 0


if __name__ == '__main__':
    sys.exit(main())
