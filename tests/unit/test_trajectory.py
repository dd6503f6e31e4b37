"""Eq. (2): desired positions, their exact derivatives, heading, speed and turn rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.expressions import TimeFunction
from formation_ctrl.core.trajectory import (
    DesiredState,
    HeadingTrack,
    Offset,
    Reference,
    VirtualCentre,
    desired_state,
    sample_desired,
)


def _centre(x: str, y: str, theta: str) -> VirtualCentre:
    return VirtualCentre(
        *(TimeFunction.parse(s, k) for s, k in ((x, 'x'), (y, 'y'), (theta, 'th')))
    )


def _offset(x: str, y: str) -> Offset:
    return Offset(TimeFunction.parse(x, 'lx'), TimeFunction.parse(y, 'ly'))


CASES = {
    'paper IV-A': (
        _centre('3*sin(0.13*t - pi/2) + 3.5', '0.5 - 3*cos(0.13*t - pi/2)', '0.13*t - pi/2'),
        _offset('0.3', '-0.3/sqrt(3)'),
    ),
    'paper IV-B': (
        _centre('0.5 + 0.4*t', '0.5', '0'),
        _offset('0', '-0.5 - 0.2*sin(0.25*t)'),
    ),
    'everything moves': (
        _centre('0.5*t + 0.2*sin(0.3*t)', '0.1*t**2/(1 + 0.05*t**2)', '0.13*t + 0.1*sin(0.5*t)'),
        _offset('0.3*cos(0.4*t)', '-0.5 - 0.2*sin(0.25*t)'),
    ),
}


def _desired(case: str, t: float) -> DesiredState:
    centre, offset = CASES[case]
    return desired_state(centre.reference(t), *offset.evaluate(t))


@pytest.mark.parametrize('case', CASES)
@pytest.mark.parametrize('t', [0.0, 1.7, 9.3, 24.0])
def test_desired_state_matches_finite_differences_of_the_desired_position(
    case: str, t: float
) -> None:
    h = 1e-4
    now, ahead, behind = (_desired(case, t + d) for d in (0.0, h, -h))
    velocity = (ahead.position - behind.position) / (2 * h)
    acceleration = (ahead.position - 2 * now.position + behind.position) / h**2
    np.testing.assert_allclose(now.velocity, velocity, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(now.acceleration, acceleration, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(
        now.acceleration, (ahead.velocity - behind.velocity) / (2 * h), rtol=1e-7, atol=1e-9
    )
    assert now.omega == pytest.approx((ahead.theta - behind.theta) / (2 * h), rel=1e-6, abs=1e-9)
    assert now.v == pytest.approx(math.hypot(*velocity), rel=1e-8)


@pytest.mark.parametrize('case', CASES)
def test_desired_heading_points_along_the_desired_velocity(case: str) -> None:
    for t in np.linspace(0.0, 40.0, 17):
        d = _desired(case, float(t))
        assert d.v * math.cos(d.theta) == pytest.approx(d.velocity[0], abs=1e-12)
        assert d.v * math.sin(d.theta) == pytest.approx(d.velocity[1], abs=1e-12)


def test_desired_heading_is_continuous_over_full_turns() -> None:
    # The IV-A circle turns by 0.13 rad/s: after 60 s the heading has grown by 7.8 rad.
    thetas = [_desired('paper IV-A', t).theta for t in np.arange(0.0, 60.0, 0.05)]
    assert np.max(np.abs(np.diff(thetas))) < 0.01
    assert thetas[-1] - thetas[0] == pytest.approx(0.13 * 59.95, rel=1e-6)


def test_desired_position_is_equation_two() -> None:
    centre, offset = CASES['paper IV-A']
    t = 3.0
    ref = centre.reference(t)
    offset_now, _, _ = offset.evaluate(t)
    c, s = math.cos(ref.theta), math.sin(ref.theta)
    expected = ref.position + np.array([[c, -s], [s, c]]) @ offset_now
    np.testing.assert_allclose(_desired('paper IV-A', t).position, expected, atol=1e-15)


def test_counter_clockwise_circle_has_constant_speed_and_turn_rate() -> None:
    d = _desired('paper IV-A', 10.0)
    # Offset (0.3, -0.3/sqrt(3)) on a circle of radius 3 at 0.13 rad/s.
    w = np.array([0.39 + 0.13 * 0.3 / math.sqrt(3), 0.13 * 0.3])
    assert d.v == pytest.approx(float(np.linalg.norm(w)), rel=1e-12)
    assert d.omega == pytest.approx(0.13, rel=1e-12)


def test_reference_carries_the_virtual_centre_derivatives() -> None:
    centre, _ = CASES['paper IV-A']
    ref = centre.reference(0.0)
    assert isinstance(ref, Reference)
    np.testing.assert_allclose(ref.position, [0.5, 0.5], atol=1e-15)
    # At t = 0 the VC heads along -y (theta = -pi/2), and so does its velocity.
    np.testing.assert_allclose(ref.velocity, [0.0, -0.39], atol=1e-15)
    np.testing.assert_allclose(ref.acceleration, [3 * 0.13**2, 0.0], atol=1e-15)
    assert (ref.theta, ref.dtheta, ref.ddtheta) == pytest.approx((-math.pi / 2, 0.13, 0.0))


@pytest.mark.parametrize('case', CASES)
def test_vectorised_samples_equal_the_scalar_desired_states(case: str) -> None:
    centre, offset = CASES[case]
    times = np.linspace(0.0, 30.0, 7)
    batch = sample_desired(centre, offset, times)
    for k, t in enumerate(times):
        d = _desired(case, float(t))
        np.testing.assert_allclose(batch.position[:, k], d.position, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(batch.velocity[:, k], d.velocity, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(batch.acceleration[:, k], d.acceleration, atol=1e-12)
        assert batch.theta[k] == pytest.approx(d.theta, abs=1e-13)
        assert batch.v[k] == pytest.approx(d.v, abs=1e-13)
        assert batch.omega[k] == pytest.approx(d.omega, abs=1e-12)


def test_desired_state_never_modifies_its_inputs() -> None:
    centre, offset = CASES['everything moves']
    ref = centre.reference(2.0)
    parts = offset.evaluate(2.0)
    copies = [p.copy() for p in parts], ref.position.copy()
    desired_state(ref, *parts)
    for before, after in zip(copies[0], parts, strict=True):
        np.testing.assert_array_equal(before, after)
    np.testing.assert_array_equal(copies[1], ref.position)


# --- HeadingTrack: the desired heading continued along time ------------------------------------

PERIOD_NS = 5_000_000


def _spinning_track(rate: float = 2.0, steps: int = 2000) -> HeadingTrack:
    """A heading turning at ``rate`` [rad/s]: theta(t) = rate t, sampled every 5 ms."""
    t = np.arange(steps + 1) * PERIOD_NS * 1e-9
    return HeadingTrack.from_velocity(PERIOD_NS, np.cos(rate * t), np.sin(rate * t), 0.0)


def test_a_track_unwraps_its_samples_from_the_initial_branch() -> None:
    track = _spinning_track()
    np.testing.assert_allclose(track.headings, 2.0 * np.arange(2001) * 0.005, atol=1e-12)
    shifted = HeadingTrack.from_velocity(PERIOD_NS, np.ones(3), np.zeros(3), 4 * math.pi + 0.1)
    np.testing.assert_array_equal(shifted.headings, [4 * math.pi] * 3)


@pytest.mark.parametrize('t', [0.0, 0.0025, 1.2345, 9.999, 10.0])
def test_the_angle_is_the_velocity_angle_on_the_branch_of_the_continued_heading(t: float) -> None:
    track = _spinning_track()
    wrapped = math.atan2(math.sin(2.0 * t), math.cos(2.0 * t))
    assert track.angle(t, wrapped) == pytest.approx(2.0 * t, abs=1e-9)
    assert track.angle(t, wrapped + 6 * math.pi) == pytest.approx(
        track.angle(t, wrapped), abs=1e-14
    )


def test_the_angle_depends_on_the_guide_only_through_its_branch() -> None:
    track = _spinning_track()
    angle = 0.3
    assert track.angle(0.15, angle) == angle  # guide 0.3
    assert track.angle(3.0, angle) == angle + 2 * math.pi  # guide 6.0


def test_the_track_is_a_pure_function_of_time_in_any_order_of_evaluation() -> None:
    track = _spinning_track()
    times = np.random.default_rng(3).uniform(-0.1, 10.5, 500)
    first = [track.guide(float(t)) for t in times]
    again = [track.guide(float(t)) for t in times[::-1]][::-1]
    assert first == again


def test_a_track_extrapolates_with_its_end_increments_and_grows_on_demand() -> None:
    track = _spinning_track(steps=10)  # covers [0, 0.05] s
    assert track.guide(-0.01) == pytest.approx(-0.02, abs=1e-12)
    assert track.guide(1.0) == pytest.approx(2.0, abs=1e-12)
    calls: list[tuple[int, int]] = []

    def velocity(first: int, last: int) -> tuple[np.ndarray, np.ndarray]:
        calls.append((first, last))
        t = np.arange(first, last + 1) * PERIOD_NS * 1e-9
        return np.cos(-3.0 * t), np.sin(-3.0 * t)  # turns the other way from step 10 on

    grown = HeadingTrack(PERIOD_NS, _spinning_track(steps=10).headings, velocity)
    assert grown.guide(20.0) < -50.0  # followed the turn for 20 s: no jump
    assert calls[0][0] == 10 and calls[-1][1] >= 4000


def test_a_track_needs_a_period_and_two_samples() -> None:
    with pytest.raises(FormationError, match='at least two headings'):
        HeadingTrack(PERIOD_NS, np.zeros(1))
    with pytest.raises(FormationError, match='period_ns >= 1'):
        HeadingTrack(0, np.zeros(4))


def test_desired_state_with_a_track_continues_the_heading_of_a_backwards_robot() -> None:
    # The VC drives backwards (-x) while facing +x: every robot's velocity points backwards.
    centre = _centre('5 - 0.3*t', '0', '0.1*sin(t)')
    offset = _offset('0', '0')
    times = np.arange(2001, dtype=np.float64) * (PERIOD_NS * 1e-9)
    sampled = sample_desired(centre, offset, times)
    vx, vy = sampled.velocity
    track = HeadingTrack.from_velocity(PERIOD_NS, vx, vy, float(sampled.theta[0]))
    thetas = [
        desired_state(centre.reference(t), *offset.evaluate(t), heading=track, t=t).theta
        for t in np.linspace(0.0, 10.0, 997)
    ]
    assert np.max(np.abs(np.diff(thetas))) < 0.01
    assert abs(thetas[0] - math.pi) < 1e-12  # the VC-relative branch at t = 0
    without = [
        desired_state(centre.reference(t), *offset.evaluate(t)).theta
        for t in np.linspace(0.0, 10.0, 997)
    ]
    assert np.max(np.abs(np.diff(without))) > 6.0  # the old formula jumps by 2 pi
