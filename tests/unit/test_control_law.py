"""The law (7)-(8), eta, mu, V of eq. (9), the identity (10) and the error Jacobian."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from formation_ctrl.core.control_law import (
    ETA_SERIES_BELOW,
    Coupling,
    RobotGains,
    all_mu,
    control,
    error_jacobian,
    eta,
    lyapunov,
    lyapunov_rate,
    mu,
    tracking_error,
    wrap_angle,
)
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.expressions import TimeFunction
from formation_ctrl.core.kinematics import unicycle_rhs
from formation_ctrl.core.trajectory import DesiredState, Offset, VirtualCentre, desired_state


@dataclass(frozen=True)
class _Edge:
    i: int
    j: int
    c_x: float
    c_y: float


def _exact_eta(s: float) -> tuple[float, float]:
    return (math.cos(s) - 1.0) / s, math.sin(s) / s


def test_eta_is_col_0_1_at_zero() -> None:
    assert eta(0.0).tolist() == [0.0, 1.0]


@pytest.mark.parametrize('s', [1e-12, 1e-8, 3e-5, 0.99e-4, 1.01e-4, 1e-3, 0.5, -0.7, 3.0, -6.0])
def test_eta_matches_its_closed_form_away_from_zero(s: float) -> None:
    exact = _exact_eta(s)
    value = eta(s)
    # The closed form loses digits to cancellation near 0; compare to the series there.
    tol = 1e-15 if abs(s) > 1e-3 else 2e-16 / abs(s)
    assert value[0] == pytest.approx(exact[0], abs=max(tol, 1e-16))
    assert value[1] == pytest.approx(exact[1], abs=1e-15)


def test_eta_is_smooth_at_zero() -> None:
    # Continuous across the series threshold, and its derivative there is (-1/2, 0).
    edge = ETA_SERIES_BELOW
    inside = eta(edge * (1 - 1e-12))
    outside = eta(edge * (1 + 1e-12))
    np.testing.assert_allclose(inside, outside, rtol=0, atol=1e-15)
    h = 1e-6
    slope = (eta(h) - eta(-h)) / (2 * h)
    np.testing.assert_allclose(slope, [-0.5, 0.0], atol=1e-12)
    curvature = (eta(h) - 2 * eta(0.0) + eta(-h)) / h**2
    np.testing.assert_allclose(curvature, [0.0, -1.0 / 3.0], atol=1e-3)


def test_eta_first_component_is_odd_and_second_is_even() -> None:
    for s in (1e-5, 0.3, 2.0):
        assert eta(-s)[0] == -eta(s)[0]
        assert eta(-s)[1] == eta(s)[1]


def _desired(position: tuple[float, float], theta: float, v: float, omega: float) -> DesiredState:
    vel = np.array([v * math.cos(theta), v * math.sin(theta)])
    return DesiredState(np.array(position), vel, np.zeros(2), theta, v, omega)


def test_tracking_error_is_desired_minus_actual_and_keeps_the_branch() -> None:
    d = _desired((1.0, 2.0), 7.0, 0.4, 0.0)
    e, theta_e = tracking_error(np.array([0.5, 2.5, 0.5]), d, wrap=False)
    np.testing.assert_allclose(e, [0.5, -0.5])
    assert theta_e == pytest.approx(6.5)
    _, wrapped = tracking_error(np.array([0.5, 2.5, 0.5]), d, wrap=True)
    assert wrapped == pytest.approx(6.5 - 2 * math.pi)


@pytest.mark.parametrize(
    ('angle', 'expected'),
    [
        (math.pi, math.pi),
        (-math.pi, math.pi),
        (3 * math.pi, math.pi),
        (0.1, 0.1),
        (-7.0, -7.0 + 2 * math.pi),
    ],
)
def test_wrap_angle_maps_into_minus_pi_exclusive_to_pi_inclusive(
    angle: float, expected: float
) -> None:
    assert wrap_angle(angle) == pytest.approx(expected, abs=1e-15)


def test_mu_is_own_tracking_term_plus_coordination_errors() -> None:
    gains = RobotGains(5.0, 30.0, 0.5)
    couplings = (Coupling(2, 50.0, 120.0), Coupling(3, 1.0, 2.0))
    e1 = np.array([0.1, -0.2])
    others = {2: np.array([0.3, 0.1]), 3: np.array([-0.1, 0.0]), 9: np.array([5.0, 5.0])}
    expected = (
        np.array([5.0 * 0.1, 30.0 * -0.2])
        + np.array([50.0, 120.0]) * (e1 - others[2])
        + np.array([1.0, 2.0]) * (e1 - others[3])
    )
    np.testing.assert_allclose(mu(e1, others, gains, couplings), expected, rtol=1e-15)


def test_mu_without_a_neighbours_error_is_an_error() -> None:
    with pytest.raises(FormationError, match='neighbour 4'):
        mu(np.zeros(2), {2: np.zeros(2)}, RobotGains(1, 1, 1), (Coupling(4, 1.0, 1.0),))


def test_coordination_law_is_the_zero_tracking_gain_case() -> None:
    # Eq. (13)-(14): C_i^e = 0 leaves only the coordination errors in mu_i.
    gains = RobotGains(0.0, 0.0, 0.5)
    m = mu(np.array([1.0, 1.0]), {2: np.array([1.0, 1.0])}, gains, (Coupling(2, 50, 120),))
    np.testing.assert_array_equal(m, [0.0, 0.0])
    d = _desired((0.0, 0.0), 0.2, 0.4, 0.05)
    v, omega = control(np.array([0.0, 0.0, 0.1]), d, 0.1, m, gains)
    assert (v, omega) == pytest.approx((0.4, 0.05 + 0.5 * 0.1))


def test_control_is_equations_seven_and_eight() -> None:
    theta = 0.8
    pose = np.array([0.0, 0.0, theta])
    d = _desired((1.0, 1.0), 1.1, 0.4, 0.13)
    theta_e = 0.3
    m = np.array([2.0, -1.0])
    gains = RobotGains(5.0, 30.0, 0.5)
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    v_expected = 0.4 + (rot.T @ m)[0]
    omega_expected = 0.13 + 0.5 * theta_e + 0.4 * m @ rot @ np.array(_exact_eta(theta_e))
    assert control(pose, d, theta_e, m, gains) == pytest.approx((v_expected, omega_expected))


def test_lyapunov_has_the_half_of_a_half_on_the_ordered_pair_sum() -> None:
    gains = [RobotGains(1.0, 2.0, 0.5), RobotGains(3.0, 4.0, 0.5)]
    e = np.array([[1.0, 0.0], [0.0, 2.0]])  # e_1 = (1, 0), e_2 = (0, 2)
    th = np.array([0.5, -1.0])
    edge = _Edge(1, 2, 10.0, 20.0)
    # sigma_12 = (1, -2): sigma^T C sigma = 10 + 80 = 90, counted for (1,2) and (2,1) with 1/2.
    own = 0.25 + 1.0 + 1.0 * 1.0 + 4.0 * 4.0
    expected = 0.5 * (own + 0.5 * (90.0 + 90.0))
    assert lyapunov(e, th, gains, [edge]) == pytest.approx(expected)
    assert lyapunov(e, th, gains, [_Edge(2, 1, 10.0, 20.0)]) == pytest.approx(expected)


def test_lyapunov_uses_robot_ids_to_find_the_columns() -> None:
    gains = [RobotGains(0.0, 0.0, 1.0)] * 3
    e = np.array([[0.0, 1.0, 3.0], [0.0, 0.0, 0.0]])
    edges = [_Edge(7, 5, 2.0, 0.0)]  # columns of robots 5 and 7: 0 and 2
    assert lyapunov(e, np.zeros(3), gains, edges, robot_ids=[5, 6, 7]) == pytest.approx(
        0.5 * 2.0 * 9.0
    )


class _Loop:
    """A random closed loop: VC, offsets, gains and edges for n robots."""

    def __init__(self, seed: int, n: int = 3) -> None:
        rng = np.random.default_rng(seed)
        tf = TimeFunction.parse
        self.centre = VirtualCentre(
            tf('3*sin(0.13*t - pi/2) + 3.5 + 0.3*t', 'x'),
            tf('0.5 - 3*cos(0.13*t - pi/2)', 'y'),
            tf('0.13*t - pi/2', 'theta'),
        )
        self.offsets = [
            Offset(tf(f'{rng.normal():.3f}*sin(0.2*t)', 'lx'), tf(f'{rng.normal():.3f}', 'ly'))
            for _ in range(n)
        ]
        zero = seed % 3 == 0  # every third case is the coordination law
        self.gains = [
            RobotGains(
                0.0 if zero else float(rng.uniform(0.1, 10)),
                0.0 if zero else float(rng.uniform(0.1, 40)),
                float(rng.uniform(0.1, 2)),
            )
            for _ in range(n)
        ]
        self.edges = [
            _Edge(i + 1, j + 1, float(rng.uniform(0, 60)), float(rng.uniform(0, 120)))
            for i in range(n)
            for j in range(i + 1, n)
            if rng.uniform() < 0.7
        ]
        self.ids = list(range(1, n + 1))
        self.poses = rng.normal(size=(3, n)) * np.array([[2.0], [2.0], [2.0]])
        self.t = float(rng.uniform(0, 30))

    def desired(self, t: float) -> list[DesiredState]:
        ref = self.centre.reference(t)
        return [desired_state(ref, *o.evaluate(t)) for o in self.offsets]

    def errors(self, t: float, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[DesiredState]]:
        ds = self.desired(t)
        pairs = [tracking_error(q[:, k], d, False) for k, d in enumerate(ds)]
        return np.array([p[0] for p in pairs]).T, np.array([p[1] for p in pairs]), ds

    def couplings(self, rid: int) -> tuple[Coupling, ...]:
        out = [Coupling(e.j, e.c_x, e.c_y) for e in self.edges if e.i == rid]
        return tuple(out + [Coupling(e.i, e.c_x, e.c_y) for e in self.edges if e.j == rid])

    def field(self, t: float, q: np.ndarray) -> np.ndarray:
        e, th, ds = self.errors(t, q)
        errs = {rid: e[:, k] for k, rid in enumerate(self.ids)}
        u = np.array(
            [
                control(
                    q[:, k],
                    ds[k],
                    th[k],
                    mu(errs[rid], errs, self.gains[k], self.couplings(rid)),
                    self.gains[k],
                )
                for k, rid in enumerate(self.ids)
            ]
        ).T
        return unicycle_rhs(q, u)

    def value(self, t: float, q: np.ndarray) -> float:
        e, th, _ = self.errors(t, q)
        return lyapunov(e, th, self.gains, self.edges)


@pytest.mark.parametrize('seed', range(12))
def test_identity_ten_matches_the_derivative_of_v_along_the_closed_loop(seed: int) -> None:
    loop = _Loop(seed)
    t, q = loop.t, loop.poses
    f = loop.field(t, q)
    h = 1e-6
    numeric = (loop.value(t + h, q + h * f) - loop.value(t - h, q - h * f)) / (2 * h)
    e, th, _ = loop.errors(t, q)
    rate = lyapunov_rate(q, e, th, loop.gains, loop.edges)
    assert rate <= 0.0
    assert rate == pytest.approx(numeric, rel=1e-6, abs=1e-6)


def test_all_mu_equals_mu_of_every_robot() -> None:
    loop = _Loop(4, n=4)
    e, _, _ = loop.errors(loop.t, loop.poses)
    errs = {rid: e[:, k] for k, rid in enumerate(loop.ids)}
    together = all_mu(e, loop.gains, loop.edges)
    for k, rid in enumerate(loop.ids):
        alone = mu(errs[rid], errs, loop.gains[k], loop.couplings(rid))
        np.testing.assert_allclose(together[:, k], alone, rtol=1e-14, atol=1e-12)


@pytest.mark.parametrize('seed', range(4))
def test_error_jacobian_matches_finite_differences_of_the_error_dynamics(seed: int) -> None:
    loop = _Loop(seed)
    t = loop.t
    ds = loop.desired(t)
    n = len(ds)

    def error_rate(z: np.ndarray) -> np.ndarray:
        zz = z.reshape(n, 3)
        q = np.array([[*(d.position - zz[k, :2]), d.theta - zz[k, 2]] for k, d in enumerate(ds)]).T
        qdot = loop.field(t, q)
        return np.array(
            [[*(d.velocity - qdot[:2, k]), d.omega - qdot[2, k]] for k, d in enumerate(ds)]
        ).reshape(-1)

    h = 1e-6
    numeric = np.empty((3 * n, 3 * n))
    for m in range(3 * n):
        dz = np.zeros(3 * n)
        dz[m] = h
        numeric[:, m] = (error_rate(dz) - error_rate(-dz)) / (2 * h)
    jac = error_jacobian(
        [d.theta for d in ds], [d.v for d in ds], loop.gains, loop.edges, robot_ids=loop.ids
    )
    np.testing.assert_allclose(jac, numeric, rtol=1e-6, atol=1e-6)
    assert np.all(np.linalg.eigvals(jac).real <= 1e-9)
