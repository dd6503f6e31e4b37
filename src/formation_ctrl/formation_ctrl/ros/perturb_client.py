"""Command-line client of /perturb: displaces a robot of a running simulation.

usage: perturb ROBOT DX DY [DTHETA] [--timeout S] [--ros-args ...]
Prints the simulator's reply; exits 0 if the robot was displaced, 1 if the request was
rejected, 2 on bad arguments and 3 if no simulator answered within the timeout (waiting for
the service, then for the reply, each up to S seconds).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from typing import NoReturn

from rclpy.task import Future
from rclpy.utilities import remove_ros_args

from formation_ctrl.core.errors import FormationError
from formation_msgs.srv import Perturb

from . import interfaces as ifc
from .runner import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    EXIT_PARTICIPANT_MISSING,
    StackNode,
    run,
)

#: How often the client looks for the service and checks its deadline [s].
POLL = 0.05


def _parse(argv: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog='perturb.sh', description='Displace a simulated robot.')
    parser.add_argument('robot', type=int, help='robot id, 1..n')
    parser.add_argument('dx', type=float, help='displacement along x [m; world frame]')
    parser.add_argument('dy', type=float, help='displacement along y [m; world frame]')
    parser.add_argument('dtheta', type=float, nargs='?', default=0.0, help='heading change [rad]')
    parser.add_argument('--timeout', type=float, default=10.0, help='wait for the service [s]')
    return parser.parse_args(list(argv))


class PerturbClient(StackNode):
    """Sends one Perturb request, prints the reply and finishes with the exit code."""

    def __init__(self, args: argparse.Namespace) -> None:
        if args.robot < 0:
            raise FormationError(f'ROBOT={args.robot} must be a robot id (1..n)')
        super().__init__('perturb_client')
        self.request = Perturb.Request(
            robot_id=args.robot, dx=args.dx, dy=args.dy, dtheta=args.dtheta
        )
        self.timeout = float(args.timeout)
        self.client = self.create_client(Perturb, ifc.PERTURB.name)
        self.reply: Future | None = None
        self.deadline = time.monotonic() + self.timeout
        self.timer = self.create_timer(POLL, self.poll_callback)

    def poll_callback(self) -> None:
        if self.reply is None and self.client.service_is_ready():
            self.reply = self.client.call_async(self.request)
            self.reply.add_done_callback(self.reply_callback)
            self.deadline = time.monotonic() + self.timeout
        elif time.monotonic() > self.deadline:
            waited = 'reply' if self.reply is not None else f'{self.client.service_name} service'
            self._give_up(f'no {waited} within {self.timeout:g} s')

    def reply_callback(self, future: Future) -> None:
        reply = future.result()
        if reply is None:
            self._give_up('the request failed without a reply')
            return
        print(f'success={reply.success} message={reply.message!r}', flush=True)
        if reply.success:
            print(
                f'pose x={reply.x:.6f} y={reply.y:.6f} theta={reply.theta:.6f} t={reply.time:.3f}',
                flush=True,
            )
        self.finish(EXIT_OK if reply.success else EXIT_FAILED)

    def stop_requested(self, signum: int) -> None:
        self.finish(EXIT_PARTICIPANT_MISSING)

    def _give_up(self, reason: str) -> None:
        print(f'perturb: {reason}', file=sys.stderr, flush=True)
        self.finish(EXIT_PARTICIPANT_MISSING)


def main(argv: Sequence[str] | None = None) -> NoReturn:
    """``argv``: the arguments after the program name (default: the command line's)."""
    full = list(sys.argv) if argv is None else ['perturb', *argv]
    try:
        ours = remove_ros_args(full)[1:]
    except RuntimeError as err:  # rclpy's UnknownROSArgsError
        print(f'perturb: bad ROS arguments: {err}', file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)
    args = _parse(ours)
    sys.exit(run([lambda: PerturbClient(args)], prog='perturb', args=full))


if __name__ == '__main__':
    main()
