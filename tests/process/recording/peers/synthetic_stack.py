"""A stand-in for the stack: publishes every stack topic at a known rate and count.

usage: synthetic_stack.py --robots 1,2,3 --rate HZ --steps K [--period-ms P] [--wall-stamps]
                          [--wait-subscribers N] [--manifest FILE] [--perturb-step S]

Every topic of formation_ctrl.ros.interfaces.stack_topic_table, with the QoS the table gives it
(as the stack's nodes publish them). Before the first message the peer waits until every
publisher has matched at least N subscribers (like the simulator's start-up gate). It then
publishes one step (synthetic_messages.step_messages) per 1/HZ seconds of wall time; K = 0
publishes until stopped. After K steps it writes the manifest (JSON: topic -> messages
published) and keeps running until SIGINT/SIGTERM (formation_ctrl.ros.runner).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.utilities import remove_ros_args

from formation_ctrl.ros.interfaces import stack_topic_table
from formation_ctrl.ros.qos import profile
from formation_ctrl.ros.runner import StackNode, run

sys.path.insert(0, str(Path(__file__).resolve().parent))
from synthetic_messages import step_messages, topics  # noqa: E402


class SyntheticStack(StackNode):
    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__('synthetic_stack')
        self.args = args
        self.robot_ids = tuple(int(i) for i in args.robots.split(','))
        self.period_ns = int(round(args.period_ms * 1e6))
        table = stack_topic_table(self.robot_ids)
        self.publishers_by_topic = {
            name: self.create_publisher(msg_type, name, profile(table[name]))
            for name, msg_type in topics(self.robot_ids).items()
        }
        self.counts = dict.fromkeys(self.publishers_by_topic, 0)
        self.k = 0
        self.started = False
        self.done_publishing = False
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / args.rate, self.step_callback, clock=steady)

    def matched(self) -> bool:
        return all(
            p.get_subscription_count() >= self.args.wait_subscribers
            for p in self.publishers_by_topic.values()
        )

    def step_callback(self) -> None:
        if self.done_publishing:
            return
        if not self.started:
            if not self.matched():
                return
            self.started = True
            self.get_logger().info('all publishers matched: publishing')
        wall = time.time_ns() if self.args.wall_stamps else None
        for topic, msg in step_messages(
            self.robot_ids, self.k, self.period_ns, self.args.perturb_step, wall
        ):
            self.publishers_by_topic[topic].publish(msg)
            self.counts[topic] += 1
        self.k += 1
        if self.args.steps and self.k >= self.args.steps:
            self.done_publishing = True
            if self.args.manifest:
                tmp = Path(self.args.manifest + '.tmp')
                published = {t: n for t, n in self.counts.items() if n}  # topics it used
                tmp.write_text(json.dumps({'steps': self.k, 'counts': published}))
                tmp.replace(self.args.manifest)
            self.get_logger().info(f'published {self.k} steps')


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('--robots', default='1,2,3')
    parser.add_argument('--rate', type=float, default=100.0)
    parser.add_argument('--steps', type=int, default=100)
    parser.add_argument('--period-ms', type=float, default=5.0)
    parser.add_argument('--wall-stamps', action='store_true')
    parser.add_argument('--wait-subscribers', type=int, default=1)
    parser.add_argument('--manifest', default='')
    parser.add_argument('--perturb-step', type=int, default=None)
    args = parser.parse_args(remove_ros_args(sys.argv)[1:])
    return run([lambda: SyntheticStack(args)], prog='synthetic_stack')


if __name__ == '__main__':
    sys.exit(main())
