"""A smoothly saturated variant of the paper's law: bounded inputs, V non-increasing.

Derived for this project (docs/sources/bounded-law.md, checked in docs/beyond-the-paper.md),
not taken from the paper. Notation of :mod:`formation_ctrl.core.control_law`: e_i = p_i^d - p_i
[m; world], sigma_ij = e_i - e_j, theta_i^e [rad], u_i = (cos theta_i, sin theta_i), R and eta
of eqs. (7)-(8). Gains are scalars: k_i = c_xe = c_ye of robot i and k_ij = c_x = c_y of edge
i-j [1/s] (the scenario loader requires isotropic gains for this law), c_theta [1/s] and the
speed margin a_i [m/s].

* potential  U = sum_i k_i (sqrt(1 + |e_i|^2) - 1) + sum_{i<j} k_ij (sqrt(1 + |sigma_ij|^2) - 1)
* gradient   mu~_i = dU/de_i = k_i e_i / sqrt(1 + |e_i|^2) + sum_j k_ij sigma_ij / sqrt(1 +
  |sigma_ij|^2), so |mu~_i| <= M_i = k_i + sum_j k_ij whatever the errors [m/s]
* law        v_i = v_i^d + a_i tanh(u_i^T mu~_i / a_i)
             omega_i = omega_i^d + c_theta tanh(theta_i^e)
                       + v_i^d mu~_i^T R(theta_i) eta(theta_i^e)
* Lyapunov   V = U + 1/2 sum_i (theta_i^e)^2,
             dV/dt = -sum_i (u_i^T mu~_i) a_i tanh(u_i^T mu~_i / a_i)
                     - sum_i c_theta_i theta_i^e tanh(theta_i^e) <= 0
* a priori   |v_i| <= |v_i^d| + a_i, |omega_i| <= |omega_i^d| + c_theta + |v_i^d| M_i
  (|eta| <= 1), at every time; hence the bounds over a run (:func:`a_priori_bounds`).

Near zero error mu~ = mu with C = k I, a tanh(x / a) = x and c tanh(s) = c s to first order:
the linearisation, and so the sampled-data period bound, equal the paper's law with the same
(isotropic) gains. Scalar :mod:`math` per robot, like
:func:`~formation_ctrl.core.control_law.control`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_ctrl.core.control_law import Coupling, EdgeLike, RobotGains, eta_scalar
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.trajectory import DesiredState, VectorLike

__all__ = [
    'APrioriBounds',
    'a_priori_bounds',
    'all_bounded_mu',
    'bounded_control',
    'bounded_lyapunov',
    'bounded_lyapunov_rate',
    'bounded_mu',
    'bounded_share',
    'gradient_bound',
]

Vector = NDArray[np.float64]


def _unit(x: float, y: float) -> float:
    """1 / sqrt(1 + x^2 + y^2)."""
    return 1.0 / math.sqrt(1.0 + x * x + y * y)


def bounded_mu(
    e_i: VectorLike,
    neighbour_errors: Mapping[int, VectorLike],
    gains: RobotGains,
    couplings: Sequence[Coupling],
) -> Vector:
    """mu~_i [m/s], shape (2,), from ``e_i (2,)`` and each neighbour's error ``(2,)`` [m].

    k_i = ``gains.c_xe`` and k_ij = ``coupling.c_x`` (isotropic gains). A missing neighbour is
    a :class:`FormationError`; extra entries are ignored.
    """
    ex, ey = float(e_i[0]), float(e_i[1])
    scale = gains.c_xe * _unit(ex, ey)
    mx, my = scale * ex, scale * ey
    for coupling in couplings:
        try:
            other = neighbour_errors[coupling.neighbour]
        except KeyError:
            raise FormationError(
                f'bounded_mu: no tracking error of neighbour {coupling.neighbour} was given'
            ) from None
        sx, sy = ex - float(other[0]), ey - float(other[1])
        weight = coupling.c_x * _unit(sx, sy)
        mx += weight * sx
        my += weight * sy
    return np.array((mx, my))


def bounded_control(
    pose: VectorLike,
    desired: DesiredState,
    theta_e: float,
    mu_i: VectorLike,
    gains: RobotGains,
    a: float,
) -> tuple[float, float]:
    """The bounded law: ``(v [m/s], omega [rad/s])`` of one robot.

    ``pose (3,)`` (only its heading is used), ``theta_e`` [rad], ``mu_i (2,)`` from
    :func:`bounded_mu`, ``a`` the speed margin a_i > 0 [m/s].
    """
    theta = float(pose[2])
    mx, my = float(mu_i[0]), float(mu_i[1])
    c = math.cos(theta)
    s = math.sin(theta)
    eta1, eta2 = eta_scalar(theta_e)
    v = desired.v + a * math.tanh((c * mx + s * my) / a)
    coupling = mx * (c * eta1 - s * eta2) + my * (s * eta1 + c * eta2)  # mu~^T R(theta) eta
    omega = desired.omega + gains.c_theta * math.tanh(theta_e) + desired.v * coupling
    return v, omega


def bounded_share(
    e_i: VectorLike,
    theta_e: float,
    gains: RobotGains,
    couplings: Sequence[Coupling],
    neighbour_errors: Mapping[int, VectorLike],
) -> float:
    """Robot i's share of V: 1/2 theta_e^2 + k_i (sqrt(1+|e_i|^2) - 1) + 1/2 sum_j k_ij
    (sqrt(1+|sigma_ij|^2) - 1) over the neighbours in ``couplings`` (the shares sum to V)."""
    ex, ey = float(e_i[0]), float(e_i[1])
    share = 0.5 * theta_e * theta_e + gains.c_xe * math.expm1(0.5 * math.log1p(ex * ex + ey * ey))
    for c in couplings:
        other = neighbour_errors[c.neighbour]
        sx, sy = ex - float(other[0]), ey - float(other[1])
        share += 0.5 * c.c_x * math.expm1(0.5 * math.log1p(sx * sx + sy * sy))
    return share


def _columns(n: int, robot_ids: Sequence[int] | None) -> dict[int, int]:
    ids = list(range(1, n + 1)) if robot_ids is None else [int(i) for i in robot_ids]
    if len(ids) != n:
        raise FormationError(f'{len(ids)} robot ids for {n} robots')
    return {rid: col for col, rid in enumerate(ids)}


def _hump(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """sqrt(1 + x) - 1 without cancellation for small x >= 0."""
    return np.asarray(np.expm1(0.5 * np.log1p(x)), dtype=np.float64)


def all_bounded_mu(
    errors: ArrayLike,
    gains: Sequence[RobotGains],
    edges: Sequence[EdgeLike],
    *,
    robot_ids: Sequence[int] | None = None,
) -> NDArray[np.float64]:
    """mu~_i of every robot, shape (2, N), from ``errors (2, N)`` [m; world]."""
    e = np.asarray(errors, dtype=np.float64)
    col = _columns(e.shape[1], robot_ids)
    k = np.array([g.c_xe for g in gains])
    out = e * (k / np.sqrt(1.0 + e[0] ** 2 + e[1] ** 2))
    for edge in edges:
        a, b = col[edge.i], col[edge.j]
        sigma = e[:, a] - e[:, b]
        term = sigma * (edge.c_x / math.sqrt(1.0 + float(sigma @ sigma)))
        out[:, a] += term
        out[:, b] -= term
    return np.asarray(out, dtype=np.float64)


def bounded_lyapunov(
    errors: ArrayLike,
    heading_errors: ArrayLike,
    gains: Sequence[RobotGains],
    edges: Sequence[EdgeLike],
    *,
    robot_ids: Sequence[int] | None = None,
) -> float:
    """V = U + 1/2 sum_i theta_e_i^2 (see the module docstring) for ``errors (2, N)`` [m]
    and ``heading_errors (N,)`` [rad]; each undirected edge counts once."""
    e = np.asarray(errors, dtype=np.float64)
    th = np.asarray(heading_errors, dtype=np.float64)
    col = _columns(e.shape[1], robot_ids)
    k = np.array([g.c_xe for g in gains])
    total = float(0.5 * np.sum(th * th) + np.sum(k * _hump(e[0] ** 2 + e[1] ** 2)))
    for edge in edges:
        sigma = e[:, col[edge.i]] - e[:, col[edge.j]]
        total += edge.c_x * float(_hump(np.array(sigma @ sigma)))
    return total


def bounded_lyapunov_rate(
    poses: ArrayLike,
    errors: ArrayLike,
    heading_errors: ArrayLike,
    gains: Sequence[RobotGains],
    edges: Sequence[EdgeLike],
    margins: ArrayLike,
    *,
    robot_ids: Sequence[int] | None = None,
) -> float:
    """dV/dt along the closed loop with the bounded law: -sum_i (u_i^T mu~_i) a_i tanh(u_i^T
    mu~_i / a_i) - sum_i c_theta_i theta_e_i tanh(theta_e_i) (<= 0).

    ``poses (3, N)``, ``errors (2, N)``, ``heading_errors (N,)``, ``margins (N,)`` the a_i [m/s].
    """
    q = np.asarray(poses, dtype=np.float64)
    th = np.asarray(heading_errors, dtype=np.float64)
    a = np.asarray(margins, dtype=np.float64)
    m = all_bounded_mu(errors, gains, edges, robot_ids=robot_ids)
    along = np.cos(q[2]) * m[0] + np.sin(q[2]) * m[1]
    c_theta = np.array([g.c_theta for g in gains])
    return float(-np.sum(along * a * np.tanh(along / a)) - np.sum(c_theta * th * np.tanh(th)))


def gradient_bound(gains: RobotGains, couplings: Sequence[Coupling]) -> float:
    """M_i = k_i + sum_j k_ij [m/s]: |mu~_i| <= M_i for any errors."""
    return gains.c_xe + sum(c.c_x for c in couplings)


class APrioriBounds(NamedTuple):
    """Bounds of one robot's bounded-law command over a run, whatever the errors.

    ``v`` = max_t |v^d| + a [m/s]; ``omega`` = max_t (|omega^d| + M |v^d|) + c_theta [rad/s];
    ``wheel`` = max_t (|v^d| + (b/2)(|omega^d| + M |v^d|)) + a + (b/2) c_theta [m/s] (the
    bound of |v| + (b/2)|omega|; only with wheels, else nan).
    """

    v: float
    omega: float
    wheel: float


def a_priori_bounds(
    v_desired: ArrayLike,
    omega_desired: ArrayLike,
    gains: RobotGains,
    a: float,
    gradient: float,
    half_track: float | None = None,
) -> APrioriBounds:
    """The :class:`APrioriBounds` from v^d and omega^d at the run's control steps ``(K,)``.

    The maxima are taken of the sums at each time (at least as tight as the sum of the
    separate maxima of the note, and as rigorous: the bound holds at every t).
    """
    vd = np.abs(np.asarray(v_desired, dtype=np.float64))
    wd = np.abs(np.asarray(omega_desired, dtype=np.float64))
    turn = wd + gradient * vd
    v = float(np.max(vd)) + a
    omega = float(np.max(turn)) + gains.c_theta
    wheel = math.nan
    if half_track is not None:
        wheel = float(np.max(vd + half_track * turn)) + a + half_track * gains.c_theta
    return APrioriBounds(v, omega, wheel)
