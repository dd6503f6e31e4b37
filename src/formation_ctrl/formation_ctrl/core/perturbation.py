"""The range of a displacement request (the /perturb service), pure: one rule for every side.

A request names a robot by its id, an unsigned 32-bit integer ``0 < robot_id < 2**32`` (the
``uint32 robot_id`` of formation_msgs/srv/Perturb: a larger id must be refused, never wrapped
to a small one), and displaces it by ``(dx, dy)`` [m; world frame] and ``dtheta`` [rad]: finite
numbers with ``|dx|, |dy| <= MAX_SHIFT`` and ``|dtheta| <= MAX_TURN``, so that the poses, the
tracking errors and the commands computed from them stay finite. The perturb client checks a
request before sending it; the simulator checks what it receives with the same function, and
also that the turns acting on one robot at one step add up to at most ``MAX_TURN``.

Why the turn is bounded below half a turn: a controller knows its robot's heading only from
odometry quaternions, i.e. modulo 2 pi, and keeps it continuous by taking the branch nearest
its prediction from the last command. A turn of half a turn or more at once cannot be told
from its complement (4 rad looks like 4 - 2 pi), so the controller's continuous heading, and
with it theta_e and the law, would end a multiple of 2 pi away from the simulated robot's (a
lockstep run was 3.0 m off the reference after a 4 rad kick, 1.8 m after 100 rad). Any pose
is still reachable: turn by at most 3 rad per step.
"""

from __future__ import annotations

import math
import numbers
from typing import NamedTuple

from formation_ctrl.core.errors import FormationError, shorten

__all__ = [
    'MAX_ROBOT_ID',
    'MAX_SHIFT',
    'MAX_TURN',
    'Displacement',
    'PerturbationRangeError',
    'check_displacement',
    'check_robot_id',
]

#: Largest robot id: the largest ``uint32``.
MAX_ROBOT_ID = 2**32 - 1
#: Largest displacement along x or y [m] (a thousand metres: far beyond any scenario).
MAX_SHIFT = 1e3
#: Largest heading change at one step [rad]: below half a turn, with margin (module docstring).
MAX_TURN = 3.0


class PerturbationRangeError(FormationError, ValueError):
    """A displacement request is out of range; the message names the field and the value."""


class Displacement(NamedTuple):
    """A checked request: robot id [-], ``dx``, ``dy`` [m; world frame], ``dtheta`` [rad]."""

    robot_id: int
    dx: float
    dy: float
    dtheta: float


def check_robot_id(robot_id: object) -> int:
    """``robot_id`` as an int if it is an integer in ``1..MAX_ROBOT_ID``, else a
    :class:`PerturbationRangeError` naming it."""
    if isinstance(robot_id, bool) or not isinstance(robot_id, numbers.Integral):
        raise PerturbationRangeError(f'robot_id={shorten(robot_id)} is not an integer')
    value = int(robot_id)
    if not 0 < value <= MAX_ROBOT_ID:
        raise PerturbationRangeError(
            f'robot_id={shorten(value)} is not a robot id: ids are unsigned 32-bit integers '
            f'1..{MAX_ROBOT_ID}'
        )
    return value


def _number(name: str, value: object, bound: float, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise PerturbationRangeError(f'{name}={shorten(value)} is not a number')
    try:
        number = float(value)
    except OverflowError:
        raise PerturbationRangeError(f'{name}={shorten(value)} is too large for a float') from None
    if not math.isfinite(number):
        raise PerturbationRangeError(f'{name}={number!r} is not a finite number')
    if abs(number) > bound:
        raise PerturbationRangeError(
            f'{name}={number:g} is out of range: |{name}| <= {bound:g} {unit}'
        )
    return number


def check_displacement(
    robot_id: object, dx: object, dy: object, dtheta: object = 0.0
) -> Displacement:
    """The request as a :class:`Displacement` if every field is in range (module docstring);
    else a :class:`PerturbationRangeError` naming the first field out of range and its value.
    Whether the robot exists is for the simulator to say."""
    return Displacement(
        check_robot_id(robot_id),
        _number('dx', dx, MAX_SHIFT, 'm'),
        _number('dy', dy, MAX_SHIFT, 'm'),
        _number('dtheta', dtheta, MAX_TURN, 'rad'),
    )
