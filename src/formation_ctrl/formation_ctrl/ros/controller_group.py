"""Several robots' controllers in one process: ``controller_group ROBOT... [--stack NS]
--ros-args ...``.

Each robot is still its own :class:`~formation_ctrl.ros.controller_node.ControllerNode`: its own
rclpy node ``<NS>/robot{i}/controller`` with its own subscriptions and publishers, and it
talks to the other robots (those of this process included) only through topics; the nodes
share the process, its DDS participant and one executor (:func:`formation_ctrl.ros.runner.run`).
A ``-p`` argument (and ``-r``) after ``--ros-args`` applies to every node of a process, so the
per-robot values are passed per node instead: the namespace (``namespace=``) and ``robot_id``
(``parameter_overrides``, which win over ``-p``); every other parameter (scenario, mode,
limits, ...) comes from the process's ``-p`` arguments and is the same for all its robots.
Do not remap ``__ns`` for a group: it would put every node in one namespace.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from . import interfaces as ifc
from .controller_node import ControllerNode
from .runner import EXIT_BAD_INPUT, StackNode, run

__all__ = ['PROG', 'factories', 'main', 'parse_group_args']

PROG = 'controller_group'


def parse_group_args(args: Sequence[str]) -> tuple[tuple[int, ...], str]:
    """``(robot ids, stack namespace)`` from the arguments before ``--ros-args``.

    Raises SystemExit (code 2, usage on stderr) on bad arguments, as argparse does.
    """
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument('robots', type=int, nargs='+', metavar='ROBOT', help='robot ids (>= 1)')
    parser.add_argument('--stack', default='/', metavar='NS', help='stack namespace')
    parsed = parser.parse_args(list(args))
    ids = tuple(parsed.robots)
    bad = [i for i in ids if i < 1]
    if bad:
        parser.error(f'robot ids must be >= 1 (got {bad[0]})')
    if len(set(ids)) != len(ids):
        parser.error(f'robot ids must be distinct (got {" ".join(map(str, ids))})')
    if not parsed.stack.startswith('/'):
        parser.error(f'--stack {parsed.stack!r}: must be an absolute namespace')
    return ids, parsed.stack


def factories(ids: Sequence[int], stack_ns: str = '/') -> list[Callable[[], StackNode]]:
    """One ControllerNode factory per robot, in ``ids`` order."""

    def factory(robot_id: int) -> Callable[[], StackNode]:
        namespace = stack_ns.rstrip('/') + '/' + ifc.robot_namespace(robot_id)
        return lambda: ControllerNode(
            namespace=namespace,
            parameter_overrides=[Parameter('robot_id', Parameter.Type.INTEGER, robot_id)],
        )

    return [factory(i) for i in ids]


def main(args: Sequence[str] | None = None) -> NoReturn:
    argv = list(sys.argv if args is None else args)
    try:
        ids, stack_ns = parse_group_args(remove_ros_args(argv)[1:])
    except SystemExit as stop:
        sys.exit(EXIT_BAD_INPUT if stop.code else 0)
    sys.exit(run(factories(ids, stack_ns), prog=PROG, args=argv))


if __name__ == '__main__':
    main()
