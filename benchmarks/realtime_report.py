"""A real-time run of a scenario, measured against the sampled-data reference.

Starts the stack in real-time mode (virtual centre, controllers, simulator; no recorder),
collects every odometry and tracking-error message in this process, and prints one JSON line:
the achieved step period (mean, p99, max, from the simulator's own report), deadline misses,
the final tracking errors, and the largest position deviation from the reference simulator
(over the whole run, and after the first seconds' transient).

usage: python benchmarks/realtime_report.py [SCENARIO] [--duration S]
       (run with scripts/env.sh sourced; uses the caller's ROS_DOMAIN_ID)
"""

from __future__ import annotations

import argparse
import json
import re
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

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario
from formation_msgs.msg import TrackingError

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / 'scripts'
PERIOD = re.compile(
    r'period mean ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms; deadline misses (\d+) of (\d+)'
)
DONE = re.compile(r'real-time factor ([\d.]+)\)')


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
    odom = {i: [] for i in scenario.robot_ids}
    errors = {i: [] for i in scenario.robot_ids}
    for i in scenario.robot_ids:
        node.create_subscription(Odometry, f'/robot{i}/odom', odom[i].append, qos, raw=True)
        node.create_subscription(
            TrackingError, f'/robot{i}/tracking_error', errors[i].append, qos, raw=True
        )
    logs = Path(tempfile.mkdtemp(prefix='realtime-report-'))
    procs = []

    def start(name: str, argv: list[str]) -> subprocess.Popen:
        with open(logs / f'{name}.log', 'wb') as log:
            proc = subprocess.Popen(
                argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
            )
        procs.append(proc)
        return proc

    try:
        start('virtual_center', [str(SCRIPTS / 'virtual_center.sh'), str(path)])
        for i in scenario.robot_ids:
            start(f'controller{i}', [str(SCRIPTS / 'controller.sh'), str(path), str(i)])
        sim = start(
            'sim',
            [str(SCRIPTS / 'sim.sh'), str(path), '--param', f'duration:={float(duration)}',
             '--param', 'wait_for_nodes:=[/realtime_report]'],
        )  # fmt: skip
        deadline = time.monotonic() + duration * 5 + 120
        while sim.poll() is None and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        expected = round(duration * 1e9 / scenario.period_ns) + 1
        end = time.monotonic() + 10
        while time.monotonic() < end and any(len(odom[i]) < expected for i in odom):
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(2)
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        node.destroy_node()
        rclpy.try_shutdown()
    log = (logs / 'sim.log').read_text()
    timing = PERIOD.search(log)
    rtf = DONE.search(log)
    if timing is None or rtf is None:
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
                'step_period_ms': {
                    'mean': float(timing.group(1)),
                    'p99': float(timing.group(2)),
                    'max': float(timing.group(3)),
                },
                'deadline_misses': int(timing.group(4)),
                'robot_steps': int(timing.group(5)),
                'real_time_factor': float(rtf.group(1)),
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
