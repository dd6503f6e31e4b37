"""The simulated robots, without ROS: poses, the commands held over a step, displacements.

Poses are ``(3, N)`` ``(x, y, theta)`` [m, m, rad; world frame, heading continuous], commands
``(2, N)`` ``(v, omega)`` [m/s, rad/s], columns in the order of ``robot_ids``. The whole fleet
moves one simulator step at a time, in both modes: over a step every robot follows the exact
arc of the command it holds (:func:`formation_ctrl.core.kinematics.arc_step`, as the
sampled-data reference simulator does). When a step is taken is decided by
:mod:`unicycle_sim.stepper`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_ctrl.core.kinematics import arc_step
from unicycle_sim.errors import PerturbationError

__all__ = ['Fleet', 'check_perturbation']


def check_perturbation(
    robot_ids: Sequence[int], robot_id: object, dx: object, dy: object, dtheta: object
) -> tuple[int, float, float, float]:
    """Validate a displacement request; return it as ``(robot_id, dx, dy, dtheta)``.

    Raises :class:`PerturbationError` naming the offending value: an unknown robot, or a
    displacement that is not a finite real number.
    """
    if isinstance(robot_id, bool) or not isinstance(robot_id, int | np.integer):
        raise PerturbationError(f'robot_id={robot_id!r} is not an integer')
    if int(robot_id) not in robot_ids:
        known = ', '.join(str(i) for i in robot_ids)
        raise PerturbationError(f'unknown robot {robot_id} (this simulation has robots {known})')
    values = []
    for name, value in (('dx', dx), ('dy', dy), ('dtheta', dtheta)):
        if isinstance(value, bool) or not isinstance(
            value, int | float | np.integer | np.floating
        ):
            raise PerturbationError(f'{name}={value!r} is not a number')
        try:
            number = float(value)
        except OverflowError:
            raise PerturbationError(f'{name}={value!r} is too large for a float') from None
        if not math.isfinite(number):
            raise PerturbationError(f'{name}={value!r} is not a finite number')
        values.append(float(value))
    return int(robot_id), values[0], values[1], values[2]


class Fleet:
    """N unicycles with held commands; ``robot_ids`` name the columns."""

    def __init__(self, robot_ids: Sequence[int], initial_poses: ArrayLike) -> None:
        poses = np.array(initial_poses, dtype=np.float64)
        if poses.shape != (3, len(robot_ids)):
            raise ValueError(f'initial_poses has shape {poses.shape}, need (3, {len(robot_ids)})')
        self.robot_ids = tuple(int(i) for i in robot_ids)
        self._column = {rid: col for col, rid in enumerate(self.robot_ids)}
        self._poses = poses
        self._commands = np.zeros((2, len(self.robot_ids)))

    def column(self, robot_id: int) -> int:
        return self._column[robot_id]

    @property
    def poses(self) -> NDArray[np.float64]:
        """A copy of the poses ``(3, N)``."""
        return self._poses.copy()

    @property
    def commands(self) -> NDArray[np.float64]:
        """A copy of the held commands ``(2, N)``."""
        return self._commands.copy()

    def pose(self, robot_id: int) -> NDArray[np.float64]:
        return self._poses[:, self._column[robot_id]].copy()

    def step(self, commands: ArrayLike, dt: float) -> None:
        """Hold ``commands (2, N)`` for dt [s] on every robot at once.

        One vectorised :func:`arc_step` over the fleet, exactly as the sampled-data reference
        simulator does it.
        """
        u = np.asarray(commands, dtype=np.float64)
        self._commands = u.copy()
        self._poses = arc_step(self._poses, u[0], u[1], dt)

    def displace(self, robot_id: int, dx: float, dy: float, dtheta: float) -> NDArray[np.float64]:
        """Displace one robot at once; return its new pose ``(3,)``."""
        col = self._column[robot_id]
        self._poses[:, col] += (dx, dy, dtheta)
        return self._poses[:, col].copy()
