"""The bounded law: dV/dt <= 0 and the a-priori input bounds at random states (seeded)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from formation_ctrl.core.bounded_law import (
    a_priori_bounds,
    all_bounded_mu,
    bounded_control,
    bounded_lyapunov,
    bounded_lyapunov_rate,
    bounded_mu,
    bounded_share,
    gradient_bound,
)
from formation_ctrl.core.control_law import Coupling, RobotGains, control, mu, tracking_error
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.kinematics import unicycle_rhs
from formation_ctrl.core.laws import ControlLaw, law_lyapunov, law_share
from formation_ctrl.core.reference import _Law
from formation_ctrl.core.scenario import Scenario, load_scenario
from formation_ctrl.core.timebase import step_time
from formation_ctrl.core.trajectory import DesiredState

CONFIG = Path(__file__).resolve().parents[2] / 'config'
BOUNDED = (
    'kobuki_tracking_connected_bounded',
    'kobuki_coordination_connected_bounded',
    'turtlebot_hexagon_bounded',
)
SEEDS = range(12)


def _scenario(name: str) -> Scenario:
    return load_scenario(CONFIG / f'{name}.yaml')


def _random_state(sc: Scenario, seed: int, spread: float) -> tuple[int, float, np.ndarray]:
    """A control step k, its time and poses (3, N) at up to ``spread`` m from the desired."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(0, sc.step_count))
    t = step_time(k, sc.period_ns)
    columns = []
    for r in sc.robots:
        d = sc.desired_state(r.id, t)
        offset = rng.normal(size=2) * spread * rng.uniform(0.0, 1.0)
        columns.append((*(d.position + offset), d.theta + rng.uniform(-4.0, 4.0)))
    return k, t, np.array(columns).T


def _values(sc: Scenario, t: float, q: np.ndarray) -> tuple[float, np.ndarray]:
    """V and the pose rates (3, N) of the closed loop at (t, q)."""
    errors, heading, inputs, law_inputs, saturated = _Law(sc)(t, q)
    assert not saturated.any()
    np.testing.assert_array_equal(inputs, law_inputs)
    v = bounded_lyapunov(errors, heading, sc.gains, sc.edges, robot_ids=sc.robot_ids)
    return v, unicycle_rhs(q, inputs)


@pytest.mark.parametrize('name', BOUNDED)
@pytest.mark.parametrize('seed', SEEDS)
def test_v_never_increases_and_its_rate_is_the_numerical_derivative_along_the_loop(
    name: str, seed: int
) -> None:
    sc = _scenario(name)
    _k, t, q = _random_state(sc, seed, spread=3.0)
    errors, heading, _inputs, _law_inputs, _ = _Law(sc)(t, q)
    margins = [r.law.a for r in sc.robots]
    rate = bounded_lyapunov_rate(
        q, errors, heading, sc.gains, sc.edges, margins, robot_ids=sc.robot_ids
    )
    assert rate <= 0.0
    h = 1e-5
    _v, qdot = _values(sc, t, q)
    ahead, _ = _values(sc, t + h, q + h * qdot)
    behind, _ = _values(sc, t - h, q - h * qdot)
    numerical = (ahead - behind) / (2.0 * h)
    assert numerical == pytest.approx(rate, rel=1e-5, abs=1e-7)


@pytest.mark.parametrize('name', BOUNDED)
@pytest.mark.parametrize('seed', SEEDS)
def test_the_a_priori_bounds_hold_at_random_states(name: str, seed: int) -> None:
    sc = _scenario(name)
    _k, t, q = _random_state(sc, 100 + seed, spread=50.0)
    _errors, _heading, inputs, _law, saturated = _Law(sc)(t, q)
    assert not saturated.any()
    for col, r in enumerate(sc.robots):
        bounds = sc.a_priori_bounds(r.id)
        assert bounds is not None
        d = sc.desired_state(r.id, t)
        m = gradient_bound(r.gains, sc.couplings(r.id))
        v, omega = inputs[:, col]
        assert abs(v) <= d.v + r.law.a + 1e-12
        assert abs(omega) <= abs(d.omega) + r.gains.c_theta + d.v * m + 1e-12
        assert abs(v) <= bounds.v + 1e-12 and abs(omega) <= bounds.omega + 1e-12
        assert abs(v) <= r.limits.v_max and abs(omega) <= r.limits.omega_max
        wheels = r.limits.wheels
        if wheels is not None:
            assert abs(v) + wheels.half_track * abs(omega) <= bounds.wheel + 1e-12
            assert bounds.wheel <= wheels.bound


def test_the_gradient_is_bounded_by_the_sum_of_the_gains_whatever_the_errors() -> None:
    rng = np.random.default_rng(5)
    gains = RobotGains(2.0, 2.0, 0.5)
    couplings = (Coupling(2, 1.5, 1.5), Coupling(3, 3.0, 3.0))
    m = gradient_bound(gains, couplings)
    assert m == 6.5
    for _ in range(200):
        scale = 10.0 ** rng.uniform(-3, 6)
        own = rng.normal(size=2) * scale
        others = {2: rng.normal(size=2) * scale, 3: rng.normal(size=2) * scale}
        assert np.linalg.norm(bounded_mu(own, others, gains, couplings)) <= m


def test_the_fleet_gradient_is_every_robots_own() -> None:
    sc = _scenario('kobuki_tracking_connected_bounded')
    rng = np.random.default_rng(9)
    errors = rng.normal(size=(2, 3)) * 2.0
    fleet = all_bounded_mu(errors, sc.gains, sc.edges, robot_ids=sc.robot_ids)
    by_id = {rid: errors[:, col] for col, rid in enumerate(sc.robot_ids)}
    for col, r in enumerate(sc.robots):
        own = bounded_mu(errors[:, col], by_id, r.gains, sc.couplings(r.id))
        np.testing.assert_allclose(fleet[:, col], own, rtol=1e-14, atol=1e-15)


def test_the_shares_of_v_sum_to_v() -> None:
    sc = _scenario('turtlebot_hexagon_bounded')
    rng = np.random.default_rng(11)
    errors = rng.normal(size=(2, 6))
    heading = rng.normal(size=6)
    by_id = {rid: errors[:, col] for col, rid in enumerate(sc.robot_ids)}
    for law in (ControlLaw(), ControlLaw('bounded', 0.05)):
        shares = sum(
            law_share(law, errors[:, col], heading[col], r.gains, sc.couplings(r.id), by_id)
            for col, r in enumerate(sc.robots)
        )
        total = law_lyapunov(law, errors, heading, sc.gains, sc.edges, robot_ids=sc.robot_ids)
        assert shares == pytest.approx(total, rel=1e-13)
    direct = bounded_share(errors[:, 0], heading[0], sc.robots[0].gains, (), by_id)
    assert direct == pytest.approx(
        0.5 * heading[0] ** 2 + 4.0 * (math.sqrt(1.0 + errors[:, 0] @ errors[:, 0]) - 1.0)
    )


def _desired(v: float, omega: float) -> DesiredState:
    return DesiredState(np.zeros(2), np.array((v, 0.0)), np.zeros(2), 0.0, v, omega)


def test_near_zero_error_the_bounded_law_is_the_paper_law_with_the_same_gains() -> None:
    gains = RobotGains(2.0, 2.0, 0.5)
    couplings = (Coupling(2, 1.5, 1.5),)
    desired = _desired(0.4, 0.13)
    pose = np.array((0.0, 0.0, 0.3))
    for size in (1e-3, 1e-5):
        own, other = np.array((size, -2 * size)), {2: np.array((-size, 0.5 * size))}
        theta_e = 3 * size
        paper = control(pose, desired, theta_e, mu(own, other, gains, couplings), gains)
        bounded = bounded_control(
            pose, desired, theta_e, bounded_mu(own, other, gains, couplings), gains, 0.25
        )
        # they agree to second order in the errors
        assert abs(paper[0] - bounded[0]) < 50 * size**2
        assert abs(paper[1] - bounded[1]) < 50 * size**2


def test_far_from_the_path_the_speed_correction_saturates_at_a() -> None:
    gains = RobotGains(2.0, 2.0, 0.5)
    pose = np.array((0.0, 0.0, 0.0))
    far = tracking_error(pose, _desired(0.4, 0.0)._replace(position=np.array((1e4, 0.0))), False)
    m = bounded_mu(far[0], {}, gains, ())
    v, _omega = bounded_control(pose, _desired(0.4, 0.0), 0.0, m, gains, 0.25)
    assert v == pytest.approx(0.4 + 0.25 * math.tanh(2.0 / 0.25), rel=1e-12)
    assert 0.6499 < v < 0.65


def test_a_missing_neighbour_is_named() -> None:
    with pytest.raises(FormationError, match='no tracking error of neighbour 4'):
        bounded_mu(np.zeros(2), {}, RobotGains(1.0, 1.0, 1.0), (Coupling(4, 1.0, 1.0),))


def test_the_a_priori_bounds_take_the_maximum_of_the_sums_over_time() -> None:
    gains = RobotGains(1.0, 1.0, 0.5)
    bounds = a_priori_bounds([0.4, 0.1], [0.0, 1.0], gains, a=0.2, gradient=3.0, half_track=0.1)
    assert bounds.v == pytest.approx(0.6)
    assert bounds.omega == pytest.approx(max(0.0 + 1.2, 1.0 + 0.3) + 0.5)
    assert bounds.wheel == pytest.approx(max(0.4 + 0.1 * 1.2, 0.1 + 0.1 * 1.3) + 0.2 + 0.05)
    assert math.isnan(a_priori_bounds([0.4], [0.0], gains, 0.2, 3.0).wheel)


@pytest.mark.parametrize(('kind', 'a'), [('bounded', 0.0), ('bounded', -1.0), ('pid', 1.0)])
def test_a_control_law_needs_a_known_name_and_a_positive_margin(kind: str, a: float) -> None:
    with pytest.raises(FormationError, match='ControlLaw.kind|speed margin a > 0'):
        ControlLaw(kind, a)
