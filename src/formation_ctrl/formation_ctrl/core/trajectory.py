"""Desired trajectories: the virtual centre, the formation offsets and eq. (2) with derivatives.

The virtual centre (VC) has position p_vc^d(t) [m; world frame] and heading theta_vc^d(t)
[rad; world frame]. Robot i's offset l_i^d(t) [m] is given in the VC frame. Eq. (2):

    p_i^d(t) = p_vc^d(t) + R(theta_vc^d(t)) l_i^d(t).

With J = R(pi/2) (so that dR(th)/dth = R(th) J) and w = dtheta_vc/dt:

    p'  = p_vc'  + R (l' + w J l)
    p'' = p_vc'' + R (l'' + w' J l + 2 w J l' - w^2 l).

v_i^d = |p'| and omega_i^d = (p'_x p''_y - p'_y p''_x) / |p'|^2. The desired heading theta_i^d is
the angle of p' *continued without jumps along time* (no side slip): a :class:`HeadingTrack`,
built once per robot from the scenario, holds that angle unwrapped at the control-step times,
and ``theta_i^d(t)`` is ``atan2(p'_y, p'_x)`` placed on the branch (2 pi k) nearest the track's
linear interpolation at t (:meth:`HeadingTrack.angle`). It is a pure function of t and p', so
the reference simulators (at any time, in any order) and every controller (at grid times in
lockstep, at odometry stamps in real time) compute the same theta_i^d. It is defined whenever
p' stays away from zero (the scenario validation checks v_i^d >= ``min_desired_speed``); the
robot may move in any direction relative to the VC heading (backwards, sideways, a formation
rotating relative to its path).

Without a track (``heading=None``), :func:`desired_state` returns the VC-relative branch
theta_vc^d + atan2 of p' in the VC frame (in (-pi, pi] around theta_vc^d); the track starts on
that branch at t = 0, so both agree while the relative angle stays in (-pi/2, pi/2).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.expressions import TimeFunction

__all__ = [
    'DesiredState',
    'HeadingTrack',
    'Offset',
    'Reference',
    'SampledDesired',
    'VirtualCentre',
    'VelocitySampler',
    'desired_state',
    'sample_centre',
    'sample_desired',
    'unwrap_from',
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
    *,
    heading: HeadingTrack | None = None,
    t: float = 0.0,
) -> DesiredState:
    """Eq. (2) and its exact first and second time derivatives for one robot.

    ``ref`` is the VC state; ``l, dl, ddl (2,)`` the offset and its derivatives [m, m/s, m/s^2;
    VC frame]. Returns the :class:`DesiredState` (world frame). theta is
    ``heading.angle(t, atan2(p'_y, p'_x))`` (the continued angle, see the module docstring) if a
    :class:`HeadingTrack` is given, else ``ref.theta + atan2(w_y, w_x)`` with
    ``w = R(ref.theta)^T p'`` (velocity in the VC frame). If the desired velocity is zero,
    theta is the track's guide (or ``ref.theta``) and omega is 0 (the scenario validation
    rejects such trajectories).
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
    speed_sq = vx * vx + vy * vy
    if heading is not None:
        theta = heading.angle(t, math.atan2(vy, vx)) if speed_sq > 0.0 else heading.guide(t)
    elif speed_sq > 0.0:
        # Desired velocity expressed in the VC frame: R^T p'.
        theta = ref.theta + math.atan2(-s * vx + c * vy, c * vx + s * vy)
    else:
        theta = ref.theta
    omega = (vx * accy - vy * accx) / speed_sq if speed_sq > 0.0 else 0.0
    return DesiredState(
        np.array((px, py)),
        np.array((vx, vy)),
        np.array((accx, accy)),
        theta,
        math.sqrt(speed_sq),
        omega,
    )


#: Samples ``(vx, vy)`` of the desired velocity at grid steps k0..k1 (inclusive) [m/s].
VelocitySampler = Callable[[int, int], tuple[NDArray[np.float64], NDArray[np.float64]]]


class HeadingTrack:
    """The desired heading of one robot continued without jumps, as a pure function of time.

    ``headings`` [rad] holds the angle of the desired velocity at the control-step times
    t_k = step_time(k, period_ns), k = 0, 1, ..., unwrapped (consecutive samples differ by less
    than pi/4; the scenario validation checks it over [0, duration]). :meth:`guide`
    interpolates it linearly; :meth:`angle` puts an angle known modulo 2 pi on the branch
    nearest the guide: ``a + 2 pi round((guide - a) / 2 pi)``, so the result depends on the
    guide only through the chosen integer branch and is bit-for-bit the same wherever it is
    computed.

    Why this is the continuous heading: if the true heading moves by less than pi/2 within every
    grid interval, it stays within pi/2 of the interval's first sample, and the guide (between
    two samples less than pi/2 apart) within pi/2 of it too, so guide and true heading differ by
    less than pi and the nearest branch is the true one.

    Past the last sample the track grows on demand with ``extend`` (samples of the desired
    velocity further along the same grid, unwrapped from the last sample; not validated), or,
    without it, extrapolates with the last increment. Before t = 0 it extrapolates with the
    first increment.
    """

    __slots__ = ('period_ns', '_headings', '_size', '_scale', '_extend')

    def __init__(
        self,
        period_ns: int,
        headings: NDArray[np.float64],
        extend: VelocitySampler | None = None,
    ) -> None:
        values = np.array(headings, dtype=np.float64)
        if int(period_ns) < 1 or values.ndim != 1 or values.size < 2:
            raise FormationError('HeadingTrack needs period_ns >= 1 and at least two headings')
        self.period_ns = int(period_ns)
        self._headings = values
        self._size = values.size
        self._scale = 1e9 / self.period_ns
        self._extend = extend

    @classmethod
    def from_velocity(
        cls,
        period_ns: int,
        vx: NDArray[np.float64],
        vy: NDArray[np.float64],
        initial: float,
        extend: VelocitySampler | None = None,
    ) -> HeadingTrack:
        """A track from desired velocities ``(K+1,)`` [m/s; world] at grid steps 0..K.

        ``initial`` [rad] chooses the branch at t = 0 (the sample nearest to it modulo 2 pi).
        """
        return cls(period_ns, unwrap_from(np.arctan2(vy, vx), initial), extend)

    @property
    def headings(self) -> NDArray[np.float64]:
        """The unwrapped samples so far, shape ``(K+1,)`` [rad] (a read-only view)."""
        view = self._headings[: self._size]
        view.flags.writeable = False
        return view

    def _grow(self, needed: int) -> None:
        """Sample the grid up to at least step ``needed`` (needs ``extend``)."""
        if self._extend is None:
            raise FormationError('HeadingTrack cannot grow without a velocity sampler')
        last = self._size - 1
        stop = max(needed, last + max(1024, last // 2))
        vx, vy = self._extend(last, stop)
        more = unwrap_from(np.arctan2(vy, vx), float(self._headings[last]))[1:]
        if self._size + more.size > self._headings.size:
            grown = np.empty(2 * (self._size + more.size))
            grown[: self._size] = self._headings[: self._size]
            self._headings = grown
        self._headings[self._size : self._size + more.size] = more
        self._size += more.size

    def guide(self, t: float) -> float:
        """The interpolated unwrapped heading at time t [s] (any real t)."""
        x = t * self._scale
        k = max(math.floor(x), 0)
        if k > self._size - 2 and self._extend is not None:
            self._grow(k + 1)
        k = min(k, self._size - 2)
        h0 = float(self._headings[k])
        return h0 + (x - k) * (float(self._headings[k + 1]) - h0)

    def angle(self, t: float, wrapped: float) -> float:
        """``wrapped`` [rad, any branch] placed on the branch nearest :meth:`guide` at t."""
        return wrapped + math.tau * round((self.guide(t) - wrapped) / math.tau)


def unwrap_from(angles: NDArray[np.float64], initial: float) -> NDArray[np.float64]:
    """``angles (K,)`` [rad] unwrapped (jumps > pi removed) and moved by 2 pi m so that the
    first is the branch nearest ``initial`` [rad]."""
    unwrapped = np.unwrap(np.asarray(angles, dtype=np.float64))
    return unwrapped + math.tau * round((float(initial) - float(unwrapped[0])) / math.tau)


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


def sample_centre(centre: VirtualCentre, times: NDArray[np.float64]) -> NDArray[np.float64]:
    """Values and derivatives of the VC's x, y, theta at ``times (K,)``: shape ``(3, 3, K)``.

    ``[f, order, k]`` with f = x, y, theta and order 0, 1, 2 (see TimeFunction.sample).
    """
    return np.stack([f.sample(times) for f in (centre.x, centre.y, centre.theta)])


def sample_desired(
    centre: VirtualCentre,
    offset: Offset,
    times: NDArray[np.float64],
    *,
    centre_samples: NDArray[np.float64] | None = None,
) -> SampledDesired:
    """Vectorised :func:`desired_state` over ``times (K,)`` [s] (used by the validation).

    ``centre_samples`` (from :func:`sample_centre` at the same times) saves sampling the VC
    again for every robot. ``theta`` is the VC-relative branch (as :func:`desired_state`
    without a track). Raises :class:`~formation_ctrl.core.errors.ExpressionError` if an
    expression is not finite.
    """
    x, y, th = sample_centre(centre, times) if centre_samples is None else centre_samples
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
