"""Desired trajectories: the virtual centre, the formation offsets and eq. (2) with derivatives.

The virtual centre (VC) has position p_vc^d(t) [m; world frame] and heading theta_vc^d(t)
[rad; world frame]. Robot i's offset l_i^d(t) [m] is given in the VC frame. Eq. (2):

    p_i^d(t) = p_vc^d(t) + R(theta_vc^d(t)) l_i^d(t).

With J = R(pi/2) (so that dR(th)/dth = R(th) J) and w = dtheta_vc/dt:

    p'  = p_vc'  + R (l' + w J l)
    p'' = p_vc'' + R (l'' + w' J l + 2 w J l' - w^2 l).

The desired heading is theta_i^d = theta_vc^d + atan2 of p' expressed in the VC frame, which is
continuous as long as that vector keeps a positive component along the VC heading (the robot
never moves backwards in the VC frame; the scenario validation checks it); v_i^d = |p'| and
omega_i^d = (p'_x p''_y - p'_y p''_x) / |p'|^2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.core.expressions import TimeFunction

__all__ = [
    'DesiredState',
    'Offset',
    'Reference',
    'SampledDesired',
    'VirtualCentre',
    'desired_state',
    'sample_desired',
]

Vector = NDArray[np.float64]
#: A (2,) or (3,) vector given as an array or a sequence of floats.
VectorLike = Sequence[float] | NDArray[np.float64]


class Reference(NamedTuple):
    """Virtual-centre state at one time (the content of the ``/virtual_center`` message).

    ``position (2,)`` [m], ``velocity (2,)`` [m/s], ``acceleration (2,)`` [m/s^2], all in the
    world frame; ``theta`` [rad], ``dtheta`` [rad/s], ``ddtheta`` [rad/s^2].
    """

    position: Vector
    velocity: Vector
    acceleration: Vector
    theta: float
    dtheta: float
    ddtheta: float


class DesiredState(NamedTuple):
    """Desired state of one robot at one time (world frame).

    ``position (2,)`` [m], ``velocity (2,)`` [m/s], ``acceleration (2,)`` [m/s^2],
    ``theta`` [rad, continuous], ``v`` = |velocity| [m/s], ``omega`` [rad/s].
    """

    position: Vector
    velocity: Vector
    acceleration: Vector
    theta: float
    v: float
    omega: float


@dataclass(frozen=True)
class VirtualCentre:
    """The virtual centre: x(t), y(t) [m; world frame] and theta(t) [rad; world frame]."""

    x: TimeFunction
    y: TimeFunction
    theta: TimeFunction

    def reference(self, t: float) -> Reference:
        """The VC state at time t [s], with exact first and second derivatives."""
        x, dx, ddx = self.x.derivatives(t)
        y, dy, ddy = self.y.derivatives(t)
        th, dth, ddth = self.theta.derivatives(t)
        return Reference(np.array((x, y)), np.array((dx, dy)), np.array((ddx, ddy)), th, dth, ddth)


@dataclass(frozen=True)
class Offset:
    """Desired offset l_i^d(t) = (x(t), y(t)) of one robot [m; virtual-centre frame]."""

    x: TimeFunction
    y: TimeFunction

    def evaluate(self, t: float) -> tuple[Vector, Vector, Vector]:
        """``(l (2,), dl (2,), ddl (2,))`` at time t [s]: [m, m/s, m/s^2; VC frame]."""
        lx, dlx, ddlx = self.x.derivatives(t)
        ly, dly, ddly = self.y.derivatives(t)
        return np.array((lx, ly)), np.array((dlx, dly)), np.array((ddlx, ddly))


def _pair(vector: VectorLike) -> tuple[float, float]:
    """The two components of a (2,) vector as floats."""
    return float(vector[0]), float(vector[1])


def desired_state(
    ref: Reference,
    l: VectorLike,  # noqa: E741 (the paper's l_i^d)
    dl: VectorLike,
    ddl: VectorLike,
) -> DesiredState:
    """Eq. (2) and its exact first and second time derivatives for one robot.

    ``ref`` is the VC state; ``l, dl, ddl (2,)`` the offset and its derivatives [m, m/s, m/s^2;
    VC frame]. Returns the :class:`DesiredState` (world frame). theta is
    ``ref.theta + atan2(w_y, w_x)`` with ``w = R(ref.theta)^T p'`` (velocity in the VC frame).
    If the desired velocity is zero, theta is ``ref.theta`` and omega is 0 (the scenario
    validation rejects such trajectories).
    """
    c = math.cos(ref.theta)
    s = math.sin(ref.theta)
    w = ref.dtheta
    dw = ref.ddtheta
    lx, ly = _pair(l)
    dlx, dly = _pair(dl)
    ddlx, ddly = _pair(ddl)
    # Velocity of the offset point in the VC frame: l' + w J l, with J (a, b) = (-b, a).
    ax = dlx - w * ly
    ay = dly + w * lx
    # Acceleration term in the VC frame: l'' + w' J l + 2 w J l' - w^2 l.
    bx = ddlx - dw * ly - 2.0 * w * dly - w * w * lx
    by = ddly + dw * lx + 2.0 * w * dlx - w * w * ly
    pcx, pcy = _pair(ref.position)
    vcx, vcy = _pair(ref.velocity)
    acx, acy = _pair(ref.acceleration)
    px = pcx + c * lx - s * ly
    py = pcy + s * lx + c * ly
    vx = vcx + c * ax - s * ay
    vy = vcy + s * ax + c * ay
    accx = acx + c * bx - s * by
    accy = acy + s * bx + c * by
    # Desired velocity expressed in the VC frame: R^T p'.
    wx = c * vx + s * vy
    wy = -s * vx + c * vy
    speed_sq = vx * vx + vy * vy
    if speed_sq > 0.0:
        theta = ref.theta + math.atan2(wy, wx)
        omega = (vx * accy - vy * accx) / speed_sq
    else:
        theta = ref.theta
        omega = 0.0
    return DesiredState(
        np.array((px, py)),
        np.array((vx, vy)),
        np.array((accx, accy)),
        theta,
        math.sqrt(speed_sq),
        omega,
    )


class SampledDesired(NamedTuple):
    """Desired states of one robot at K times (vectorised eq. (2), world frame).

    ``position, velocity, acceleration (2, K)`` [m, m/s, m/s^2]; ``theta (K,)`` [rad];
    ``v (K,)`` [m/s]; ``omega (K,)`` [rad/s]; ``relative_heading (K,)`` = theta - theta_vc [rad]
    (the atan2 in the VC frame, in (-pi, pi]); ``forward (K,)`` = component of the desired
    velocity along the VC heading [m/s].
    """

    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    theta: NDArray[np.float64]
    v: NDArray[np.float64]
    omega: NDArray[np.float64]
    relative_heading: NDArray[np.float64]
    forward: NDArray[np.float64]


def sample_desired(
    centre: VirtualCentre, offset: Offset, times: NDArray[np.float64]
) -> SampledDesired:
    """Vectorised :func:`desired_state` over ``times (K,)`` [s] (used by the validation).

    Raises :class:`~formation_ctrl.core.errors.ExpressionError` if an expression is not finite.
    """
    x, y, th = (f.sample(times) for f in (centre.x, centre.y, centre.theta))
    lx, ly = (f.sample(times) for f in (offset.x, offset.y))
    c = np.cos(th[0])
    s = np.sin(th[0])
    w, dw = th[1], th[2]
    ax = lx[1] - w * ly[0]
    ay = ly[1] + w * lx[0]
    bx = lx[2] - dw * ly[0] - 2.0 * w * ly[1] - w * w * lx[0]
    by = ly[2] + dw * lx[0] + 2.0 * w * lx[1] - w * w * ly[0]
    position = np.stack((x[0] + c * lx[0] - s * ly[0], y[0] + s * lx[0] + c * ly[0]))
    velocity = np.stack((x[1] + c * ax - s * ay, y[1] + s * ax + c * ay))
    acceleration = np.stack((x[2] + c * bx - s * by, y[2] + s * bx + c * by))
    vx, vy = velocity
    wx = c * vx + s * vy
    wy = -s * vx + c * vy
    speed_sq = vx * vx + vy * vy
    relative = np.arctan2(wy, wx)
    with np.errstate(all='ignore'):
        omega = np.where(
            speed_sq > 0.0,
            (vx * acceleration[1] - vy * acceleration[0]) / np.where(speed_sq > 0, speed_sq, 1),
            0.0,
        )
    return SampledDesired(
        position,
        velocity,
        acceleration,
        th[0] + relative,
        np.sqrt(speed_sq),
        omega,
        relative,
        wx,
    )
