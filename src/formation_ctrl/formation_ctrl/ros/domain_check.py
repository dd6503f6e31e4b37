"""Is this ROS domain free of another stack? The launcher's check before it starts anything.

usage: python -m formation_ctrl.ros.domain_check [--period S]

Two stacks on one ROS_DOMAIN_ID cross-talk: the run-id-stamped topics are filtered, but
odometry, commands, /clock and /tf carry no run id, and both runs may end with exit 0 and bags
metres off their references. This helper watches the ROS graph of its domain for up to
``--period`` seconds (a discovery period; it stops early once something is found) and prints
one line per node or service of a stack (:func:`stack_members`): the simulator, the virtual
centre, a robot's controller (``.../robot<i>/controller``), and the perturb and
change_formation services, in any namespace. Other nodes (a test probe, a viewer, ros2 CLI
daemons) do not count. Exit code 0: none found; 1: found (the lines name them); 2: bad
arguments or ROS failed to start.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from collections.abc import Iterable, Sequence

import rclpy
from rclpy.node import Node

from . import interfaces as ifc

__all__ = ['EXIT_CLEAR', 'EXIT_FOUND', 'main', 'stack_members']

EXIT_CLEAR = 0
EXIT_FOUND = 1
EXIT_BAD = 2
#: Default watch time [s] for a run by hand (the launcher passes its own,
#: formation_ctrl.launch.domain.PERIOD, with the measurements behind it).
PERIOD = 3.0
#: Granularity of the wait [s].
SLICE = 0.05
#: How long the watch goes on once a stack member showed (its other members follow) [s].
SETTLE = 1.0

_CONTROLLER = re.compile(rf'^(?:/.*)?/robot\d+/{ifc.CONTROLLER_NODE}$')
_STACK_NODES = frozenset({ifc.SIM_NODE, ifc.VIRTUAL_CENTER_NODE})
_STACK_SERVICES = {s.name: s.type_name for s in (ifc.PERTURB, ifc.CHANGE_FORMATION)}


def _full(namespace: str, name: str) -> str:
    return f'{namespace.rstrip("/")}/{name}'


def stack_members(
    nodes: Iterable[tuple[str, str]], services: Iterable[tuple[str, Sequence[str]]]
) -> list[str]:
    """``node NAME`` / ``service NAME`` lines of a stack's members among the graph's
    ``(name, namespace)`` nodes and ``(service name, types)`` services, sorted."""
    found = set()
    for name, namespace in nodes:
        full = _full(namespace, name)
        if name in _STACK_NODES or _CONTROLLER.match(full):
            found.add(f'node {full}')
    for service, types in services:
        last = service.rsplit('/', 1)[-1]
        if _STACK_SERVICES.get(last) in types:
            found.add(f'service {service}')
    return sorted(found)


def watch(node: Node, period: float) -> list[str]:
    """The stack members the graph shows within ``period`` seconds (once one shows, the
    others that show within :data:`SETTLE` seconds more, to name them all)."""
    end = time.monotonic() + period
    while True:
        rclpy.spin_once(node, timeout_sec=SLICE)
        found = stack_members(
            node.get_node_names_and_namespaces(), node.get_service_names_and_types()
        )
        now = time.monotonic()
        if found and end - now > SETTLE:
            end = now + SETTLE
        if now >= end:
            return found


def _period(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0 < value <= 60):
        raise argparse.ArgumentTypeError(f'{text!r} is not a number of seconds in (0, 60]')
    return value


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m formation_ctrl.ros.domain_check',
        description="List another stack's nodes and services on this ROS domain.",
    )
    parser.add_argument(
        '--period', type=_period, default=PERIOD, help=f'watch at most S s (default {PERIOD:g})'
    )
    args = parser.parse_args(argv)
    try:
        rclpy.init(args=['domain_check'], signal_handler_options=rclpy.SignalHandlerOptions.NO)
        node = rclpy.create_node('domain_check', start_parameter_services=False)
    except RuntimeError as err:
        print(f'domain_check: ROS did not start ({err})', file=sys.stderr)
        return EXIT_BAD
    try:
        found = watch(node, args.period)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print('\n'.join(found), flush=True)
    return EXIT_FOUND if found else EXIT_CLEAR


if __name__ == '__main__':
    sys.exit(main())
