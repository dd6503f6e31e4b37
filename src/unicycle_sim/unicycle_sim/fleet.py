"""The simulated robots, without ROS: poses, the commands held over a step, displacements.

Poses are ``(3, N)`` ``(x, y, theta)`` [m, m, rad; world frame, heading continuous], commands
``(2, N)`` ``(v, omega)`` [m/s, rad/s], columns in the order of ``robot_ids``. The whole fleet
moves one simulator step at a time, in both modes: over a step every robot follows the exact
arc of the command it holds (:func:`formation_ctrl.core.kinematics.arc_step`, as the
sampled-data reference simulator does). When a step is taken is decided by
:mod:`unicycle_sim.stepper`.

The state is kept as Python floats and each step computed robot by robot
(:func:`arc_step_lists`): for the few robots of a run numpy's per-call overhead made the step
a tenth of the simulator's time (docs/benchmarks.md); the arithmetic is arc_step's, operation
for operation, so the poses are the same to the last bit (tests/unit/test_sim_fleet.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_ctrl.core.kinematics import SERIES_BELOW
from formation_ctrl.core.perturbation import (
    PerturbationRangeError,
    check_displacement,
    check_robot_id,
)
from unicycle_sim.errors import PerturbationError

__all__ = ['Fleet', 'Rows', 'arc_step_lists', 'check_perturbation']

#: Values per robot, one tuple per quantity: poses ``(x, y, theta)``, commands ``(v, omega)``.
Rows = tuple[tuple[float, ...], ...]


def arc_step_lists(
    xs: Sequence[float],
    ys: Sequence[float],
    thetas: Sequence[float],
    vs: Sequence[float],
    omegas: Sequence[float],
    dt: float,
) -> tuple[list[float], list[float], list[float]]:
    """:func:`~formation_ctrl.core.kinematics.arc_step` of N robots given as columns of
    floats: the new ``(xs, ys, thetas)`` [m, m, rad] after holding ``(vs, omegas)`` for dt [s],
    computed with the same operations in the same order (so with the same result)."""
    out_x, out_y, out_theta = [], [], []
    for x, y, theta, v, omega in zip(xs, ys, thetas, vs, omegas, strict=True):
        half = 0.5 * omega * dt
        if abs(half) < SERIES_BELOW:
            a2 = half * half
            sinc = 1.0 - a2 / 6.0 * (1.0 - a2 / 20.0)
        else:
            sinc = math.sin(half) / half
        chord = v * dt * sinc
        direction = theta + half
        out_x.append(x + chord * math.cos(direction))
        out_y.append(y + chord * math.sin(direction))
        out_theta.append(theta + omega * dt)
    return out_x, out_y, out_theta


def check_perturbation(
    robot_ids: Sequence[int], robot_id: object, dx: object, dy: object, dtheta: object
) -> tuple[int, float, float, float]:
    """Validate a displacement request; return it as ``(robot_id, dx, dy, dtheta)``.

    The range is :mod:`formation_ctrl.core.perturbation`'s (the perturb client's): the robot id
    an unsigned 32-bit integer (never wrapped), then one of ``robot_ids``, then finite numbers
    with ``|dx|, |dy| <= MAX_SHIFT`` [m] and ``|dtheta| <= MAX_TURN`` [rad]. Raises
    :class:`PerturbationError` naming the first offending value.
    """
    try:
        robot = check_robot_id(robot_id)
        if robot not in robot_ids:
            known = ', '.join(str(i) for i in robot_ids)
            raise PerturbationError(f'unknown robot {robot} (this simulation has robots {known})')
        checked = check_displacement(robot, dx, dy, dtheta)
    except PerturbationRangeError as err:
        raise PerturbationError(str(err)) from err
    return checked.robot_id, checked.dx, checked.dy, checked.dtheta


class Fleet:
    """N unicycles with held commands; ``robot_ids`` name the columns."""

    def __init__(self, robot_ids: Sequence[int], initial_poses: ArrayLike) -> None:
        poses = np.array(initial_poses, dtype=np.float64)
        if poses.shape != (3, len(robot_ids)):
            raise ValueError(f'initial_poses has shape {poses.shape}, need (3, {len(robot_ids)})')
        self.robot_ids = tuple(int(i) for i in robot_ids)
        self._column = {rid: col for col, rid in enumerate(self.robot_ids)}
        self._x, self._y, self._theta = poses.tolist()
        n = len(self.robot_ids)
        self._v, self._omega = [0.0] * n, [0.0] * n

    def column(self, robot_id: int) -> int:
        return self._column[robot_id]

    @property
    def poses(self) -> NDArray[np.float64]:
        """A copy of the poses ``(3, N)``."""
        return np.array((self._x, self._y, self._theta), dtype=np.float64).reshape(3, -1)

    @property
    def commands(self) -> NDArray[np.float64]:
        """A copy of the held commands ``(2, N)``."""
        return np.array((self._v, self._omega), dtype=np.float64).reshape(2, -1)

    def pose_rows(self) -> Rows:
        """The poses as ``(xs, ys, thetas)``, each a tuple of N floats (a snapshot)."""
        return tuple(self._x), tuple(self._y), tuple(self._theta)

    def command_rows(self) -> Rows:
        """The held commands as ``(vs, omegas)``, each a tuple of N floats (a snapshot)."""
        return tuple(self._v), tuple(self._omega)

    def pose(self, robot_id: int) -> NDArray[np.float64]:
        col = self._column[robot_id]
        return np.array((self._x[col], self._y[col], self._theta[col]))

    def step(self, commands: ArrayLike, dt: float) -> None:
        """Hold ``commands (2, N)`` for dt [s] on every robot at once: each moves along its
        exact arc, as :func:`~formation_ctrl.core.kinematics.arc_step` (and the sampled-data
        reference simulator) computes it."""
        vs, omegas = np.asarray(commands, dtype=np.float64).reshape(2, -1).tolist()
        if len(vs) != len(self.robot_ids):
            raise ValueError(f'commands for {len(vs)} robots, the fleet has {len(self.robot_ids)}')
        self._v, self._omega = vs, omegas
        self._x, self._y, self._theta = arc_step_lists(
            self._x, self._y, self._theta, vs, omegas, dt
        )

    def displace(self, robot_id: int, dx: float, dy: float, dtheta: float) -> NDArray[np.float64]:
        """Displace one robot at once; return its new pose ``(3,)``."""
        col = self._column[robot_id]
        self._x[col] += dx
        self._y[col] += dy
        self._theta[col] += dtheta
        return self.pose(robot_id)
