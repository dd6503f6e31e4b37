"""A forger on a neighbour's topic: node ``/forger`` publishes TrackingError messages on TOPIC
that a controller must not trust, paced by the steps it sees on WATCH (a real robot's
tracking_error), until SIGINT or SIGTERM.

For each step k seen on WATCH it publishes, on TOPIC (robot ``OWNER``'s topic):

* ``wrong-robot``: every 3rd step, errors claiming robot ``CLAIM`` for steps k + 1 and k + 2
  (5 m off: used, they would move the run by metres);
* ``non-finite``: every 4th step, robot ``OWNER``'s error of step k + 1 with ex = NaN,
  ey = +inf;
* ``far-future``: once, at the first step >= 20, a burst of 200 of robot ``OWNER``'s errors of
  steps 10**9 .. 10**9 + 199;
* ``stray`` (only with ``--run-id R``, R != 0): every 5th step, robot ``OWNER``'s error of
  step k + 1 of run R, 5 m off, and a reference of step k + 1 of run R on /virtual_center,
  the virtual centre 5 m off (``stray-reference``).

At exit it prints one line ``forged <kind> <count> ...`` (messages published per kind).

usage: python forger_tracking_error.py TOPIC WATCH OWNER CLAIM [--run-id R]
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from formation_ctrl.ros import interfaces as ifc
from formation_ctrl.ros.qos import profile
from formation_msgs.msg import TrackingError, VirtualCenter

FAR = 10**9


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('topic')
    parser.add_argument('watch')
    parser.add_argument('owner', type=int)
    parser.add_argument('claim', type=int)
    parser.add_argument('--run-id', type=int, default=0)
    args = parser.parse_args()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.set())
    context = Context()
    rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node('forger', context=context)
    qos = profile(ifc.TRACKING_ERROR)
    pub = node.create_publisher(TrackingError, args.topic, qos)
    references = (
        node.create_publisher(VirtualCenter, '/virtual_center', profile(ifc.VIRTUAL_CENTER))
        if args.run_id
        else None
    )
    counts = {
        'wrong-robot': 0,
        'non-finite': 0,
        'far-future': 0,
        'stray': 0,
        'stray-reference': 0,
    }
    burst_done = False

    def send(kind: str, robot_id: int, step: int, ex: float, ey: float, run_id: int = 0) -> None:
        msg = TrackingError(robot_id=robot_id, run_id=run_id, step=step, ex=ex, ey=ey)
        msg.header.frame_id = 'world'
        pub.publish(msg)
        counts[kind] += 1

    def seen(msg: TrackingError) -> None:
        nonlocal burst_done
        k = int(msg.step)
        if k % 3 == 0:
            for s in (k + 1, k + 2):
                send('wrong-robot', args.claim, s, msg.ex + 5.0, msg.ey - 5.0)
        if k % 4 == 0:
            send('non-finite', args.owner, k + 1, math.nan, math.inf)
        if k >= 20 and not burst_done:
            burst_done = True
            for n in range(200):
                send('far-future', args.owner, FAR + n, 0.0, 0.0)
        if references is not None and k % 5 == 0:
            send('stray', args.owner, k + 1, 5.0, -5.0, run_id=args.run_id)
            ref = VirtualCenter(run_id=args.run_id, step=k + 1, x=5.0, y=5.0, dx=1.0)
            ref.header.frame_id = 'world'
            references.publish(ref)
            counts['stray-reference'] += 1

    node.create_subscription(TrackingError, args.watch, seen, qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    print(f'forger up on {args.topic}', flush=True)
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.05)
    print('forged ' + ' '.join(f'{kind} {n}' for kind, n in counts.items()), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    return 0


if __name__ == '__main__':
    sys.exit(main())
