"""The distributed formation-control law (7)-(8), its Lyapunov function (9) and rate (10).

For robot i with pose (x_i, y_i, theta_i) [m, m, rad; world frame] and desired state
(p_i^d, theta_i^d, v_i^d, omega_i^d):

* tracking errors (3): e_i = p_i^d - p_i [m; world frame], theta_i^e = theta_i^d - theta_i [rad];
* coordination errors (6): sigma_ij = e_i - e_j;
* mu_i = C_i^e e_i + sum_j C_ij sigma_ij [m/s] with diagonal gains C_i^e = diag(c_xe, c_ye) and
  C_ij = diag(c_x, c_y) [1/s];
* (7) v_i = v_i^d + (1 0) R(theta_i)^T mu_i [m/s];
* (8) omega_i = omega_i^d + c_theta theta_i^e + v_i^d mu_i^T R(theta_i) eta(theta_i^e) [rad/s],
  with eta(s) = ((cos s - 1)/s, sin s / s) and eta(0) = (0, 1).

The coordination law (13)-(14) is the special case C_i^e = 0. Scalar :mod:`math` is used inside
(one robot per call, as a controller node calls it each step); numpy arrays at the interfaces.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.trajectory import DesiredState, VectorLike

__all__ = [
    'ETA_SERIES_BELOW',
    'Coupling',
    'EdgeLike',
    'RobotGains',
    'all_mu',
    'control',
    'error_jacobian',
    'eta',
    'eta_scalar',
    'lyapunov',
    'lyapunov_rate',
    'mu',
    'tracking_error',
    'wrap_angle',
]

Vector = NDArray[np.float64]

#: Below this |theta_e| [rad] eta is evaluated by its Taylor series (removable singularity).
ETA_SERIES_BELOW = 1e-4


@dataclass(frozen=True)
class RobotGains:
    """Gains of one robot: C_i^e = diag(c_xe, c_ye) [1/s] and c_theta [1/s].

    Theorem 3.1 needs c_xe, c_ye > 0; the coordination law (13)-(14) has c_xe = c_ye = 0;
    c_theta > 0 always. Validated by the scenario loader.
    """

    c_xe: float
    c_ye: float
    c_theta: float


@dataclass(frozen=True)
class Coupling:
    """Coupling of a robot to one neighbour: C_ij = diag(c_x, c_y) [1/s]; symmetric C_ij = C_ji."""

    neighbour: int
    c_x: float
    c_y: float


class EdgeLike(Protocol):
    """An undirected edge i-j with gains C_ij = C_ji = diag(c_x, c_y) [1/s] (robot ids)."""

    @property
    def i(self) -> int: ...

    @property
    def j(self) -> int: ...

    @property
    def c_x(self) -> float: ...

    @property
    def c_y(self) -> float: ...


def _pair(vector: VectorLike) -> tuple[float, float]:
    """The two components of a (2,) vector as floats."""
    return float(vector[0]), float(vector[1])


def _triple(vector: VectorLike) -> tuple[float, float, float]:
    """The three components of a (3,) vector as floats."""
    return float(vector[0]), float(vector[1]), float(vector[2])


def wrap_angle(angle: float) -> float:
    """The angle [rad] wrapped into (-pi, pi]."""
    wrapped = math.remainder(angle, math.tau)
    if wrapped <= -math.pi:
        wrapped += math.tau
    return wrapped


def eta_scalar(theta_e: float) -> tuple[float, float]:
    """eta(theta_e) = ((cos s - 1)/s, sin s / s) as two floats, smooth at s = 0.

    Below |s| < ETA_SERIES_BELOW the Taylor series (-s/2 + s^3/24, 1 - s^2/6 + s^4/120) is used
    (its truncation error there is below 1e-22); above it 1 - cos s = 2 sin^2(s/2) avoids
    cancellation.
    """
    s = theta_e
    if abs(s) < ETA_SERIES_BELOW:
        s2 = s * s
        return s * (-0.5 + s2 / 24.0), 1.0 - s2 / 6.0 * (1.0 - s2 / 20.0)
    half = math.sin(0.5 * s)
    return -2.0 * half * half / s, math.sin(s) / s


def eta(theta_e: float) -> Vector:
    """eta(theta_e) as an array of shape (2,) (dimensionless); eta(0) = (0, 1)."""
    return np.array(eta_scalar(float(theta_e)))


def tracking_error(pose: VectorLike, desired: DesiredState, wrap: bool) -> tuple[Vector, float]:
    """Eq. (3): ``(e (2,) [m; world frame], theta_e [rad])`` for ``pose (3,)``.

    theta_e = theta^d - theta is a continuous real number unless ``wrap`` is True, in which
    case it is wrapped into (-pi, pi] (the scenario's ``heading_error: wrapped`` policy).
    """
    x, y, theta = _triple(pose)
    px, py = _pair(desired.position)
    e = np.array((px - x, py - y))
    theta_e = desired.theta - theta
    if wrap:
        theta_e = wrap_angle(theta_e)
    return e, theta_e


def mu(
    e_i: VectorLike,
    neighbour_errors: Mapping[int, VectorLike],
    gains: RobotGains,
    couplings: Sequence[Coupling],
) -> Vector:
    """mu_i = C_i^e e_i + sum_j C_ij (e_i - e_j) [m/s], shape (2,).

    ``e_i (2,)`` is the robot's own tracking error, ``neighbour_errors`` maps each neighbour id
    of ``couplings`` to its error ``(2,)`` [m; world frame]. A missing neighbour is a
    :class:`FormationError`; extra entries are ignored.
    """
    ex, ey = _pair(e_i)
    mx = gains.c_xe * ex
    my = gains.c_ye * ey
    for coupling in couplings:
        try:
            other = neighbour_errors[coupling.neighbour]
        except KeyError:
            raise FormationError(
                f'mu: no tracking error of neighbour {coupling.neighbour} was given'
            ) from None
        ox, oy = _pair(other)
        mx += coupling.c_x * (ex - ox)
        my += coupling.c_y * (ey - oy)
    return np.array((mx, my))


def control(
    pose: VectorLike,
    desired: DesiredState,
    theta_e: float,
    mu_i: VectorLike,
    gains: RobotGains,
) -> tuple[float, float]:
    """Eq. (7)-(8): the inputs ``(v [m/s], omega [rad/s])`` of one robot.

    ``pose (3,)`` is the robot's pose (only its heading is used: R is evaluated at the actual
    heading), ``theta_e`` [rad] its heading error, ``mu_i (2,)`` from :func:`mu`.
    """
    theta = _triple(pose)[2]
    mx, my = _pair(mu_i)
    c = math.cos(theta)
    s = math.sin(theta)
    eta1, eta2 = eta_scalar(theta_e)
    v = desired.v + c * mx + s * my
    # mu^T R(theta) eta
    coupling = mx * (c * eta1 - s * eta2) + my * (s * eta1 + c * eta2)
    omega = desired.omega + gains.c_theta * theta_e + desired.v * coupling
    return v, omega


def _columns(n: int, robot_ids: Sequence[int] | None) -> dict[int, int]:
    ids = list(range(1, n + 1)) if robot_ids is None else [int(i) for i in robot_ids]
    if len(ids) != n:
        raise FormationError(f'{len(ids)} robot ids for {n} robots')
    return {rid: col for col, rid in enumerate(ids)}


def all_mu(
    errors: ArrayLike,
    gains: Sequence[RobotGains],
    edges: Sequence[EdgeLike],
    *,
    robot_ids: Sequence[int] | None = None,
) -> NDArray[np.float64]:
    """mu_i of every robot, shape (2, N), from ``errors (2, N)`` [m; world frame].

    Column j belongs to robot ``robot_ids[j]`` (default 1..N); ``edges`` name robot ids.
    """
    e = np.asarray(errors, dtype=np.float64)
    col = _columns(e.shape[1], robot_ids)
    out = np.stack(
        (np.array([g.c_xe for g in gains]) * e[0], np.array([g.c_ye for g in gains]) * e[1])
    )
    for edge in edges:
        a, b = col[edge.i], col[edge.j]
        sigma = e[:, a] - e[:, b]
        term = np.array((edge.c_x * sigma[0], edge.c_y * sigma[1]))
        out[:, a] += term
        out[:, b] -= term
    return out


def lyapunov(
    errors: ArrayLike,
    heading_errors: ArrayLike,
    gains: Sequence[RobotGains],
    edges: Sequence[EdgeLike],
    *,
    robot_ids: Sequence[int] | None = None,
) -> float:
    """Eq. (9): V = 1/2 sum_i (theta_e^2 + e_i^T C_i^e e_i + 1/2 sum_{j != i} sigma^T C_ij sigma).

    ``errors (2, N)`` [m], ``heading_errors (N,)`` [rad]; the inner double sum runs over ordered
    pairs, so every undirected edge contributes 1/2 sigma^T C sigma once. Units: [m^2/s] mixed
    with [rad^2] exactly as in the paper (gains carry 1/s).
    """
    e = np.asarray(errors, dtype=np.float64)
    th = np.asarray(heading_errors, dtype=np.float64)
    col = _columns(e.shape[1], robot_ids)
    cx = np.array([g.c_xe for g in gains])
    cy = np.array([g.c_ye for g in gains])
    total = float(np.sum(th * th) + np.sum(cx * e[0] ** 2 + cy * e[1] ** 2))
    for edge in edges:
        sigma = e[:, col[edge.i]] - e[:, col[edge.j]]
        total += edge.c_x * sigma[0] ** 2 + edge.c_y * sigma[1] ** 2
    return 0.5 * total


def lyapunov_rate(
    poses: ArrayLike,
    errors: ArrayLike,
    heading_errors: ArrayLike,
    gains: Sequence[RobotGains],
    edges: Sequence[EdgeLike],
    *,
    robot_ids: Sequence[int] | None = None,
) -> float:
    """Right-hand side of eq. (10): dV/dt = -sum_i (u_i^T mu_i)^2 - sum_i c_theta_i theta_e_i^2.

    ``poses (3, N)``, ``errors (2, N)``, ``heading_errors (N,)``; u_i = (cos th_i, sin th_i) at
    the actual heading. Exact along the closed loop (4), (7), (8) when C_ij = C_ji.
    """
    q = np.asarray(poses, dtype=np.float64)
    th = np.asarray(heading_errors, dtype=np.float64)
    m = all_mu(errors, gains, edges, robot_ids=robot_ids)
    along = np.cos(q[2]) * m[0] + np.sin(q[2]) * m[1]
    c_theta = np.array([g.c_theta for g in gains])
    return float(-np.sum(along * along) - np.sum(c_theta * th * th))


def error_jacobian(
    headings: ArrayLike,
    speeds: ArrayLike,
    gains: Sequence[RobotGains],
    edges: Sequence[EdgeLike],
    *,
    robot_ids: Sequence[int] | None = None,
) -> NDArray[np.float64]:
    """Jacobian of the closed-loop error dynamics (4), (7), (8) at zero error.

    State order ``(e_x1, e_y1, theta_e1, e_x2, ...)``. With u_i = (cos th_i, sin th_i),
    u_i' = (-sin th_i, cos th_i), mu_i = sum_j L_ij e_j (L_ii = C_i^e + sum_j C_ij,
    L_ij = -C_ij):

        d e_i/dt       = -u_i u_i^T sum_j L_ij e_j + v_i^d u_i' theta_e_i
        d theta_e_i/dt = -v_i^d u_i'^T sum_j L_ij e_j - c_theta_i theta_e_i

    ``headings (..., N)`` [rad] and ``speeds (..., N)`` [m/s] are the desired headings and
    speeds (any leading batch shape); returns ``(..., 3N, 3N)`` [1/s].
    """
    th = np.asarray(headings, dtype=np.float64)
    vd = np.asarray(speeds, dtype=np.float64)
    n = th.shape[-1]
    col = _columns(n, robot_ids)
    lap = np.zeros((2, n, n))
    for k, g in enumerate(gains):
        lap[0, k, k] += g.c_xe
        lap[1, k, k] += g.c_ye
    for edge in edges:
        a, b = col[edge.i], col[edge.j]
        for axis, gain in ((0, edge.c_x), (1, edge.c_y)):
            lap[axis, a, a] += gain
            lap[axis, b, b] += gain
            lap[axis, a, b] -= gain
            lap[axis, b, a] -= gain
    batch = th.shape[:-1]
    u = np.stack((np.cos(th), np.sin(th)), axis=-1)  # (..., N, 2)
    u_perp = np.stack((-np.sin(th), np.cos(th)), axis=-1)
    lap_t = lap.transpose(1, 2, 0)  # [i, j, axis] = diagonal of L_ij
    blocks = np.zeros((*batch, n, 3, n, 3))
    # d e_i / d e_j = -u_i u_i^T L_ij: [i, a, j, b] = -u_ia u_ib L_ij[b]
    blocks[..., :2, :, :2] = -u[..., :, :, None, None] * (
        u[..., :, None, None, :] * lap_t[:, None, :, :]
    )
    # d theta_e_i / d e_j = -v_i^d u_i'^T L_ij: [i, j, b] = -v_i u'_ib L_ij[b]
    blocks[..., 2, :, :2] = -vd[..., :, None, None] * (u_perp[..., :, None, :] * lap_t)
    jac = blocks.reshape(*batch, 3 * n, 3 * n)
    idx = np.arange(n)
    rows = 3 * idx[:, None] + np.arange(2)  # (N, 2): e_x, e_y of robot i
    jac[..., rows, (3 * idx + 2)[:, None]] = vd[..., :, None] * u_perp  # d e_i / d theta_e_i
    c_theta = np.array([g.c_theta for g in gains], dtype=np.float64)
    jac[..., 3 * idx + 2, 3 * idx + 2] = -c_theta
    return jac
