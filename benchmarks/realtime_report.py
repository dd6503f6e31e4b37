"""A real-time run of a scenario, measured against the sampled-data reference.

Starts the stack in real-time mode through the launcher (``python -m formation_ctrl.launch
run --no-record``: virtual centre, controllers, simulator), collects every odometry and
tracking-error message in this process, and prints one JSON line: the achieved step period
(mean, p50, p99, max) and deadline misses from the simulator's end-of-run summary, the final
tracking errors, and the largest position deviation from the reference simulator (over the
whole run, and after the first seconds' transient).

usage: python benchmarks/realtime_report.py [SCENARIO] [--duration S]
       (run with scripts/env.sh sourced; uses the caller's ROS_DOMAIN_ID)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.launch.summary import read_summary
from formation_msgs.msg import TrackingError

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        'scenario', nargs='?', default=str(ROOT / 'config' / 'paper_tracking_connected.yaml')
    )
    parser.add_argument('--duration', type=float, default=0.0, help='0 = the scenario duration')
    parser.add_argument(
        '--transient', type=float, default=5.0, help='skip this much [s] for the late deviation'
    )
    args = parser.parse_args()
    path = Path(args.scenario).resolve()
    scenario = load_scenario(path)
    duration = args.duration or scenario.duration
    rclpy.init()
    node = rclpy.create_node('realtime_report')
    qos = QoSProfile(
        depth=100_000,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    odom: dict[int, list[bytes]] = {i: [] for i in scenario.robot_ids}
    errors: dict[int, list[bytes]] = {i: [] for i in scenario.robot_ids}
    for i in scenario.robot_ids:
        node.create_subscription(Odometry, f'/robot{i}/odom', odom[i].append, qos, raw=True)
        node.create_subscription(
            TrackingError, f'/robot{i}/tracking_error', errors[i].append, qos, raw=True
        )
    logs = Path(tempfile.mkdtemp(prefix='realtime-report-'))
    launcher = subprocess.Popen(
        [
            sys.executable, '-m', 'formation_ctrl.launch', 'run', str(path), '--no-record',
            '--duration', str(float(duration)), '--logs', str(logs),
            '--param', 'sim:wait_for_nodes:=[/realtime_report]',
        ],
        stdin=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + duration * 5 + 120
        while launcher.poll() is None and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        expected = round(duration * 1e9 / scenario.period_ns) + 1
        end = time.monotonic() + 10
        while time.monotonic() < end and any(len(odom[i]) < expected for i in odom):
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        if launcher.poll() is None:
            launcher.send_signal(2)
        launcher.wait(timeout=60)
        node.destroy_node()
        rclpy.try_shutdown()
    try:
        summary = read_summary(logs / 'summary.json')
    except FormationError as err:
        print(f'realtime_report: {err}', file=sys.stderr)
        sys.exit(1)
    if launcher.returncode != 0 or summary is None or summary['period_ms'] is None:
        print(f'realtime_report: the run did not complete; see {logs}', file=sys.stderr)
        sys.exit(1)
    reference = simulate_sampled(scenario, t_end=duration)
    deviation = {}
    late_deviation = {}
    final = {}
    for col, i in enumerate(scenario.robot_ids):
        msgs = [deserialize_message(b, Odometry) for b in odom[i]]
        t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs])
        xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in msgs])
        k = np.rint(t * 1e9 / scenario.period_ns).astype(int)
        dev = np.linalg.norm(xy - reference.poses[k, :2, col], axis=1)
        deviation[i] = float(dev.max())
        late_deviation[i] = float(dev[t > args.transient].max())
        last = deserialize_message(errors[i][-1], TrackingError)
        final[i] = float(np.hypot(last.ex, last.ey))
    print(
        json.dumps(
            {
                'benchmark': 'realtime_run',
                'scenario': scenario.name,
                'duration_s': duration,
                'step_period_ms': summary['period_ms'],
                'deadline_misses': summary['deadline_misses'],
                'robot_steps': summary['robot_steps'],
                'real_time_factor': summary['real_time_factor'],
                'final_error_m': final,
                'reference_final_error_m': {
                    i: float(np.linalg.norm(reference.errors[-1, :, c]))
                    for c, i in enumerate(scenario.robot_ids)
                },
                'max_deviation_from_reference_m': deviation,
                f'max_deviation_after_{args.transient:g}s_m': late_deviation,
            }
        )
    )


if __name__ == '__main__':
    main()
