"""The control law a robot runs, selected per scenario: the paper's (7)-(8) or the bounded one.

One robot's step is the same sequence of pure calls in a controller node
(:meth:`~formation_ctrl.core.controller_core.RobotController.command`) and in the reference
simulators (:mod:`formation_ctrl.core.reference`)::

    mu_i = law_mu(law, e_i, neighbour_errors, gains, couplings)
    v_law, omega_law = law_control(law, pose_i, desired_i, theta_e_i, mu_i, gains)
    v, omega, acted = saturate(v_law, omega_law, limits_i)          # core.limits

With ``ControlLaw('paper')`` these are exactly :func:`~formation_ctrl.core.control_law.mu` and
:func:`~formation_ctrl.core.control_law.control` (the paper's law, clipped by the limits when
the robot has any: "the clipped paper law"); with ``ControlLaw('bounded', a)`` the law of
:mod:`formation_ctrl.core.bounded_law`, whose commands never reach the saturation when the
scenario loader accepted its parameters.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_ctrl.core.bounded_law import (
    bounded_control,
    bounded_lyapunov,
    bounded_mu,
    bounded_share,
)
from formation_ctrl.core.control_law import (
    Coupling,
    EdgeLike,
    RobotGains,
    control,
    lyapunov,
    mu,
)
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.trajectory import DesiredState, VectorLike

__all__ = [
    'LAWS',
    'ControlLaw',
    'law_control',
    'law_lyapunov',
    'law_mu',
    'law_share',
]

#: The names of the control laws a scenario may select (``control_law``).
LAWS = ('paper', 'bounded')


@dataclass(frozen=True)
class ControlLaw:
    """Which law a robot runs: ``kind`` 'paper' or 'bounded'; ``a`` the bounded law's speed
    margin a_i [m/s] (> 0 for 'bounded', 0 for 'paper')."""

    kind: str = 'paper'
    a: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in LAWS:
            raise FormationError(
                f'ControlLaw.kind must be one of {", ".join(LAWS)}, got {self.kind!r}'
            )
        if self.kind == 'bounded' and not self.a > 0.0:
            raise FormationError(f'the bounded law needs a speed margin a > 0, got {self.a!r}')

    @property
    def bounded(self) -> bool:
        return self.kind == 'bounded'

    def describe(self) -> str:
        return f'bounded law (a = {self.a:g} m/s)' if self.bounded else "the paper's law"


def law_mu(
    law: ControlLaw,
    e_i: VectorLike,
    neighbour_errors: Mapping[int, VectorLike],
    gains: RobotGains,
    couplings: Sequence[Coupling],
) -> NDArray[np.float64]:
    """mu_i (paper) or mu~_i (bounded) [m/s], shape (2,)."""
    if law.bounded:
        return bounded_mu(e_i, neighbour_errors, gains, couplings)
    return mu(e_i, neighbour_errors, gains, couplings)


def law_control(
    law: ControlLaw,
    pose: VectorLike,
    desired: DesiredState,
    theta_e: float,
    mu_i: VectorLike,
    gains: RobotGains,
) -> tuple[float, float]:
    """The law's ``(v [m/s], omega [rad/s])`` before any limit."""
    if law.bounded:
        return bounded_control(pose, desired, theta_e, mu_i, gains, law.a)
    return control(pose, desired, theta_e, mu_i, gains)


def law_share(
    law: ControlLaw,
    e_i: VectorLike,
    theta_e: float,
    gains: RobotGains,
    couplings: Sequence[Coupling],
    neighbour_errors: Mapping[int, VectorLike],
) -> float:
    """Robot i's share of the law's V (the shares of all robots sum to V).

    Paper: 1/2 (theta_e^2 + e^T C^e e + 1/2 sum_j sigma^T C_ij sigma), eq. (9); bounded: see
    :func:`~formation_ctrl.core.bounded_law.bounded_share`. ``couplings`` are the neighbours
    whose errors were used.
    """
    if law.bounded:
        return bounded_share(e_i, theta_e, gains, couplings, neighbour_errors)
    ex, ey = float(e_i[0]), float(e_i[1])
    share = theta_e * theta_e + gains.c_xe * ex * ex + gains.c_ye * ey * ey
    for c in couplings:
        other = neighbour_errors[c.neighbour]
        sx, sy = ex - float(other[0]), ey - float(other[1])
        share += 0.5 * (c.c_x * sx * sx + c.c_y * sy * sy)
    return 0.5 * share


def law_lyapunov(
    law: ControlLaw,
    errors: ArrayLike,
    heading_errors: ArrayLike,
    gains: Sequence[RobotGains],
    edges: Sequence[EdgeLike],
    *,
    robot_ids: Sequence[int] | None = None,
) -> float:
    """V of the law: eq. (9) for the paper's, U + 1/2 sum theta_e^2 for the bounded one."""
    if law.bounded:
        return bounded_lyapunov(errors, heading_errors, gains, edges, robot_ids=robot_ids)
    return lyapunov(errors, heading_errors, gains, edges, robot_ids=robot_ids)
