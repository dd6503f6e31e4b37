"""The simulated robots, without ROS: poses, held commands and exact piecewise integration.

Poses are ``(3, N)`` ``(x, y, theta)`` [m, m, rad; world frame, heading continuous], commands
``(2, N)`` ``(v, omega)`` [m/s, rad/s], columns in the order of ``robot_ids``. Each robot
moves along the exact arc of its held command (:func:`formation_ctrl.core.kinematics.arc_step`); in
real-time mode every robot has its own state time, so a command that arrives between two
simulator ticks takes effect at its arrival time.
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

    def __init__(self, robot_ids: Sequence[int], initial_poses: ArrayLike, t0: float = 0.0):
        poses = np.array(initial_poses, dtype=np.float64)
        if poses.shape != (3, len(robot_ids)):
            raise ValueError(f'initial_poses has shape {poses.shape}, need (3, {len(robot_ids)})')
        self.robot_ids = tuple(int(i) for i in robot_ids)
        self._column = {rid: col for col, rid in enumerate(self.robot_ids)}
        self._poses = poses
        self._commands = np.zeros((2, len(self.robot_ids)))
        self._times = np.full(len(self.robot_ids), float(t0))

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

    def time(self, robot_id: int) -> float:
        """The time [s] robot ``robot_id``'s pose belongs to."""
        return float(self._times[self._column[robot_id]])

    def advance_robot(self, robot_id: int, t: float) -> None:
        """Move one robot along its held command up to time t [s] (no-op if already there)."""
        col = self._column[robot_id]
        dt = t - self._times[col]
        if dt > 0.0:
            self._poses[:, col] = arc_step(
                self._poses[:, col], self._commands[0, col], self._commands[1, col], dt
            )
            self._times[col] = t

    def advance_all(self, t: float) -> None:
        for rid in self.robot_ids:
            self.advance_robot(rid, t)

    def set_command(self, robot_id: int, v: float, omega: float, t: float) -> None:
        """Hold (v, omega) from time t [s] on (the robot is first moved up to t)."""
        self.advance_robot(robot_id, t)
        col = self._column[robot_id]
        self._commands[0, col] = v
        self._commands[1, col] = omega

    def step(self, commands: ArrayLike, dt: float) -> None:
        """Lockstep: hold ``commands (2, N)`` for dt [s] on every robot at once.

        One vectorised :func:`arc_step` over the fleet, exactly as the sampled-data reference
        simulator does it.
        """
        u = np.asarray(commands, dtype=np.float64)
        self._commands = u.copy()
        self._poses = arc_step(self._poses, u[0], u[1], dt)
        self._times = self._times + dt

    def set_time(self, t: float) -> None:
        """Lockstep: declare every pose to be at time t [s] (avoids drift of summed dt)."""
        self._times[:] = t

    def displace(self, robot_id: int, dx: float, dy: float, dtheta: float) -> NDArray[np.float64]:
        """Displace one robot at once; return its new pose ``(3,)``."""
        col = self._column[robot_id]
        self._poses[:, col] += (dx, dy, dtheta)
        return self._poses[:, col].copy()
