"""The transport floor of a lockstep step: a bare chain of the stack's hops doing no work.

One simulator process and one controller process per robot, each started through the node
runner (formation_ctrl.ros.runner, so the executor is FORMATION_EXECUTOR), with exactly the hops
of a lockstep step of the real stack, its message types and its QoS (ros.qos.STACK_QOS):

  sim --Odometry--> controller i --TrackingError--> neighbours of i --StepCommand--> sim

The simulator starts step k+1 when every StepCommand of step k is in. No message can be
published before its match: each controller announces itself (a StepCommand with step READY)
only once all its readers and writers have matched their peers, and the simulator publishes
step 0 only after every announcement and its own matches (the prototype of the notes stalled
because a first sample could go out before the match was complete on both ends).

For each executor and round: one JSON line (steps/s over the measured steps, CPU ms per step
of every process from /proc/<pid>/stat utime+stime over the same window); with --markdown a
table of medians per executor after them. ``--executor all`` interleaves the executors round by
round (lean, single, events, lean, ...).

usage: python benchmarks/bare_chain.py [--robots N | --scenario FILE] [--steps K] [--warmup W]
           [--executor lean|single|events|all] [--rounds R] [--markdown]
       (with scripts/env.sh sourced; uses the caller's ROS_DOMAIN_ID)
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from types import FrameType
from typing import Any

from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType

from formation_ctrl.ros import interfaces as ifc
from formation_ctrl.ros.qos import STACK_QOS
from formation_ctrl.ros.runner import (
    DEFAULT_EXECUTOR,
    EXECUTORS,
    EXIT_FAILED,
    EXIT_OK,
    EXIT_PARTICIPANT_MISSING,
    StackNode,
    run,
)
from formation_msgs.msg import StepCommand, TrackingError

#: StepCommand.step of a controller's "all my endpoints are matched" announcement.
READY = 2**64 - 1
#: A run that makes no progress for this long has lost a participant [s].
STALL = 30.0
STEADY = Clock(clock_type=ClockType.STEADY_TIME)


def path_graph(n: int) -> dict[int, list[int]]:
    """Neighbours of the path graph 1-2-...-n (the paper's topology)."""
    return {i: [j for j in (i - 1, i + 1) if 1 <= j <= n] for i in range(1, n + 1)}


def scenario_graph(path: str) -> dict[int, list[int]]:
    """Neighbours of a scenario's communication graph (links with non-zero gains)."""
    from formation_ctrl.core.scenario import load_scenario

    scenario = load_scenario(path)
    return {
        i: [c.neighbour for c in scenario.couplings(i) if c.c_x or c.c_y]
        for i in scenario.robot_ids
    }


def cpu_seconds(pid: int) -> float:
    """utime + stime of process ``pid`` [s]."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class Orphanable(StackNode):
    """Finishes (with EXIT_FAILED) when its parent process dies: a killed run leaves nothing."""

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.parent = os.getppid()
        self.create_timer(1.0, self.orphan_callback, clock=STEADY)

    def orphan_callback(self) -> None:
        if os.getppid() != self.parent:
            self.fail(EXIT_FAILED, 'the benchmark is gone: stopping')


class BareController(Orphanable):
    """Robot i: odometry -> its error to the neighbours; all errors of step k -> its command."""

    def __init__(self, i: int, neighbours: list[int], subscribers: int) -> None:
        super().__init__(ifc.CONTROLLER_NODE, namespace=f'/{ifc.robot_namespace(i)}')
        self.i = i
        self.needed = set(neighbours)
        self.subscribers = subscribers
        self.seen: dict[int, set[int]] = {}
        self.own: set[int] = set()
        self.error_pub = self.create_publisher(TrackingError, ifc.TRACKING_ERROR.name, STACK_QOS)
        self.cmd_pub = self.create_publisher(StepCommand, ifc.STEP_CMD.name, STACK_QOS)
        self.subs = [
            self.create_subscription(Odometry, ifc.ODOM.name, self.odom_callback, STACK_QOS)
        ] + [
            self.create_subscription(
                TrackingError,
                ifc.robot_topic(ifc.TRACKING_ERROR, j),
                self.neighbour_callback,
                STACK_QOS,
            )
            for j in sorted(self.needed)
        ]
        self.match_timer = self.create_timer(0.01, self.match_callback, clock=STEADY)

    def match_callback(self) -> None:
        """Announce READY once every reader and writer of this controller has matched."""
        if (
            all(s.get_publisher_count() >= 1 for s in self.subs)
            and self.error_pub.get_subscription_count() >= self.subscribers
            and self.cmd_pub.get_subscription_count() >= 1
        ):
            self.match_timer.cancel()
            self.cmd_pub.publish(StepCommand(robot_id=self.i, step=READY))

    def odom_callback(self, msg: Odometry) -> None:
        k = int(msg.pose.pose.position.x)
        self.error_pub.publish(TrackingError(robot_id=self.i, step=k))
        self.own.add(k)
        self.maybe_command(k)

    def neighbour_callback(self, msg: TrackingError) -> None:
        self.seen.setdefault(msg.step, set()).add(msg.robot_id)
        self.maybe_command(msg.step)

    def maybe_command(self, k: int) -> None:
        if k in self.own and self.seen.get(k, set()) >= self.needed:
            self.own.discard(k)
            self.seen.pop(k, None)
            self.cmd_pub.publish(StepCommand(robot_id=self.i, step=k))


class BareSim(Orphanable):
    """Publishes step k's odometry once every command of step k-1 is in; times the run."""

    def __init__(self, robots: list[int], steps: int, warmup: int, pids: list[int]) -> None:
        super().__init__(ifc.SIM_NODE)
        self.robots = robots
        self.total = steps + warmup
        self.steps = steps
        self.warmup = warmup
        self.pids = pids
        self.k = 0
        self.got: set[int] = set()
        self.announced: set[int] = set()
        self.odom_pubs = [
            self.create_publisher(Odometry, ifc.robot_topic(ifc.ODOM, i), STACK_QOS)
            for i in robots
        ]
        self.cmd_subs = [
            self.create_subscription(
                StepCommand, ifc.robot_topic(ifc.STEP_CMD, i), self.cmd_callback, STACK_QOS
            )
            for i in robots
        ]
        self.msgs = []
        for i in robots:
            m = Odometry()
            m.header.frame_id = 'world'
            m.child_frame_id = f'{ifc.robot_namespace(i)}/base_link'
            self.msgs.append(m)
        self.started = False
        self.t_start = self.t_end = 0.0
        self.cpu_start: list[float] = []
        self.cpu_end: list[float] = []
        self.last_progress = time.monotonic()
        self.gate_timer = self.create_timer(0.01, self.gate_callback, clock=STEADY)
        self.create_timer(1.0, self.stall_callback, clock=STEADY)

    def gate_callback(self) -> None:
        """Step 0 goes out once every controller announced itself and the sim has matched."""
        if (
            self.announced == set(self.robots)
            and all(p.get_subscription_count() >= 1 for p in self.odom_pubs)
            and all(s.get_publisher_count() >= 1 for s in self.cmd_subs)
        ):
            self.gate_timer.cancel()
            self.started = True
            self.publish_step()

    def stall_callback(self) -> None:
        if time.monotonic() - self.last_progress > STALL:
            missing = sorted(set(self.robots) - (self.got if self.started else self.announced))
            what = f'step {self.k}' if self.started else 'the start'
            self.fail(EXIT_PARTICIPANT_MISSING, f'no progress for {STALL} s at {what}: {missing}')

    def publish_step(self) -> None:
        if self.k == self.warmup:
            self.cpu_start = [cpu_seconds(p) for p in self.pids]
            self.t_start = time.perf_counter()
        for pub, m in zip(self.odom_pubs, self.msgs, strict=True):
            m.pose.pose.position.x = float(self.k)
            pub.publish(m)

    def cmd_callback(self, msg: StepCommand) -> None:
        if msg.step == READY:
            self.announced.add(msg.robot_id)
            self.last_progress = time.monotonic()
            return
        if msg.step != self.k:
            return
        self.got.add(msg.robot_id)
        if len(self.got) < len(self.robots):
            return
        self.got = set()
        self.k += 1
        self.last_progress = time.monotonic()
        if self.k < self.total:
            self.publish_step()
            return
        self.t_end = time.perf_counter()
        self.cpu_end = [cpu_seconds(p) for p in self.pids]
        self.finish(EXIT_OK)

    def result(self) -> dict[str, Any]:
        elapsed = self.t_end - self.t_start
        names = ['sim', *(f'controller{i}' for i in self.robots)]
        per_process = {
            name: round(1000 * (b - a) / self.steps, 3)
            for name, a, b in zip(names, self.cpu_start, self.cpu_end, strict=True)
        }
        return {
            'benchmark': 'bare_chain',
            'robots': len(self.robots),
            'steps': self.steps,
            'seconds': round(elapsed, 3),
            'steps_per_s': round(self.steps / elapsed, 1),
            'cpu_ms_per_step': round(sum(per_process.values()), 3),
            'cpu_ms_per_step_by_process': per_process,
        }


def _stop(children: list[subprocess.Popen[bytes]]) -> None:
    for child in children:
        if child.poll() is None:
            child.send_signal(signal.SIGINT)
    for child in children:
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def run_sim(graph: dict[int, list[int]], steps: int, warmup: int) -> int:
    """The simulator process: start the controllers, run the chain, print the JSON line."""
    subscribers = {i: sum(i in nb for nb in graph.values()) for i in graph}
    children = [
        subprocess.Popen(
            [sys.executable, __file__, '--role', 'controller', '--id', str(i),
             '--neighbours', ','.join(map(str, nb)), '--subscribers', str(subscribers[i])]
        )
        for i, nb in graph.items()
    ]  # fmt: skip
    nodes: list[BareSim] = []

    def make() -> BareSim:
        nodes.append(
            BareSim(list(graph), steps, warmup, [os.getpid(), *(c.pid for c in children)])
        )
        return nodes[0]

    try:
        code = run([make], prog='bare_chain sim', args=sys.argv[:1])
    finally:
        _stop(children)
    if code == EXIT_OK and nodes[0].cpu_end:
        print(json.dumps(nodes[0].result()), flush=True)
    elif code == EXIT_OK:  # a signal stopped the run
        print('bare_chain sim: stopped before the last step', file=sys.stderr)
        code = EXIT_FAILED
    return code


def run_round(kind: str, argv: list[str]) -> dict[str, Any]:
    """One measured run with executor ``kind`` (a simulator child with its controllers)."""
    env = {**os.environ, 'FORMATION_EXECUTOR': kind}
    child = subprocess.Popen(
        [sys.executable, __file__, '--role', 'sim', *argv], env=env, stdout=subprocess.PIPE
    )
    try:
        out, _ = child.communicate()
    finally:
        _stop([child])
    if child.returncode != EXIT_OK:
        raise SystemExit(f'bare_chain: the {kind} run failed (exit code {child.returncode})')
    return {**json.loads(out.decode().strip().splitlines()[-1]), 'executor': kind}


def markdown(rows: list[dict[str, Any]]) -> str:
    """Medians per executor: steps/s (and range), CPU ms per step of the sim and a controller."""
    lines = [
        '| executor | robots | rounds | steps/s median (min-max) | CPU ms/step sim '
        '| CPU ms/step per controller (mean) | CPU ms/step total |',
        '|---|---|---|---|---|---|---|',
    ]
    for kind in dict.fromkeys(r['executor'] for r in rows):
        mine = [r for r in rows if r['executor'] == kind]
        rates = [r['steps_per_s'] for r in mine]
        sim = statistics.median(r['cpu_ms_per_step_by_process']['sim'] for r in mine)
        ctrl = statistics.median(
            statistics.mean(v for k, v in r['cpu_ms_per_step_by_process'].items() if k != 'sim')
            for r in mine
        )
        total = statistics.median(r['cpu_ms_per_step'] for r in mine)
        lines.append(
            f'| {kind} | {mine[0]["robots"]} | {len(mine)} | {statistics.median(rates):.0f} '
            f'({min(rates):.0f}-{max(rates):.0f}) | {sim:.2f} | {ctrl:.2f} | {total:.2f} |'
        )
    return '\n'.join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or '').splitlines()[0])
    parser.add_argument('--robots', type=int, default=3, help='path graph of N robots')
    parser.add_argument('--scenario', help="use this scenario's robots and graph instead")
    parser.add_argument('--steps', type=int, default=2000, help='measured steps per run')
    parser.add_argument('--warmup', type=int, default=200, help='steps before the measurement')
    parser.add_argument(
        '--executor',
        choices=[*EXECUTORS, 'all'],
        default=os.environ.get('FORMATION_EXECUTOR', DEFAULT_EXECUTOR),
        help='the executor of every process, or all of them interleaved (default: the runner)',
    )
    parser.add_argument('--rounds', type=int, default=1, help='runs per executor')
    parser.add_argument('--markdown', action='store_true', help='a table of medians at the end')
    parser.add_argument('--role', choices=('bench', 'sim', 'controller'), default='bench')
    parser.add_argument('--id', type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument('--neighbours', default='', help=argparse.SUPPRESS)
    parser.add_argument('--subscribers', type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == 'controller':
        neighbours = [int(j) for j in args.neighbours.split(',') if j]
        factory = lambda: BareController(args.id, neighbours, args.subscribers)  # noqa: E731
        sys.exit(run([factory], prog='bare_chain controller', args=sys.argv[:1]))
    graph = scenario_graph(args.scenario) if args.scenario else path_graph(args.robots)
    if args.role == 'sim':
        sys.exit(run_sim(graph, args.steps, args.warmup))
    signal.signal(signal.SIGTERM, _raise_interrupt)
    kinds = list(EXECUTORS) if args.executor == 'all' else [args.executor]
    chain = ['--steps', str(args.steps), '--warmup', str(args.warmup)]
    chain += ['--scenario', args.scenario] if args.scenario else ['--robots', str(args.robots)]
    rows = []
    try:
        for _ in range(args.rounds):
            for kind in kinds:
                rows.append(run_round(kind, chain))
                print(json.dumps(rows[-1]), flush=True)
    except KeyboardInterrupt:
        sys.exit('bare_chain: interrupted')
    if args.markdown:
        print(markdown(rows))


if __name__ == '__main__':
    main()
