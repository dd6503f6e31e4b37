"""Extra DDS participants for discovery tests: COUNT rclpy contexts (one participant each),
each with one node ``/crowd{i}/crowd`` (i = FIRST .. FIRST + COUNT - 1), idle until SIGINT or
SIGTERM. Discovery settings come from the environment (ROS_DISCOVERY_SERVER, ...).

usage: python crowd_peer.py FIRST COUNT
"""

from __future__ import annotations

import signal
import sys
import threading

import rclpy
from rclpy.context import Context


def main() -> int:
    first, count = (int(a) for a in sys.argv[1:3])
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.set())
    contexts, nodes = [], []
    for i in range(first, first + count):
        context = Context()
        rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        contexts.append(context)
        nodes.append(rclpy.create_node('crowd', namespace=f'/crowd{i}', context=context))
    print(f'crowd {first}..{first + count - 1} up', flush=True)
    stop.wait()
    for node in nodes:
        node.destroy_node()
    for context in contexts:
        rclpy.try_shutdown(context=context)
    return 0


if __name__ == '__main__':
    sys.exit(main())
