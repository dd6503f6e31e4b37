"""Collision avoidance: a control barrier function (CBF) filter on one robot's own command.

**Sensing, not communication.** A robot running the filter uses the poses of the robots it
*senses* within ``sensing_radius`` [m] (a range sensor, or their published odometry standing in
for one): ``sensed`` is a sequence of ``(robot id, pose (3,))``. That is not formation
communication: the formation law still uses only the tracking errors of the robot's
communication-graph neighbours, and never another robot's pose; the filter only changes the
robot's own command, afterwards.

**The construction** (look-ahead point, reciprocal CBF; e.g. Wang, Ames and Egerstedt 2017).
For robot i with pose (x, y, theta) and u = (cos theta, sin theta), u_perp = (-sin theta,
cos theta), take the point q_i = p_i + l u at the look-ahead distance l ahead of the axle. Its
velocity q_i' = v u + l omega u_perp contains both inputs (the map (v, omega) -> q' is
invertible for l > 0), so a barrier on q has relative degree one in v *and* omega. For every
sensed robot j, with Delta = q_i - q_j and D = min_distance + 2 l,

    h_ij = |Delta|^2 - D^2,    each robot's share:  2 Delta^T q_i' >= -(gamma / 2) h_ij.

When both robots enforce their share, dh_ij/dt = 2 Delta^T (q_i' - q_j') >= -gamma h_ij, so
h_ij(t) >= h_ij(0) exp(-gamma t) >= 0: |q_i - q_j| >= D and, since |p - q| = l for each robot,
|p_i - p_j| >= D - 2 l = min_distance.

**The QP.** With z = (v, l omega) the robot solves

    minimise |z - z_0|^2 = (v - v_0)^2 + l^2 (omega - omega_0)^2
    subject to every sensed robot's constraint and the robot's limits (core.limits: the box
    |v| <= v_max, |omega| <= omega_max and the wheel diamond, all linear in z),

where (v_0, omega_0) is the law's command after the saturation (so the objective is the change
of the look-ahead point's velocity). Two variables and linear constraints: the solution is the
Euclidean projection of z_0 onto a convex polygon, found exactly (:func:`project`) by checking,
in a fixed order, z_0 itself, its projection onto each violated constraint line and every
intersection of two lines, and keeping the feasible candidate nearest to z_0 (the projection is
always one of them). No iterations and no tolerance on convergence: the result is a fixed
sequence of float operations, the same bits in every process (what lockstep = reference needs),
and a feasible command comes back unchanged bit for bit (the filter is the identity when no
constraint binds, in particular when no robot is sensed). The result goes through
:func:`~formation_ctrl.core.limits.saturate` once more, which only removes rounding.

**Feasibility and the fallback.** z = 0 (stop) satisfies every constraint with h_ij >= 0 and
every limit, so the QP can only be infeasible when some sensed pair is already closer than the
barrier (h_ij < 0: after a perturbation, a start inside the distance, a robot that does not run
the filter, or the sampling below). Then the robot stops (v = omega = 0), and the command says
so (``fallback``; the stack counts them).

**Guarantee and limits.** The guarantee above is for continuous time, every robot running the
filter with the same settings, each sensing every robot whose constraint can bind (see
:meth:`SafetySettings.binding_radius`), and the QPs feasible. In sampled data the constraint is
imposed at the sampling instants and the command held over the period: h can dip below its
bound by O(T^2) per step (gamma T <= 1 is required, smaller is better; measured in the
crossing-paths test). The filter gives no liveness: robots can slow down or stop facing each
other (the usual CBF deadlock), and while it acts the formation law's convergence and V's
monotonicity no longer hold.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.limits import Limits, saturate

__all__ = [
    'FEASIBILITY_TOLERANCE',
    'HalfPlane',
    'SafetyResult',
    'SafetySettings',
    'barrier',
    'cbf_constraints',
    'look_ahead_point',
    'min_pair_distance',
    'project',
    'safety_filter',
    'sensed_within',
]

#: Relative slack of the feasibility test of a candidate (rounding of the projections).
FEASIBILITY_TOLERANCE = 1e-9

#: A pose (x [m], y [m], theta [rad]; world): a (3,) array or a sequence of three floats.
Pose = Sequence[float] | NDArray[np.float64]
Sensed = Sequence[tuple[int, Pose]]


@dataclass(frozen=True)
class SafetySettings:
    """The fleet's safety filter (scenario key ``safety``).

    ``min_distance`` d_min [m] between robot positions; ``sensing_radius`` R [m]: a robot senses
    the robots whose positions are within R of its own; ``look_ahead`` l [m] > 0; ``gamma``
    [1/s] > 0 the barrier's decay rate.
    """

    min_distance: float
    sensing_radius: float
    look_ahead: float = 0.1
    gamma: float = 1.0

    def __post_init__(self) -> None:
        for name in ('min_distance', 'sensing_radius', 'look_ahead', 'gamma'):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise FormationError(f'SafetySettings.{name} must be a positive number: {value!r}')

    @property
    def barrier_distance(self) -> float:
        """D = d_min + 2 l [m]: the distance kept between look-ahead points."""
        return self.min_distance + 2.0 * self.look_ahead

    def point_speed_bound(self, limits: Limits) -> float:
        """The largest |q'| = sqrt(v^2 + l^2 omega^2) [m/s] within ``limits`` (inf without)."""
        return math.hypot(limits.speed_bound, self.look_ahead * limits.turn_bound)

    def binding_radius(self, limits: Limits) -> float:
        """The sensing radius [m] beyond which no robot's constraint can bind [m].

        A constraint binds only when 2 |Delta| s >= (gamma / 2)(|Delta|^2 - D^2), s the largest
        |q_i'| (:meth:`point_speed_bound`), i.e. for |Delta| <= r* = 2 s / gamma +
        sqrt(4 s^2 / gamma^2 + D^2); positions are within 2 l of look-ahead points, so with
        ``sensing_radius >= r* + 2 l`` the filter acts exactly as if every robot were sensed.
        Infinite for a robot without limits.
        """
        s = self.point_speed_bound(limits)
        if not math.isfinite(s):
            return math.inf
        a = 2.0 * s / self.gamma
        return a + math.hypot(a, self.barrier_distance) + 2.0 * self.look_ahead


class SafetyResult(NamedTuple):
    """The filtered command ``(v [m/s], omega [rad/s])``; ``filtered``: it differs from the
    input; ``fallback``: the QP was infeasible and the robot stops; ``sensed``: the number of
    constraints from sensed robots; ``margin``: the smallest h_ij [m^2] among them (inf when
    none)."""

    v: float
    omega: float
    filtered: bool
    fallback: bool
    sensed: int
    margin: float


class HalfPlane(NamedTuple):
    """The constraint ``a * z1 + b * z2 <= c`` (in the filter's z = (v, l omega))."""

    a: float
    b: float
    c: float


def look_ahead_point(pose: Pose, look_ahead: float) -> tuple[float, float]:
    """q = p + l (cos theta, sin theta) [m; world] of a pose (x, y, theta)."""
    x, y, theta = float(pose[0]), float(pose[1]), float(pose[2])
    return x + look_ahead * math.cos(theta), y + look_ahead * math.sin(theta)


def barrier(pose_i: Pose, pose_j: Pose, settings: SafetySettings) -> float:
    """h_ij = |q_i - q_j|^2 - D^2 [m^2] (>= 0: the pair is safe)."""
    qi = look_ahead_point(pose_i, settings.look_ahead)
    qj = look_ahead_point(pose_j, settings.look_ahead)
    dx, dy = qi[0] - qj[0], qi[1] - qj[1]
    return dx * dx + dy * dy - settings.barrier_distance**2


def sensed_within(
    own: Pose, others: Iterable[tuple[int, Pose]], radius: float
) -> tuple[tuple[int, NDArray[np.float64]], ...]:
    """The robots ``(id, pose (3,))`` of ``others`` whose positions are within ``radius`` [m]
    of ``own``'s (``math.hypot(dx, dy) <= radius``), sorted by id: what a robot senses."""
    x, y = float(own[0]), float(own[1])
    out = []
    for rid, pose in others:
        p = np.asarray(pose, dtype=np.float64)
        if math.hypot(float(p[0]) - x, float(p[1]) - y) <= radius:
            out.append((int(rid), p))
    return tuple(sorted(out, key=lambda item: item[0]))


def cbf_constraints(
    pose: Pose, sensed: Sensed, settings: SafetySettings
) -> tuple[list[HalfPlane], float]:
    """The sensed robots' constraints in z = (v, l omega), in id order, and the smallest h.

    Robot j gives 2 Delta^T q_i' >= -(gamma / 2) h_ij with q_i' = z1 u + z2 u_perp, written as
    ``-2 (Delta . u) z1 - 2 (Delta . u_perp) z2 <= (gamma / 2) h_ij``.
    """
    l = settings.look_ahead  # noqa: E741 (the look-ahead distance l)
    theta = float(pose[2])
    c, s = math.cos(theta), math.sin(theta)
    qx, qy = float(pose[0]) + l * c, float(pose[1]) + l * s
    d2 = settings.barrier_distance**2
    out = []
    margin = math.inf
    for _, other in sorted(sensed, key=lambda item: int(item[0])):
        ox, oy = look_ahead_point(other, l)
        dx, dy = qx - ox, qy - oy
        h = dx * dx + dy * dy - d2
        margin = min(margin, h)
        along = dx * c + dy * s
        across = -dx * s + dy * c
        out.append(HalfPlane(-2.0 * along, -2.0 * across, 0.5 * settings.gamma * h))
    return out, margin


def _limit_planes(limits: Limits, look_ahead: float) -> list[HalfPlane]:
    """The robot's limits as half-planes in z = (v, l omega) (infinite bounds left out)."""
    out = []
    if math.isfinite(limits.v_max):
        out += [HalfPlane(1.0, 0.0, limits.v_max), HalfPlane(-1.0, 0.0, limits.v_max)]
    if math.isfinite(limits.omega_max):
        bound = look_ahead * limits.omega_max
        out += [HalfPlane(0.0, 1.0, bound), HalfPlane(0.0, -1.0, bound)]
    w = limits.wheels
    if w is not None:
        k = w.half_track / look_ahead
        out += [HalfPlane(sa, sb * k, w.bound) for sa in (1.0, -1.0) for sb in (1.0, -1.0)]
    return out


def _feasible(z1: float, z2: float, planes: Sequence[HalfPlane]) -> bool:
    for p in planes:
        lhs = p.a * z1 + p.b * z2
        if not lhs <= p.c + FEASIBILITY_TOLERANCE * (abs(p.a * z1) + abs(p.b * z2) + abs(p.c)):
            return False
    return True


def project(z1: float, z2: float, planes: Sequence[HalfPlane]) -> tuple[float, float] | None:
    """The point of {z : a z1 + b z2 <= c for every plane} nearest to (z1, z2), or None when
    that set is empty (exact enumeration, see the module docstring; the input itself when it is
    feasible)."""
    if _feasible(z1, z2, planes):
        return z1, z2
    best: tuple[float, float] | None = None
    best_d = math.inf
    for p in planes:
        norm = p.a * p.a + p.b * p.b
        excess = p.a * z1 + p.b * z2 - p.c
        if norm == 0.0 or not excess > 0.0:
            continue
        t = excess / norm
        y1, y2 = z1 - t * p.a, z2 - t * p.b
        d = (y1 - z1) ** 2 + (y2 - z2) ** 2
        if d < best_d and _feasible(y1, y2, planes):
            best, best_d = (y1, y2), d
    if best is not None:
        return best
    for m, p in enumerate(planes):
        for q in planes[m + 1 :]:
            det = p.a * q.b - p.b * q.a
            scale = math.hypot(p.a, p.b) * math.hypot(q.a, q.b)
            if not abs(det) > 1e-12 * scale:
                continue
            y1 = (p.c * q.b - p.b * q.c) / det
            y2 = (p.a * q.c - p.c * q.a) / det
            d = (y1 - z1) ** 2 + (y2 - z2) ** 2
            if d < best_d and _feasible(y1, y2, planes):
                best, best_d = (y1, y2), d
    return best


def safety_filter(
    pose: Pose,
    v: float,
    omega: float,
    sensed: Sensed,
    settings: SafetySettings,
    limits: Limits,
) -> SafetyResult:
    """Robot i's command ``(v, omega)`` (inside ``limits``) filtered against the robots it
    senses, ``sensed`` = ``(id, pose (3,))`` [m, m, rad; world] (see the module docstring).

    ``pose (3,)`` is the robot's own. Without sensed robots, or when no constraint is
    violated, the command is returned unchanged (the same floats).
    """
    if not sensed:
        return SafetyResult(v, omega, False, False, 0, math.inf)
    l = settings.look_ahead  # noqa: E741 (the look-ahead distance l)
    planes, margin = cbf_constraints(pose, sensed, settings)
    count = len(planes)
    z1, z2 = float(v), l * float(omega)
    if _feasible(z1, z2, planes):
        return SafetyResult(v, omega, False, False, count, margin)
    solution = project(z1, z2, planes + _limit_planes(limits, l))
    if solution is None:
        return SafetyResult(0.0, 0.0, True, True, count, margin)
    fv, fw, _ = saturate(solution[0], solution[1] / l, limits)
    return SafetyResult(fv, fw, True, False, count, margin)


def min_pair_distance(poses: ArrayLike) -> float:
    """The smallest distance [m] between two robots of ``poses (3, N)`` (inf for N < 2)."""
    q = np.asarray(poses, dtype=np.float64)
    n = q.shape[1]
    if n < 2:
        return math.inf
    iu, ju = np.triu_indices(n, 1)
    return float(np.min(np.hypot(q[0, iu] - q[0, ju], q[1, iu] - q[1, ju])))
