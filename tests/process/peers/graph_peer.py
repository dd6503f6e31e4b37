"""A node that watches the ROS graph until it has seen every node named on its command line.

Prints ``graph: all N nodes seen`` once it has (then idles until SIGINT or SIGTERM, exit 0), or
``graph: missing ...`` after TIMEOUT seconds (exit 1). Discovery settings come from the
environment (ROS_DISCOVERY_SERVER and ROS_SUPER_CLIENT=TRUE for a super client).

usage: python graph_peer.py TIMEOUT NAME [NAME ...]   (NAME: a fully qualified node name)
"""

from __future__ import annotations

import signal
import sys
import threading
import time

import rclpy
from rclpy.signals import SignalHandlerOptions


def main() -> int:
    timeout, expected = float(sys.argv[1]), set(sys.argv[2:])
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('graph_probe')
    end = time.monotonic() + timeout
    missing = expected
    while missing and time.monotonic() < end and not stop.is_set():
        names = {ns.rstrip('/') + '/' + name for name, ns in node.get_node_names_and_namespaces()}
        missing = expected - names
        stop.wait(0.1)
    if missing:
        print(f'graph: missing {len(missing)}: {" ".join(sorted(missing)[:10])}', flush=True)
    else:
        print(f'graph: all {len(expected)} nodes seen', flush=True)
        stop.wait()
    node.destroy_node()
    rclpy.try_shutdown()
    return 1 if missing else 0


if __name__ == '__main__':
    sys.exit(main())
