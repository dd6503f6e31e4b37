"""Command-line client of /perturb: displaces a robot of a running simulation.

usage: perturb ROBOT DX DY [DTHETA] [--timeout S] [--ros-args ...]
Prints the simulator's reply; exits 0 if the robot was displaced, 1 if the request was
rejected, 2 on bad arguments and 3 if no simulator answered within the timeout (waiting for
the service, then for the reply, each up to S seconds). The arguments are checked before
anything is sent, with the simulator's rule (:mod:`formation_ctrl.core.perturbation`): ROBOT an
unsigned 32-bit id (1..4294967295, never wrapped), DX and DY finite with |DX|, |DY| <= 1000 m,
DTHETA finite with |DTHETA| <= 3 rad (below half a turn), S a positive finite number.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from typing import NoReturn

from rclpy.task import Future
from rclpy.utilities import remove_ros_args

from formation_ctrl.core.errors import shorten
from formation_ctrl.core.perturbation import (
    MAX_ROBOT_ID,
    MAX_SHIFT,
    MAX_TURN,
    Displacement,
    PerturbationRangeError,
    check_displacement,
    check_robot_id,
)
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


def _robot_id(text: str) -> int:
    """An argparse type: a robot id (decimal digits, 1..MAX_ROBOT_ID)."""
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{shorten(text)} is not a decimal integer') from None
    try:
        return check_robot_id(value)
    except PerturbationRangeError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _seconds(text: str) -> float:
    """An argparse type: a positive finite number of seconds."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'{shorten(text)} is not a positive finite number [s]')
    return value


def _parse(argv: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog='perturb.sh',
        description='Displace a simulated robot.',
        epilog=f'Ranges: ROBOT 1..{MAX_ROBOT_ID}; |DX|, |DY| <= {MAX_SHIFT:g} m; '
        f'|DTHETA| <= {MAX_TURN:g} rad; finite numbers only.',
    )
    parser.add_argument('robot', type=_robot_id, help='robot id (unsigned 32-bit, >= 1)')
    parser.add_argument('dx', type=float, help='displacement along x [m; world frame]')
    parser.add_argument('dy', type=float, help='displacement along y [m; world frame]')
    parser.add_argument('dtheta', type=float, nargs='?', default=0.0, help='heading change [rad]')
    parser.add_argument(
        '--timeout', type=_seconds, default=10.0, help='wait for the service, then the reply [s]'
    )
    args = parser.parse_args(list(argv))
    try:
        args.request = check_displacement(args.robot, args.dx, args.dy, args.dtheta)
    except PerturbationRangeError as err:
        parser.error(str(err))
    return args


class PerturbClient(StackNode):
    """Sends one Perturb request, prints the reply and finishes with the exit code."""

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__('perturb_client')
        checked: Displacement = args.request
        self.request = Perturb.Request(
            robot_id=checked.robot_id, dx=checked.dx, dy=checked.dy, dtheta=checked.dtheta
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
