"""One robot's controller without ROS: heading unwrapping, steps, references, limits, the law."""

from __future__ import annotations

import functools
import math
import re
from typing import Any

import numpy as np
import pytest

from formation_ctrl.core.control_law import Coupling, control, lyapunov, mu, wrap_angle
from formation_ctrl.core.controller_core import (
    Command,
    ControllerConfig,
    ErrorSample,
    HeadingUnwrapper,
    Limits,
    RobotController,
    desired_from_reference,
    extrapolate_reference,
    yaw_from_quaternion,
)
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.expressions import TimeFunction
from formation_ctrl.core.kinematics import arc_step
from formation_ctrl.core.reference import _Law, simulate_sampled
from formation_ctrl.core.scenario import Scenario, parse_scenario
from formation_ctrl.core.timebase import step_of, step_time
from formation_ctrl.core.trajectory import Offset, Reference, VirtualCentre

from .conftest import PAPER_CASES, paper_mapping

TRACKING = 'paper_tracking_connected'
PERIOD_NS = 5_000_000


@functools.cache
def _scenario(name: str, heading_error: str | None = None) -> Scenario:
    data = paper_mapping(name)
    if heading_error is not None:
        data['heading_error'] = heading_error
    return parse_scenario(data, f'{name}.yaml')


def _with_edges(edges: list[dict[str, Any]]) -> Scenario:
    data = paper_mapping(TRACKING)
    data['edges'] = edges
    return parse_scenario(data, 'edges.yaml', check_period=False)


# --- HeadingUnwrapper -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('initial', 'wrapped', 'expected'),
    [
        (math.pi, -math.pi, math.pi),
        (-math.pi, math.pi, -math.pi),
        (math.pi, -math.pi + 0.1, math.pi + 0.1),
        (0.43, 0.43, 0.43),
        (0.43, 0.5, 0.5),
        (-3.0, 3.0, 3.0 - math.tau),
        (3.0, -3.0, math.tau - 3.0),
        (3 * math.tau + 0.1, 0.1, 3 * math.tau + 0.1),
        (-2 * math.tau - 0.2, -0.2, -2 * math.tau - 0.2),
        (0.0, math.pi, math.pi),
    ],
)
def test_the_first_heading_is_unwrapped_to_the_branch_nearest_the_initial_heading(
    initial: float, wrapped: float, expected: float
) -> None:
    assert HeadingUnwrapper(initial)(wrapped) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize('rate', [2.5, -3.1, 0.0])
@pytest.mark.parametrize('start', [0.43, math.pi, -math.pi + 1e-3, 5 * math.tau - 1.0])
def test_a_rotation_of_many_turns_is_unwrapped_into_a_continuous_heading(
    start: float, rate: float
) -> None:
    t = np.arange(0.0, 50.0, 0.01)  # up to 25 turns; |change per call| < 0.04 rad
    truth = start + rate * t
    unwrap = HeadingUnwrapper(start)
    got = np.array([unwrap(wrap_angle(float(th))) for th in truth])
    np.testing.assert_allclose(got, truth, rtol=0, atol=1e-9)


def test_every_later_heading_is_placed_on_the_branch_nearest_the_previous_one() -> None:
    unwrap = HeadingUnwrapper(0.0)
    # Steps of 3 rad (less than pi) across the cut at +-pi and back.
    assert unwrap(3.0) == pytest.approx(3.0)
    assert unwrap(wrap_angle(6.0)) == pytest.approx(6.0)
    assert unwrap(wrap_angle(9.0)) == pytest.approx(9.0)
    assert unwrap(wrap_angle(6.5)) == pytest.approx(6.5)
    assert unwrap(wrap_angle(3.6)) == pytest.approx(3.6)
    assert unwrap(0.7) == pytest.approx(0.7)


def test_the_unwrapper_accepts_headings_that_are_already_continuous() -> None:
    unwrap = HeadingUnwrapper(10.0)
    assert unwrap(10.2) == pytest.approx(10.2, abs=1e-12)
    assert unwrap(10.2 + 2 * math.tau) == pytest.approx(10.2, abs=1e-12)


# --- yaw_from_quaternion ------------------------------------------------------------------------


@pytest.mark.parametrize(
    'yaw', [0.0, 0.43, -0.43, 1.5, -2.9, 3.0, math.pi - 1e-9, -math.pi + 1e-9, math.pi]
)
def test_the_yaw_of_a_planar_quaternion_is_its_heading(yaw: float) -> None:
    z, w = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    assert yaw_from_quaternion(z, w) == pytest.approx(yaw, abs=1e-12)


def test_the_quaternion_of_a_half_turn_has_yaw_pi_and_not_minus_pi() -> None:
    assert yaw_from_quaternion(1.0, 0.0) == math.pi


@pytest.mark.parametrize('yaw', [0.3, -1.2, 2.9, math.pi - 1e-6])
def test_a_quaternion_and_its_negative_give_the_same_heading(yaw: float) -> None:
    z, w = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    both = yaw_from_quaternion(z, w), yaw_from_quaternion(-z, -w)
    assert wrap_angle(both[0] - both[1]) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize('heading', [0.3 + math.tau, -0.3 - math.tau, 4.0])
def test_the_yaw_of_a_quaternion_with_negative_w_lies_in_minus_pi_to_pi(heading: float) -> None:
    yaw = yaw_from_quaternion(math.sin(0.5 * heading), math.cos(0.5 * heading))
    assert -math.pi < yaw <= math.pi


def test_quaternions_of_a_continuous_heading_unwrap_back_to_that_heading() -> None:
    # What the controller node sees: odometry written as (sin(th/2), cos(th/2)) of a
    # heading that keeps growing (so w changes sign every two turns).
    truth = 0.43 + 1.7 * np.arange(0.0, 40.0, 0.005)
    unwrap = HeadingUnwrapper(0.43)
    got = [unwrap(yaw_from_quaternion(math.sin(0.5 * th), math.cos(0.5 * th))) for th in truth]
    np.testing.assert_allclose(got, truth, rtol=0, atol=1e-9)


# --- step_of -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('t_ns', 'period_ns', 'expected'),
    [
        (0, PERIOD_NS, 0),
        (1, PERIOD_NS, 0),
        (4_999_999, PERIOD_NS, 0),
        (5_000_000, PERIOD_NS, 1),
        (5_000_001, PERIOD_NS, 1),
        (25_000_000_000, PERIOD_NS, 5000),
        (24_999_999_999, PERIOD_NS, 4999),
        (12_345_678_901, 10_000_000, 1234),
        (10**18 + 7, 3, (10**18 + 7) // 3),
        (-1, PERIOD_NS, -1),
        (np.int64(15_000_000), np.int64(PERIOD_NS), 3),
    ],
)
def test_the_step_of_a_time_is_the_last_grid_step_at_or_before_it(
    t_ns: int, period_ns: int, expected: int
) -> None:
    step = step_of(t_ns, period_ns)
    assert step == expected
    assert type(step) is int


def test_the_step_of_every_grid_time_is_its_own_index() -> None:
    for k in (0, 1, 7, 199, 200, 5000, 11999, 12000, 10**9):
        assert step_of(k * PERIOD_NS, PERIOD_NS) == k
        assert step_of(k * PERIOD_NS - 1, PERIOD_NS) == k - 1


# --- extrapolate_reference ----------------------------------------------------------------------


def _curved_centre() -> VirtualCentre:
    tf = TimeFunction.parse
    return VirtualCentre(
        tf('2*sin(0.5*t) + 0.1*t**3', 'x'),
        tf('2*cos(0.3*t) + exp(0.05*t)', 'y'),
        tf('0.4*sin(0.7*t) + 0.1*t', 'theta'),
    )


def _centres() -> dict[str, VirtualCentre]:
    return {'paper': _scenario(TRACKING).virtual_centre, 'curved': _curved_centre()}


def _third_derivatives(centre: VirtualCentre, t: float) -> tuple[np.ndarray, float]:
    """(x''', y''') and theta''' at t by a central difference of the exact second derivatives."""
    h = 1e-4
    ahead, behind = centre.reference(t + h), centre.reference(t - h)
    jerk = (ahead.acceleration - behind.acceleration) / (2 * h)
    return jerk, (ahead.ddtheta - behind.ddtheta) / (2 * h)


@pytest.mark.parametrize('dt', [0.0, -0.0])
def test_extrapolating_by_zero_seconds_returns_the_same_reference_object(dt: float) -> None:
    ref = _scenario(TRACKING).virtual_centre.reference(3.0)
    assert extrapolate_reference(ref, dt) is ref


@pytest.mark.parametrize('centre_name', ['paper', 'curved'])
@pytest.mark.parametrize('t', [0.0, 7.3, 31.0])
def test_the_extrapolated_reference_is_second_order_accurate_with_an_error_like_dt_cubed(
    centre_name: str, t: float
) -> None:
    centre = _centres()[centre_name]
    jerk, dddtheta = _third_derivatives(centre, t)
    ref = centre.reference(t)
    for dt in (0.04, 0.02, 0.01, -0.01, 0.005):
        got = extrapolate_reference(ref, dt)
        exact = centre.reference(t + dt)
        # Leading error terms of the Taylor expansion: f''' dt^3 / 6, f''' dt^2 / 2, f''' dt.
        tol = 0.1 * abs(dt)  # room for the next Taylor terms, which are O(dt) after dividing
        np.testing.assert_allclose(
            (exact.position - got.position) / dt**3, jerk / 6, rtol=0, atol=tol
        )
        np.testing.assert_allclose(
            (exact.velocity - got.velocity) / dt**2, jerk / 2, rtol=0, atol=tol
        )
        np.testing.assert_allclose(
            (exact.acceleration - got.acceleration) / dt, jerk, rtol=0, atol=tol
        )
        assert (exact.theta - got.theta) / dt**3 == pytest.approx(dddtheta / 6, abs=tol)
        assert (exact.dtheta - got.dtheta) / dt**2 == pytest.approx(dddtheta / 2, abs=tol)
        assert (exact.ddtheta - got.ddtheta) / dt == pytest.approx(dddtheta, abs=tol)


def test_halving_the_extrapolation_interval_divides_the_position_error_by_eight() -> None:
    centre = _curved_centre()
    ref = centre.reference(2.0)
    errors = [
        float(
            np.linalg.norm(
                extrapolate_reference(ref, dt).position - centre.reference(2 + dt).position
            )
        )
        for dt in (0.08, 0.04, 0.02, 0.01)
    ]
    ratios = [a / b for a, b in zip(errors, errors[1:], strict=False)]
    assert ratios == pytest.approx([8.0, 8.0, 8.0], rel=0.1)


def test_the_extrapolated_reference_keeps_its_acceleration_and_returns_a_new_reference() -> None:
    ref = _curved_centre().reference(1.0)
    got = extrapolate_reference(ref, 0.02)
    assert isinstance(got, Reference) and got is not ref
    np.testing.assert_array_equal(got.acceleration, ref.acceleration)
    assert got.ddtheta == ref.ddtheta


# --- Limits --------------------------------------------------------------------------------------


@pytest.mark.parametrize('field', ['v_max', 'omega_max'])
@pytest.mark.parametrize('value', [0.0, -0.0, -1.5, -math.inf, math.nan])
def test_a_limit_that_is_not_positive_is_rejected_with_the_field_named(
    field: str, value: float
) -> None:
    with pytest.raises(
        FormationError, match=re.escape(f'Limits.{field} must be > 0, got {value!r}')
    ):
        Limits(v_max=value) if field == 'v_max' else Limits(omega_max=value)


@pytest.mark.parametrize(
    ('limits', 'active'),
    [
        (Limits(), False),
        (Limits(v_max=1.0), True),
        (Limits(omega_max=2.0), True),
        (Limits(0.5, 0.5), True),
        (Limits(math.inf, math.inf), False),
    ],
)
def test_limits_are_active_when_either_bound_is_finite(limits: Limits, active: bool) -> None:
    assert limits.active is active


# --- ControllerConfig.from_scenario ----------------------------------------------------------


@pytest.mark.parametrize('robot_id', [0, 4, 7, -1])
def test_a_config_for_a_robot_that_is_not_in_the_scenario_names_the_robot(robot_id: int) -> None:
    with pytest.raises(
        FormationError,
        match=re.escape(
            f"robot {robot_id} is not in scenario 'paper_tracking_connected' (robots: 1, 2, 3)"
        ),
    ):
        ControllerConfig.from_scenario(_scenario(TRACKING), robot_id)


@pytest.mark.parametrize(('robot_id', 'neighbours'), [(1, (2,)), (2, (1, 3)), (3, (2,))])
def test_a_config_knows_exactly_its_robots_neighbours(
    robot_id: int, neighbours: tuple[int, ...]
) -> None:
    config = ControllerConfig.from_scenario(_scenario(TRACKING), robot_id)
    assert config.neighbours == neighbours
    assert config.couplings == _scenario(TRACKING).couplings(robot_id)


def test_a_config_carries_the_robots_own_gains_offset_heading_and_period() -> None:
    sc = _scenario(TRACKING)
    config = ControllerConfig.from_scenario(sc, 2)
    spec = sc.robot(2)
    assert config.robot_id == 2
    assert config.gains == spec.gains
    assert config.offset is spec.offset
    assert config.initial_heading == 0.62
    assert config.period_ns == PERIOD_NS
    assert config.wrap_heading_error is False
    assert config.stale_after == 0.25
    assert config.limits == Limits()


def test_a_config_passes_on_stale_after_limits_and_the_wrapped_heading_policy() -> None:
    sc = _scenario(TRACKING, 'wrapped')
    limits = Limits(1.0, 2.0)
    config = ControllerConfig.from_scenario(sc, 3, stale_after=0.1, limits=limits)
    assert config.wrap_heading_error is True
    assert config.stale_after == 0.1
    assert config.limits is limits


def test_couplings_whose_gains_are_both_zero_are_dropped_from_the_config() -> None:
    sc = _with_edges(
        [
            {'between': [1, 2], 'c_x': 50.0, 'c_y': 120.0},
            {'between': [2, 3], 'c_x': 0.0, 'c_y': 0.0},
            {'between': [1, 3], 'c_x': 0.0, 'c_y': 4.0},
        ]
    )
    assert [c.neighbour for c in sc.couplings(2)] == [1, 3]
    assert ControllerConfig.from_scenario(sc, 2).neighbours == (1,)
    assert ControllerConfig.from_scenario(sc, 3).neighbours == (1,)
    assert ControllerConfig.from_scenario(sc, 1).couplings == (
        Coupling(2, 50.0, 120.0),
        Coupling(3, 0.0, 4.0),
    )


def test_a_robot_of_a_disconnected_scenario_has_no_neighbours() -> None:
    sc = _scenario('paper_tracking_disconnected')
    for rid in sc.robot_ids:
        assert ControllerConfig.from_scenario(sc, rid).neighbours == ()


# --- RobotController against the reference simulator's law --------------------------------


def _random_state(sc: Scenario, seed: int) -> tuple[int, float, np.ndarray]:
    """A random step k, its time t_k and poses (3, N) near the desired ones.

    Each heading lies within 3 rad of the robot's initial heading, so that a fresh
    controller's unwrapper puts it on the branch the reference simulator uses.
    """
    rng = np.random.default_rng(seed)
    k = int(rng.integers(0, round(sc.duration * 1e9 / sc.period_ns)))
    t = step_time(k, sc.period_ns)
    poses = np.empty((3, len(sc.robots)))
    for col, robot in enumerate(sc.robots):
        desired = sc.desired_state(robot.id, t)
        poses[:2, col] = desired.position + rng.uniform(-1.5, 1.5, 2)
        poses[2, col] = robot.initial_pose[2] + rng.uniform(-3.0, 3.0)
    return k, t, poses


def _observe_all(
    sc: Scenario, k: int, t: float, poses: np.ndarray
) -> tuple[dict[int, RobotController], dict[int, ErrorSample]]:
    ref = sc.virtual_centre.reference(t)
    controllers = {
        rid: RobotController(ControllerConfig.from_scenario(sc, rid)) for rid in sc.robot_ids
    }
    samples = {
        rid: controllers[rid].observe(
            k, t, poses[0, col], poses[1, col], wrap_angle(poses[2, col]), ref, t
        )
        for col, rid in enumerate(sc.robot_ids)
    }
    return controllers, samples


def _commands(
    sc: Scenario, controllers: dict[int, RobotController], samples: dict[int, ErrorSample]
) -> dict[int, Command]:
    out = {}
    for rid, controller in controllers.items():
        heard = {j: samples[j].e for j in controller.config.neighbours}
        out[rid] = controller.command(samples[rid], heard)
    return out


def _cases() -> list[tuple[str, str | None, int | None]]:
    """(scenario, heading policy override, seed); seed None is the scenario's initial state."""
    cases: list[tuple[str, str | None, int | None]] = [
        (TRACKING, None, seed) for seed in (1, 2, 3, 4, 5)
    ]
    cases += [(TRACKING, None, None), (TRACKING, 'wrapped', 6), (TRACKING, 'wrapped', 7)]
    cases += [(name, None, None) for name in PAPER_CASES[1:]]
    cases += [(name, None, 8) for name in PAPER_CASES[1:]]
    return cases


def _state(
    name: str, heading: str | None, seed: int | None
) -> tuple[Scenario, int, float, np.ndarray]:
    sc = _scenario(name, heading)
    if seed is None:
        return sc, 0, 0.0, np.stack([r.initial_pose for r in sc.robots], axis=1)
    return (sc, *_random_state(sc, seed))


@pytest.mark.parametrize(('name', 'heading', 'seed'), _cases())
def test_every_robots_command_equals_the_reference_simulators_law(
    name: str, heading: str | None, seed: int | None
) -> None:
    sc, k, t, poses = _state(name, heading, seed)
    errors, heading_errors, inputs, *_ = _Law(sc)(t, poses)
    controllers, samples = _observe_all(sc, k, t, poses)
    commands = _commands(sc, controllers, samples)
    for col, rid in enumerate(sc.robot_ids):
        sample, command = samples[rid], commands[rid]
        assert (sample.step, sample.t) == (k, t)
        np.testing.assert_allclose(sample.pose, poses[:, col], rtol=0, atol=1e-12)
        np.testing.assert_allclose(sample.e, errors[:, col], rtol=0, atol=1e-12)
        assert sample.theta_e == pytest.approx(heading_errors[col], abs=1e-12)
        assert command.v == pytest.approx(inputs[0, col], rel=1e-12, abs=1e-12)
        assert command.omega == pytest.approx(inputs[1, col], rel=1e-12, abs=1e-12)
        assert (command.v_law, command.omega_law) == (command.v, command.omega)
        assert command.missing == ()
        assert command.saturated is False


@pytest.mark.parametrize(('name', 'heading', 'seed'), _cases())
def test_the_robots_lyapunov_shares_add_up_to_v(
    name: str, heading: str | None, seed: int | None
) -> None:
    sc, k, t, poses = _state(name, heading, seed)
    controllers, samples = _observe_all(sc, k, t, poses)
    commands = _commands(sc, controllers, samples)
    errors = np.stack([samples[rid].e for rid in sc.robot_ids], axis=1)
    heading_errors = np.array([samples[rid].theta_e for rid in sc.robot_ids])
    total = lyapunov(errors, heading_errors, sc.gains, sc.edges, robot_ids=sc.robot_ids)
    shares = [commands[rid].lyapunov_share for rid in sc.robot_ids]
    assert all(share >= 0.0 for share in shares)
    assert math.fsum(shares) == pytest.approx(total, rel=1e-12)


@pytest.mark.parametrize('absent', [(3,), (1,), (1, 3)])
def test_a_neighbour_absent_from_the_mapping_is_reported_missing_and_its_term_dropped(
    absent: tuple[int, ...],
) -> None:
    sc = _scenario(TRACKING)
    k, t, poses = _random_state(sc, 11)
    controllers, samples = _observe_all(sc, k, t, poses)
    robot = controllers[2]
    own = samples[2]
    heard = {j: samples[j].e for j in (1, 3) if j not in absent}
    command = robot.command(own, heard)
    assert command.missing == absent
    kept = [c for c in robot.config.couplings if c.neighbour not in absent]
    expected_mu = mu(own.e, heard, robot.config.gains, kept)
    np.testing.assert_allclose(command.mu, expected_mu, rtol=1e-15, atol=1e-15)
    v, omega = control(own.pose, own.desired, own.theta_e, expected_mu, robot.config.gains)
    assert (command.v, command.omega) == pytest.approx((v, omega), rel=1e-15, abs=1e-15)
    g = robot.config.gains
    ex, ey = own.e
    share = own.theta_e**2 + g.c_xe * ex**2 + g.c_ye * ey**2
    for c in kept:
        sx, sy = own.e - heard[c.neighbour]
        share += 0.5 * (c.c_x * sx**2 + c.c_y * sy**2)
    assert command.lyapunov_share == pytest.approx(0.5 * share, rel=1e-12)


def test_a_missing_neighbour_acts_as_if_its_link_were_cut() -> None:
    sc = _scenario(TRACKING)
    cut = _with_edges([{'between': [1, 2], 'c_x': 50.0, 'c_y': 120.0}])
    k, t, poses = _random_state(sc, 12)
    _errors, _heading, inputs, *_ = _Law(cut)(t, poses)
    controllers, samples = _observe_all(sc, k, t, poses)
    command = controllers[2].command(samples[2], {1: samples[1].e})
    assert command.missing == (3,)
    assert command.v == pytest.approx(inputs[0, 1], rel=1e-12, abs=1e-12)
    assert command.omega == pytest.approx(inputs[1, 1], rel=1e-12, abs=1e-12)


def test_errors_of_robots_that_are_not_neighbours_are_ignored() -> None:
    sc = _scenario(TRACKING)
    k, t, poses = _random_state(sc, 13)
    controllers, samples = _observe_all(sc, k, t, poses)
    plain = controllers[1].command(samples[1], {2: samples[2].e})
    extra = controllers[1].command(samples[1], {2: samples[2].e, 3: np.array([9.0, -9.0])})
    assert extra.missing == () and plain.missing == ()
    assert (extra.v, extra.omega, extra.lyapunov_share) == (
        plain.v,
        plain.omega,
        plain.lyapunov_share,
    )


# --- RobotController: limits and observation -------------------------------------------------


def _initial_command(limits: Limits) -> tuple[Command, Command]:
    """Robot 1's command at t = 0 without limits and with ``limits``."""
    sc = _scenario(TRACKING)
    poses = np.stack([r.initial_pose for r in sc.robots], axis=1)
    _controllers, samples = _observe_all(sc, 0, 0.0, poses)
    heard = {2: samples[2].e}
    free = RobotController(ControllerConfig.from_scenario(sc, 1)).command(samples[1], heard)
    bounded = RobotController(ControllerConfig.from_scenario(sc, 1, limits=limits))
    return free, bounded.command(samples[1], heard)


def test_the_command_at_the_start_is_large_enough_to_test_the_limits() -> None:
    free, _ = _initial_command(Limits())
    assert abs(free.v) > 0.1 and abs(free.omega) > 0.1


@pytest.mark.parametrize(
    ('v_factor', 'omega_factor'),
    [(0.5, None), (None, 0.5), (0.25, 0.75), (2.0, 0.5), (0.5, 2.0), (2.0, 2.0)],
)
def test_the_command_is_clipped_to_the_limits_and_flagged_saturated_when_they_act(
    v_factor: float | None, omega_factor: float | None
) -> None:
    free, _ = _initial_command(Limits())
    v_max = math.inf if v_factor is None else v_factor * abs(free.v)
    omega_max = math.inf if omega_factor is None else omega_factor * abs(free.omega)
    _, bounded = _initial_command(Limits(v_max, omega_max))
    assert (bounded.v_law, bounded.omega_law) == (free.v, free.omega)
    assert bounded.v == float(np.clip(free.v, -v_max, v_max))
    assert bounded.omega == float(np.clip(free.omega, -omega_max, omega_max))
    assert abs(bounded.v) <= v_max and abs(bounded.omega) <= omega_max
    acted = (v_factor or 2.0) < 1.0 or (omega_factor or 2.0) < 1.0
    assert bounded.saturated is acted
    np.testing.assert_array_equal(bounded.mu, free.mu)
    assert bounded.lyapunov_share == free.lyapunov_share


def test_an_observation_stamped_after_its_reference_uses_the_extrapolated_reference() -> None:
    sc = _scenario(TRACKING)
    config = ControllerConfig.from_scenario(sc, 3)
    ref_t, t = step_time(400, PERIOD_NS), step_time(400, PERIOD_NS) + 0.0021
    ref = sc.virtual_centre.reference(ref_t)
    sample = RobotController(config).observe(400, t, -1.0, 2.0, 0.5, ref, ref_t)
    expected = desired_from_reference(extrapolate_reference(ref, t - ref_t), config.offset, t)
    np.testing.assert_array_equal(sample.desired.position, expected.position)
    assert sample.desired.theta == expected.theta
    np.testing.assert_array_equal(sample.e, expected.position - np.array([-1.0, 2.0]))
    # ... which is within the extrapolation error of the exact desired state at t.
    exact = sc.desired_state(3, t)
    np.testing.assert_allclose(sample.desired.position, exact.position, rtol=0, atol=1e-9)


def test_successive_observations_keep_the_heading_continuous() -> None:
    sc = _scenario('paper_coordination_connected')  # robot 1 starts at heading pi
    config = ControllerConfig.from_scenario(sc, 1)
    assert config.initial_heading == pytest.approx(math.pi)
    controller = RobotController(config)
    headings = math.pi + 0.8 * np.arange(0, 400) * 0.05  # about 2.5 turns
    got = []
    for k, heading in enumerate(headings):
        t = step_time(k, PERIOD_NS)
        ref = sc.virtual_centre.reference(t)
        got.append(controller.observe(k, t, 0.0, 0.0, wrap_angle(heading), ref, t).pose[2])
    np.testing.assert_allclose(got, headings, rtol=0, atol=1e-9)


def test_desired_from_reference_is_the_scenarios_desired_state() -> None:
    sc = _scenario(TRACKING)
    offset: Offset = sc.robot(2).offset
    for t in (0.0, 12.5, 59.0):
        ref = sc.virtual_centre.reference(t)
        got = desired_from_reference(ref, offset, t, sc.heading_track(2))
        want = sc.desired_state(2, t)
        np.testing.assert_array_equal(got.position, want.position)
        assert (got.theta, got.v, got.omega) == (want.theta, want.v, want.omega)


# --- the continued desired heading: lockstep and real time -------------------------------------

PRINTED = 'paper_tracking_connected_printed'


def test_a_config_carries_the_robots_heading_track_from_the_scenario() -> None:
    sc = _scenario(PRINTED)
    for rid in sc.robot_ids:
        assert ControllerConfig.from_scenario(sc, rid).heading is sc.heading_track(rid)


def test_lockstep_controllers_equal_the_sampled_reference_when_robots_move_backwards() -> None:
    """The printed IV-A case: at t = 0 every desired velocity points backwards in the VC frame."""
    sc = _scenario(PRINTED)
    reference = simulate_sampled(sc, t_end=2.0)
    controllers = {
        rid: RobotController(ControllerConfig.from_scenario(sc, rid)) for rid in sc.robot_ids
    }
    q = np.stack([r.initial_pose for r in sc.robots], axis=1)
    for k in range(reference.t.size):
        t = step_time(k, sc.period_ns)
        # Odometry carries the heading wrapped; unwrapping it again rounds (1e-14).
        np.testing.assert_allclose(q, reference.poses[k], rtol=0, atol=1e-9)
        ref = sc.virtual_centre.reference(t)
        samples = {
            rid: controllers[rid].observe(k, t, q[0, c], q[1, c], wrap_angle(q[2, c]), ref, t)
            for c, rid in enumerate(sc.robot_ids)
        }
        u = np.array([[*_commands(sc, controllers, samples)[rid][:2]] for rid in sc.robot_ids]).T
        np.testing.assert_allclose(u, reference.inputs[k], rtol=1e-12, atol=1e-9)
        q = arc_step(q, u[0], u[1], sc.period)


def test_real_time_observations_between_grid_times_keep_the_desired_heading_continuous() -> None:
    sc = _scenario(PRINTED)
    controller = RobotController(ControllerConfig.from_scenario(sc, 3))
    thetas = []
    for k in range(0, 12000, 7):
        ref_t = step_time(k, PERIOD_NS)
        t = ref_t + 0.0031  # an odometry stamp between two grid times
        ref = sc.virtual_centre.reference(ref_t)
        sample = controller.observe(k, t, 0.0, 0.0, 0.0, ref, ref_t)
        assert sample.desired.theta == pytest.approx(sc.desired_state(3, t).theta, abs=1e-6)
        thetas.append(sample.desired.theta)
    steps = np.diff(thetas)
    assert np.max(np.abs(steps)) < 0.05  # 60 s of a formation turning against its path
    assert thetas[-1] - thetas[0] == pytest.approx(-0.13 * 59.99 + 0.0, abs=0.2)


# --- the scenario's law and limits -----------------------------------------------------------

REALISTIC = (
    'kobuki_tracking_connected_bounded',
    'kobuki_tracking_connected_clipped',
    'kobuki_coordination_connected_bounded',
    'kobuki_coordination_connected_clipped',
    'turtlebot_hexagon_bounded',
    'turtlebot_hexagon_clipped',
)


@pytest.mark.parametrize('name', REALISTIC)
def test_a_config_carries_the_robots_law_and_limits_from_the_scenario(name: str) -> None:
    sc = _scenario(name)
    for r in sc.robots:
        config = ControllerConfig.from_scenario(sc, r.id)
        assert config.law == r.law
        assert config.limits == r.limits


def test_an_operators_limits_tighten_the_robots_bound_by_bound() -> None:
    sc = _scenario('turtlebot_hexagon_clipped')
    config = ControllerConfig.from_scenario(sc, 2, limits=Limits(v_max=0.1, omega_max=5.0))
    assert (config.limits.v_max, config.limits.omega_max) == (0.1, 2.84)
    assert config.limits.wheels == sc.robot(2).limits.wheels


@pytest.mark.parametrize('name', REALISTIC)
@pytest.mark.parametrize('seed', [None, 21, 22, 23])
def test_with_a_law_and_limits_every_command_is_the_reference_simulators_bit_for_bit(
    name: str, seed: int | None
) -> None:
    sc, k, t, poses = _state(name, None, seed)
    _errors, _heading, inputs, law_inputs, saturated = _Law(sc)(t, poses)
    controllers, samples = _observe_all(sc, k, t, poses)
    commands = _commands(sc, controllers, samples)
    for col, rid in enumerate(sc.robot_ids):
        command = commands[rid]
        assert (command.v, command.omega) == tuple(inputs[:, col])
        assert (command.v_law, command.omega_law) == tuple(law_inputs[:, col])
        assert command.saturated is bool(saturated[col])
        assert sc.robot(rid).limits.contains(command.v, command.omega)


@pytest.mark.parametrize(
    'name', ['kobuki_tracking_connected_clipped', 'turtlebot_hexagon_clipped']
)
def test_the_clipped_paper_law_saturates_at_the_start_and_the_bounded_twin_never(
    name: str,
) -> None:
    twin = name.replace('clipped', 'bounded')
    for scenario_name, expect in ((name, True), (twin, False)):
        sc = _scenario(scenario_name)
        _k, _t, poses = 0, 0.0, np.stack([r.initial_pose for r in sc.robots], axis=1)
        controllers, samples = _observe_all(sc, 0, 0.0, poses)
        flags = [c.saturated for c in _commands(sc, controllers, samples).values()]
        assert any(flags) is expect
