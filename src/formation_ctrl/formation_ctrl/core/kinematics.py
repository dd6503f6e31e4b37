"""Unicycle kinematics, eq. (1): x' = v cos th, y' = v sin th, th' = omega.

Poses are ``(x, y, theta)`` [m, m, rad; world frame], one robot ``(3,)`` or N robots ``(3, N)``;
inputs ``(v, omega)`` [m/s, rad/s]. Headings are never wrapped.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['SERIES_BELOW', 'arc_step', 'unicycle_rhs']

#: Below this |omega dt / 2| [rad] sin(a)/a is evaluated by its Taylor series.
SERIES_BELOW = 1e-4


def _sinc(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """sin(a)/a, smooth at 0 (series 1 - a^2/6 + a^4/120 for |a| < SERIES_BELOW)."""
    small = np.abs(a) < SERIES_BELOW
    safe = np.where(small, 1.0, a)
    a2 = a * a
    return np.where(small, 1.0 - a2 / 6.0 * (1.0 - a2 / 20.0), np.sin(safe) / safe)


def arc_step(pose: ArrayLike, v: ArrayLike, omega: ArrayLike, dt: float) -> NDArray[np.float64]:
    """Exact solution of eq. (1) after holding ``(v, omega)`` constant for ``dt`` [s].

    ``pose`` is ``(3,)`` or ``(3, N)``; ``v`` [m/s] and ``omega`` [rad/s] are scalars or
    ``(N,)``. The robot moves along a circular arc, written as the chord
    ``v dt sinc(omega dt / 2)`` in the direction ``theta + omega dt / 2``, which is a straight
    segment (and smooth in omega) when ``omega dt`` is tiny. Returns a new pose array of the
    same shape; the input is not modified.
    """
    q = np.asarray(pose, dtype=np.float64)
    vv = np.asarray(v, dtype=np.float64)
    ww = np.asarray(omega, dtype=np.float64)
    half = 0.5 * ww * dt
    chord = vv * dt * _sinc(half)
    direction = q[2] + half
    out = np.empty_like(q)
    out[0] = q[0] + chord * np.cos(direction)
    out[1] = q[1] + chord * np.sin(direction)
    out[2] = q[2] + ww * dt
    return out


def unicycle_rhs(pose: ArrayLike, inputs: ArrayLike) -> NDArray[np.float64]:
    """Right-hand side of eq. (1): ``(3, N)`` pose rates from ``pose (3, N)``, ``inputs (2, N)``.

    Also accepts ``pose (3,)`` with ``inputs (2,)``.
    """
    q = np.asarray(pose, dtype=np.float64)
    u = np.asarray(inputs, dtype=np.float64)
    return np.stack((u[0] * np.cos(q[2]), u[0] * np.sin(q[2]), u[1]))
