"""The transport floor of a lockstep step: a bare rclpy chain with callbacks that do no work.

One simulator process and N controller processes (path graph 1-2-...-N, or a scenario's
graph), with exactly the
hops of a lockstep step of the real stack and the same message types and QoS:
  sim --Odometry--> controller i --TrackingError--> neighbours of i --StepCommand--> sim.
The simulator starts step k+1 when every StepCommand of step k is in. Prints one JSON line:
steps per second and CPU seconds per step summed over all processes.

usage: python benchmarks/bare_chain.py [--robots N | --scenario FILE] [--steps K] [--warmup W]
       (run with scripts/env.sh sourced; uses the caller's ROS_DOMAIN_ID)
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time

import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from formation_ctrl.ros.qos import STACK_QOS
from formation_msgs.msg import StepCommand, TrackingError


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


class BareController(Node):
    def __init__(self, i: int, neighbours: list[int]) -> None:
        super().__init__('controller', namespace=f'/robot{i}')
        self.i = i
        self.needed = set(neighbours)
        self.seen: dict[int, set[int]] = {}
        self.own: set[int] = set()
        self.error_pub = self.create_publisher(
            TrackingError, f'/robot{i}/tracking_error', STACK_QOS
        )
        self.cmd_pub = self.create_publisher(StepCommand, f'/robot{i}/step_cmd', STACK_QOS)
        self.create_subscription(Odometry, f'/robot{i}/odom', self.odom_callback, STACK_QOS)
        for j in self.needed:
            self.create_subscription(
                TrackingError, f'/robot{j}/tracking_error', self.neighbour_callback, STACK_QOS
            )

    def odom_callback(self, msg: Odometry) -> None:
        k = msg.header.stamp.sec * 1000 + msg.header.stamp.nanosec // 1_000_000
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


class BareSim(Node):
    def __init__(self, graph: dict[int, list[int]], steps: int, warmup: int) -> None:
        super().__init__('unicycle_sim')
        n = len(graph)
        self.graph = graph
        self.n = n
        self.total = steps + warmup
        self.warmup = warmup
        self.k = 0
        self.got: set[int] = set()
        self.odom_pubs = [
            self.create_publisher(Odometry, f'/robot{i}/odom', STACK_QOS) for i in range(1, n + 1)
        ]
        self.subs = [
            self.create_subscription(
                StepCommand, f'/robot{i}/step_cmd', self.cmd_callback, STACK_QOS
            )
            for i in range(1, n + 1)
        ]
        self.msgs = []
        for i in range(1, n + 1):
            m = Odometry()
            m.header.frame_id = 'world'
            m.child_frame_id = f'robot{i}/base_link'
            self.msgs.append(m)
        self.t_start = 0.0
        self.t_end = 0.0
        self.done = False

    def ready(self) -> bool:
        return (
            all(p.get_subscription_count() >= 1 for p in self.odom_pubs)
            and all(s.get_publisher_count() >= 1 for s in self.subs)
            and all(
                self.count_subscribers(f'/robot{j}/tracking_error') >= len(nb)
                for j, nb in self.graph.items()
            )
        )

    def publish_step(self) -> None:
        if self.k == self.warmup:
            self.t_start = time.perf_counter()
        sec, ms = divmod(self.k, 1000)
        for pub, m in zip(self.odom_pubs, self.msgs, strict=True):
            m.header.stamp.sec = sec
            m.header.stamp.nanosec = ms * 1_000_000
            m.pose.pose.position.x = float(self.k)
            pub.publish(m)

    def cmd_callback(self, msg: StepCommand) -> None:
        if msg.step != self.k:
            return
        self.got.add(msg.robot_id)
        if len(self.got) == self.n:
            self.got = set()
            self.k += 1
            if self.k >= self.total:
                self.t_end = time.perf_counter()
                self.done = True
                return
            self.publish_step()


def cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run_controller(i: int, neighbours: list[int]) -> None:
    rclpy.init()
    node = BareController(i, neighbours)
    parent = os.getppid()

    def orphan_check() -> None:
        if os.getppid() != parent:  # the benchmark died: do not linger
            rclpy.try_shutdown()

    node.create_timer(1.0, orphan_check)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def run(graph: dict[int, list[int]], steps: int, warmup: int) -> dict:
    n = len(graph)
    children = [
        subprocess.Popen(
            [sys.executable, __file__, '--role', 'controller', '--id', str(i),
             '--neighbours', ','.join(map(str, nb))]
        )
        for i, nb in graph.items()
    ]  # fmt: skip
    rclpy.init()
    node = BareSim(graph, steps, warmup)
    try:
        deadline = time.monotonic() + 60
        while not node.ready():
            if time.monotonic() > deadline:
                raise RuntimeError('bare chain: processes did not match within 60 s')
            rclpy.spin_once(node, timeout_sec=0.05)
        node.publish_step()
        cpu0 = None
        while not node.done:
            rclpy.spin_once(node, timeout_sec=1.0)
            if cpu0 is None and node.k >= warmup:
                cpu0 = sum(cpu_seconds(p) for p in [os.getpid(), *(c.pid for c in children)])
        cpu1 = sum(cpu_seconds(p) for p in [os.getpid(), *(c.pid for c in children)])
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for c in children:
            c.send_signal(signal.SIGINT)
        for c in children:
            try:
                c.wait(timeout=10)
            except subprocess.TimeoutExpired:
                c.kill()
                c.wait()
    elapsed = node.t_end - node.t_start
    return {
        'benchmark': 'bare_chain',
        'robots': n,
        'steps': steps,
        'seconds': round(elapsed, 3),
        'steps_per_s': round(steps / elapsed, 1),
        'cpu_ms_per_step': round(1000 * (cpu1 - (cpu0 or 0.0)) / steps, 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--robots', type=int, default=3, help='path graph of N robots')
    parser.add_argument('--scenario', help="use this scenario's robots and graph instead")
    parser.add_argument('--neighbours', default='', help=argparse.SUPPRESS)
    parser.add_argument('--steps', type=int, default=2000)
    parser.add_argument('--warmup', type=int, default=200)
    parser.add_argument('--role', choices=('sim', 'controller'), default='sim')
    parser.add_argument('--id', type=int, default=0)
    args = parser.parse_args()
    if args.role == 'controller':
        run_controller(args.id, [int(j) for j in args.neighbours.split(',') if j])
    else:
        graph = scenario_graph(args.scenario) if args.scenario else path_graph(args.robots)
        print(json.dumps(run(graph, args.steps, args.warmup)))


if __name__ == '__main__':
    main()
