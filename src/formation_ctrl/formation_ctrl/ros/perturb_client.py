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
from collections.abc import Sequence
from typing import NoReturn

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
from .service_client import OneShotClient, client_main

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


class PerturbClient(OneShotClient):
    """Sends one Perturb request, prints the reply and finishes with the exit code."""

    def __init__(self, args: argparse.Namespace) -> None:
        checked: Displacement = args.request
        request = Perturb.Request(
            robot_id=checked.robot_id, dx=checked.dx, dy=checked.dy, dtheta=checked.dtheta
        )
        super().__init__('perturb_client', 'perturb', Perturb, ifc.PERTURB.name, request,
                         args.timeout)  # fmt: skip

    def report(self, reply: Perturb.Response) -> None:
        print(
            f'pose x={reply.x:.6f} y={reply.y:.6f} theta={reply.theta:.6f} t={reply.time:.3f}',
            flush=True,
        )


def main(argv: Sequence[str] | None = None) -> NoReturn:
    """``argv``: the arguments after the program name (default: the command line's)."""
    client_main('perturb', argv, _parse, PerturbClient)


if __name__ == '__main__':
    main()
