"""arc_step is the exact solution of eq. (1) under a held (v, omega)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from formation_ctrl.core.kinematics import SERIES_BELOW, arc_step, unicycle_rhs


def _integrate(pose: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
    sol = solve_ivp(
        lambda _t, q: [v * np.cos(q[2]), v * np.sin(q[2]), omega],
        (0.0, dt),
        pose,
        method='DOP853',
        rtol=1e-12,
        atol=1e-13,
    )
    return sol.y[:, -1]


@pytest.mark.parametrize(
    ('v', 'omega', 'dt'),
    [
        (0.4, 0.13, 0.005),
        (0.4, 0.0, 0.5),
        (-0.7, 2.5, 0.3),
        (3.0, -40.0, 0.01),
        (1.0, 1e-9, 2.0),
        (1.0, 2 * SERIES_BELOW / 2.0, 2.0),
        (250.0, 120.0, 0.005),
        (0.2, 6.0, 3.0),
    ],
)
def test_arc_step_matches_numerical_integration_of_the_unicycle(
    v: float, omega: float, dt: float
) -> None:
    pose = np.array([1.0, -2.0, 0.7])
    expected = _integrate(pose, v, omega, dt)
    np.testing.assert_allclose(arc_step(pose, v, omega, dt), expected, rtol=1e-10, atol=1e-10)


def test_arc_step_is_smooth_in_omega_across_the_series_threshold() -> None:
    pose = np.array([0.3, 0.1, -1.2])
    dt = 0.5
    edge = 2 * SERIES_BELOW / dt  # |omega dt / 2| == SERIES_BELOW
    for omega in (edge * (1 - 1e-9), edge * (1 + 1e-9)):
        a = omega * dt / 2
        chord = 1.3 * dt * np.sin(a) / a
        closed_form = [
            pose[0] + chord * np.cos(pose[2] + a),
            pose[1] + chord * np.sin(pose[2] + a),
            pose[2] + omega * dt,
        ]
        np.testing.assert_allclose(arc_step(pose, 1.3, omega, dt), closed_form, rtol=0, atol=1e-15)
    h = edge * 1e-3
    slope_below = arc_step(pose, 1.3, edge * 0.999, dt) - arc_step(pose, 1.3, edge * 0.999 - h, dt)
    slope_above = arc_step(pose, 1.3, edge * 1.001 + h, dt) - arc_step(pose, 1.3, edge * 1.001, dt)
    np.testing.assert_allclose(slope_below / h, slope_above / h, rtol=1e-3, atol=1e-9)


def test_arc_step_with_zero_turn_rate_is_a_straight_segment() -> None:
    q = arc_step(np.array([0.0, 0.0, np.pi / 6]), 2.0, 0.0, 1.5)
    np.testing.assert_allclose(q, [3.0 * np.cos(np.pi / 6), 3.0 * np.sin(np.pi / 6), np.pi / 6])


def test_arc_step_of_many_robots_equals_one_robot_at_a_time() -> None:
    rng = np.random.default_rng(3)
    poses = rng.normal(size=(3, 5))
    v = rng.normal(size=5)
    omega = rng.normal(size=5) * 10
    omega[2] = 0.0
    together = arc_step(poses, v, omega, 0.01)
    for k in range(5):
        alone = arc_step(poses[:, k], v[k], omega[k], 0.01)
        np.testing.assert_array_equal(together[:, k], alone)


def test_arc_step_never_modifies_its_input_and_never_wraps_the_heading() -> None:
    pose = np.array([0.0, 0.0, 3.0])
    before = pose.copy()
    out = arc_step(pose, 1.0, 2.0, 1.0)
    np.testing.assert_array_equal(pose, before)
    assert out[2] == pytest.approx(5.0)


def test_unicycle_rhs_is_equation_one() -> None:
    poses = np.array([[0.0, 1.0], [0.0, 2.0], [0.0, np.pi / 2]])
    inputs = np.array([[2.0, 3.0], [0.5, -1.0]])
    np.testing.assert_allclose(
        unicycle_rhs(poses, inputs), [[2.0, 0.0], [0.0, 3.0], [0.5, -1.0]], atol=1e-15
    )
    assert unicycle_rhs(poses[:, 0], inputs[:, 0]).shape == (3,)
