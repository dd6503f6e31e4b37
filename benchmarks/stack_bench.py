"""One run of the real stack, measured: speed, CPU per step per node, real-time pacing, errors.

Starts a whole stack (virtual centre, one controller per robot, the simulator; no recorder)
through the launcher of a source tree (``--tree``, default this one: its scripts/env.sh is
sourced in a clean environment, so another checkout's stack can be measured beside this
one's), in lockstep (as fast as possible) or in real time, optionally beside a one-core CPU
hog (``--hog``: a Python busy loop started before the stack and killed after it), lets the
run finish and prints one JSON line:

* from the simulator's summary (summary.json): steps, wall time, steps/s, real-time factor;
  real time: deadline misses and their rate, the step period (p50, p99, max), how late the
  steps were ticked and taken, and (summary format 2) the latency of each hop;
* CPU ms per step of every node (utime + stime from /proc between the start of the run and
  the simulator's "run complete" line, over the steps of the run);
* with ``--rt-priority N`` the nodes run real time with SCHED_FIFO N (FORMATION_RT_PRIORITY,
  formation_ctrl.ros.scheduling; a baseline tree without it ignores the variable);
* real time: the largest tracking error |e_i| [m] of every robot over the last
  ``--settle`` seconds (5), from its tracking_error messages, subscribed best effort 7 s
  before the end only (so that the measurement costs the stack nothing before then), and
  ``converged``: whether every error stayed below 1 cm.

usage: python benchmarks/stack_bench.py SCENARIO [--real-time] [--duration S] [--hog]
           [--rt-priority N] [--tree DIR] [--label NAME] [--settle S]
       (with scripts/env.sh sourced; uses the caller's ROS_DOMAIN_ID)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: Variables passed to the stack's clean environment (besides what its env.sh sets).
PASSED = (
    'HOME', 'LANG', 'LC_ALL', 'TERM', 'USER', 'ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE',
    'ROS_STATIC_PEERS', 'RMW_IMPLEMENTATION', 'FORMATION_EXECUTOR', 'OPENBLAS_NUM_THREADS',
    'FORMATION_RT_PRIORITY',
)  # fmt: skip
#: A converged robot's largest tracking error over the last seconds [m] (issue 10's target).
CONVERGED = 0.01
HOG = 'while True:\n    pass\n'


def cpu_seconds(pid: int) -> float | None:
    """utime + stime of process ``pid`` [s], None once it is gone."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (every thread's)."""
    out: list[int] = []
    try:
        for task in os.listdir(f'/proc/{pid}/task'):
            with open(f'/proc/{pid}/task/{task}/children') as f:
                out += [int(p) for p in f.read().split()]
    except OSError:
        pass
    return out


def node_name(pid: int) -> str:
    """sim, virtual_center or controller{i} from a node's command line ('' if neither)."""
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            args = f.read().decode(errors='replace').split('\0')
    except OSError:
        return ''
    text = ' '.join(args)
    if 'unicycle_sim' in text:
        return 'sim'
    if 'virtual_center' in text:
        return 'virtual_center'
    for arg in args:
        if arg.startswith('robot_id:='):
            return f'controller{arg.split(":=")[1]}'
    if 'controller' in text:
        return f'controller@{pid}'
    return ''


class LogWatch:
    """Reads a growing log file incrementally and says when a text has appeared."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.offset = 0
        self.text = ''

    def has(self, needle: str) -> bool:
        try:
            with open(self.path, errors='replace') as f:
                f.seek(self.offset)
                chunk = f.read()
        except OSError:
            return False
        self.offset += len(chunk.encode())
        self.text = (self.text + chunk)[-20000:]
        return needle in self.text


@contextmanager
def cpu_hog(enabled: bool) -> Iterator[None]:
    """A one-core busy loop for the duration of the block (nothing if not ``enabled``)."""
    if not enabled:
        yield
        return
    hog = subprocess.Popen([sys.executable, '-c', HOG])
    try:
        yield
    finally:
        hog.kill()
        hog.wait()


class ErrorProbe:
    """Subscribes to /clock, and from ``start`` [s of sim time] on to every robot's tracking
    error (best effort, raw): the largest |e_i| per robot from ``since`` [s] on."""

    def __init__(self, robot_ids: tuple[int, ...], period_ns: int, start: float, since: float):
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from formation_ctrl.ros import wire
        from formation_ctrl.ros.executors import LeanExecutor
        from formation_ctrl.ros.qos import CLOCK_QOS
        from formation_msgs.msg import TrackingError

        self.rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node('bench_probe')
        self.ids = robot_ids
        self.period_ns = period_ns
        self.start_ns = round(start * 1e9)
        self.since_step = math.ceil(since * 1e9 / period_ns)
        self.largest: dict[int, float] = {}
        self.counts: dict[int, int] = dict.fromkeys(robot_ids, 0)
        self.subscribed = False
        wanted = ('robot_id', 'step', 'ex', 'ey')
        self.read = wire.TRACKING_ERROR.reader(wanted)
        # A baseline tree's TrackingError may predate the run_id field (60 bytes, not 68).
        before_run_id = [f for f in wire.TRACKING_ERROR.fields if f[0] != 'run_id']
        self.read_older = wire.CdrLayout('TrackingError before run_id', before_run_id).reader(
            wanted
        )
        self.wire_error = wire.WireError
        self.clock_read = wire.CLOCK.reader(('clock.sec', 'clock.nanosec'))
        self.types = (
            TrackingError,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT),
        )
        self.node.create_subscription(Clock, '/clock', self.clock_callback, CLOCK_QOS, raw=True)
        self.executor = LeanExecutor()
        self.executor.add_node(self.node)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.spin, daemon=True)
        self.thread.start()

    def spin(self) -> None:
        while not self.stop.is_set():
            self.executor.spin_once(timeout_sec=0.1)

    def clock_callback(self, data: bytes) -> None:
        sec, nanosec = self.clock_read(data)
        if not self.subscribed and sec * 10**9 + nanosec >= self.start_ns:
            self.subscribed = True
            msg_type, qos = self.types
            for i in self.ids:
                self.node.create_subscription(
                    msg_type, f'/robot{i}/tracking_error', self.error_callback, qos, raw=True
                )

    def error_callback(self, data: bytes) -> None:
        try:
            robot, step, ex, ey = self.read(data)
        except self.wire_error:
            robot, step, ex, ey = self.read_older(data)
        if step >= self.since_step:
            self.counts[robot] = self.counts.get(robot, 0) + 1
            self.largest[robot] = max(self.largest.get(robot, 0.0), math.hypot(ex, ey))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def _stack_env(rt_priority: int) -> dict[str, str]:
    env = {k: os.environ[k] for k in PASSED if k in os.environ}
    env['PATH'] = '/usr/local/bin:/usr/bin:/bin'
    if rt_priority:
        env['FORMATION_RT_PRIORITY'] = str(rt_priority)
    else:
        env.pop('FORMATION_RT_PRIORITY', None)
    return env


def run(args: argparse.Namespace) -> dict[str, Any]:
    from formation_ctrl.core.scenario import load_scenario

    tree = Path(args.tree).resolve()
    scenario_path = Path(args.scenario).resolve()
    scenario = load_scenario(scenario_path)
    duration = args.duration or scenario.duration
    logs = Path(tempfile.mkdtemp(prefix='stack-bench-'))
    launch = [
        'run', str(scenario_path), '--no-record', '--duration', str(duration),
        '--logs', str(logs), '--param', 'sim:progress_period:=0.0',
    ]  # fmt: skip
    if not args.real_time:
        launch.append('--lockstep')
    command = [
        'bash', '-c', 'source "$0/scripts/env.sh" && exec python -m formation_ctrl.launch "$@"',
        str(tree), *launch,
    ]  # fmt: skip
    probe = None
    if args.real_time:
        probe = ErrorProbe(
            scenario.robot_ids,
            scenario.period_ns,
            start=max(duration - args.settle - 2.0, 0.0),
            since=duration - args.settle,
        )
    sim_log = LogWatch(logs / 'sim.log')
    try:
        with cpu_hog(args.hog), open(logs / 'launcher.txt', 'wb') as out:
            launcher = subprocess.Popen(
                command,
                env=_stack_env(args.rt_priority),
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=out,
            )
            cpu0: dict[int, float] = {}
            cpu1: dict[int, float] = {}
            names: dict[int, str] = {}
            try:
                end = time.monotonic() + 300 + 5 * duration
                while launcher.poll() is None and time.monotonic() < end:
                    if not cpu0 and sim_log.has('the run starts'):
                        for pid in children(launcher.pid):
                            names[pid] = node_name(pid)
                            cpu0[pid] = cpu_seconds(pid) or 0.0
                    if cpu0 and not cpu1 and sim_log.has('run complete'):
                        cpu1 = {pid: cpu_seconds(pid) or 0.0 for pid in cpu0}
                    time.sleep(0.01)
            finally:
                if launcher.poll() is None:
                    launcher.send_signal(signal.SIGINT)
                launcher.wait(timeout=120)
    finally:
        if probe is not None:
            probe.close()
    summary_path = logs / 'summary.json'
    if launcher.returncode != 0 or not summary_path.exists() or not cpu1:
        said = (logs / 'launcher.txt').read_text(errors='replace')[-2000:]
        raise RuntimeError(
            f'the run failed (launcher exit {launcher.returncode}); logs in {logs}\n{said}'
        )
    summary = json.loads(summary_path.read_text())
    steps = summary['steps']
    by_node = {
        names[pid]: round(1000 * (cpu1[pid] - cpu0[pid]) / max(steps, 1), 3)
        for pid in cpu0
        if names[pid]
    }
    row: dict[str, Any] = {
        'benchmark': 'stack_realtime' if args.real_time else 'stack_lockstep',
        'label': args.label or ('this tree' if tree == ROOT else str(tree)),
        'scenario': scenario.name,
        'robots': len(scenario.robot_ids),
        'hog': bool(args.hog),
        'scheduling': f'SCHED_FIFO {args.rt_priority}' if args.rt_priority else 'normal',
        'duration': duration,
        'steps': steps,
        'seconds': round(summary['wall_time'], 3),
        'steps_per_s': round(summary['steps_per_second'], 1),
        'real_time_factor': round(summary['real_time_factor'], 4),
        'cpu_ms_per_step': round(sum(by_node.values()), 3),
        'cpu_ms_per_step_by_node': dict(sorted(by_node.items())),
        'load_before': os.getloadavg()[0],
    }
    if args.real_time:
        row['deadline_misses'] = summary['deadline_misses']
        row['robot_steps'] = summary['robot_steps']
        row['miss_rate'] = summary['deadline_misses'] / max(summary['robot_steps'], 1)
        row['period_ms'] = summary['period_ms']
        for key in ('tick_lateness_ms', 'step_delay_ms'):
            row[key] = summary.get(key)
    row['hop_latency_ms'] = summary.get('hop_latency_ms')
    if probe is not None:
        row['final_error_m'] = {i: probe.largest.get(i) for i in scenario.robot_ids}
        row['error_samples'] = probe.counts
        row['converged'] = all(
            probe.largest.get(i) is not None and probe.largest[i] < CONVERGED
            for i in scenario.robot_ids
        )
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or '').splitlines()[0])
    parser.add_argument('scenario', type=Path)
    parser.add_argument('--real-time', action='store_true', help='real time (default lockstep)')
    parser.add_argument('--duration', type=float, default=0.0, help='[s]; 0 = the scenario')
    parser.add_argument('--hog', action='store_true', help='a one-core busy loop beside the run')
    parser.add_argument(
        '--rt-priority',
        type=int,
        default=0,
        help='real time: FORMATION_RT_PRIORITY of the nodes (SCHED_FIFO; 0 = normal scheduling)',
    )
    parser.add_argument('--tree', default=str(ROOT), help='the source tree whose stack runs')
    parser.add_argument('--label', default='', help='a name for the tree in the results')
    parser.add_argument(
        '--settle', type=float, default=5.0, help='real time: the errors over the last S [s]'
    )
    args = parser.parse_args()
    try:
        print(json.dumps(run(args)), flush=True)
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as err:
        print(f'stack_bench: {err}', file=sys.stderr)
        sys.exit(1)


if __name__ == '__main__':
    main()
