"""Robot limits and the one saturation: the feasible set, how a command is mapped into it."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.limits import FleetLimits, Limits, SaturationCounter, Wheels, saturate

BURGER = Wheels(radius=0.033, track_width=0.160, max_speed=6.67)
KINDS = {
    'none': Limits(),
    'box': Limits(0.7, math.pi),
    'speed only': Limits(v_max=0.5),
    'wheels only': Limits(wheels=BURGER),
    'box and wheels': Limits(0.22, 2.84, BURGER),
}


def _commands(seed: int, count: int = 400) -> np.ndarray:
    """Commands (2, count) from inside to far outside every feasible set above."""
    rng = np.random.default_rng(seed)
    scale = 10.0 ** rng.uniform(-3, 2, size=count)
    return rng.normal(size=(2, count)) * scale


@pytest.mark.parametrize('field', ['v_max', 'omega_max'])
@pytest.mark.parametrize('value', [0.0, -1.0, math.nan, -math.inf])
def test_a_limit_that_is_not_positive_is_refused_with_its_name(field: str, value: float) -> None:
    with pytest.raises(FormationError, match=re.escape(f'Limits.{field} must be > 0')):
        Limits(v_max=value) if field == 'v_max' else Limits(omega_max=value)


@pytest.mark.parametrize('field', ['radius', 'track_width', 'max_speed'])
@pytest.mark.parametrize(('value', 'why'), [(0.0, '> 0'), (-0.1, '> 0'), (math.inf, 'finite')])
def test_wheel_parameters_must_be_positive_and_finite(field: str, value: float, why: str) -> None:
    values = {'radius': 0.033, 'track_width': 0.16, 'max_speed': 6.67, field: value}
    with pytest.raises(FormationError, match=re.escape(f'Wheels.{field} must be {why}')):
        Wheels(**values)


@pytest.mark.parametrize(('limits', 'active'), [(k, name != 'none') for name, k in KINDS.items()])
def test_limits_are_active_when_any_bound_is_finite(limits: Limits, active: bool) -> None:
    assert limits.active is active


@pytest.mark.parametrize('name', list(KINDS))
def test_a_saturated_command_is_always_feasible(name: str) -> None:
    limits = KINDS[name]
    for v, omega in _commands(1).T:
        sv, sw, _ = saturate(float(v), float(omega), limits)
        assert limits.contains(sv, sw)


@pytest.mark.parametrize('name', list(KINDS))
def test_a_feasible_command_comes_back_bit_for_bit_and_not_flagged(name: str) -> None:
    limits = KINDS[name]
    inside = [c for c in _commands(2).T if limits.contains(float(c[0]), float(c[1]))]
    assert len(inside) > 20
    for v, omega in inside:
        assert saturate(float(v), float(omega), limits) == (float(v), float(omega), False)


@pytest.mark.parametrize('name', list(KINDS))
def test_saturating_twice_is_saturating_once(name: str) -> None:
    limits = KINDS[name]
    for v, omega in _commands(3).T:
        once = saturate(float(v), float(omega), limits)
        assert saturate(once[0], once[1], limits) == (once[0], once[1], False)


def test_a_box_clips_each_component_independently() -> None:
    limits = Limits(0.7, math.pi)
    for v, omega in _commands(4).T.tolist():
        sv, sw, acted = saturate(v, omega, limits)
        assert (sv, sw) == (min(max(v, -0.7), 0.7), min(max(omega, -math.pi), math.pi))
        assert acted is (abs(v) > 0.7 or abs(omega) > math.pi)


def test_outside_the_wheel_diamond_the_clipped_command_is_scaled_onto_its_edge() -> None:
    limits = Limits(0.22, 2.84, BURGER)
    half, bound = BURGER.half_track, BURGER.bound
    scaled = 0
    for v, omega in _commands(5).T:
        cv, cw = float(np.clip(v, -0.22, 0.22)), float(np.clip(omega, -2.84, 2.84))
        sv, sw, acted = saturate(float(v), float(omega), limits)
        if abs(cv) + half * abs(cw) <= bound:
            assert (sv, sw) == (cv, cw)
            continue
        scaled += 1
        assert acted
        # along the ray through the clipped command (curvature kept), onto the diamond's edge
        assert sv * cw == pytest.approx(sw * cv, rel=1e-12, abs=1e-300)
        assert np.sign(sv) == np.sign(cv) and np.sign(sw) == np.sign(cw)
        assert abs(sv) + half * abs(sw) == pytest.approx(bound, rel=1e-14)
        # the faster wheel turns at its limit
        wheels = ((sv + half * sw) / BURGER.radius, (sv - half * sw) / BURGER.radius)
        assert max(map(abs, wheels)) == pytest.approx(BURGER.max_speed, rel=1e-12)
    assert scaled > 50


def test_the_fleet_saturation_is_the_robot_saturation_column_by_column() -> None:
    limits = list(KINDS.values()) * 40
    commands = _commands(6, len(limits))
    before = commands.copy()
    got, acted = FleetLimits(limits).apply(commands)
    np.testing.assert_array_equal(commands, before)
    for col, lim in enumerate(limits):
        expected = saturate(float(commands[0, col]), float(commands[1, col]), lim)
        assert (float(got[0, col]), float(got[1, col]), bool(acted[col])) == expected


def test_a_fleet_without_limits_returns_a_copy_and_flags_nothing() -> None:
    commands = _commands(7, 5)
    got, acted = FleetLimits([Limits()] * 5).apply(commands)
    np.testing.assert_array_equal(got, commands)
    assert got is not commands and not acted.any()


def test_a_fleet_refuses_commands_of_the_wrong_shape() -> None:
    with pytest.raises(FormationError, match=re.escape('commands of shape (2, 3), need (2, 2)')):
        FleetLimits([Limits(), Limits()]).apply(np.zeros((2, 3)))


def test_a_nan_command_is_passed_through_not_flagged() -> None:
    v, omega, acted = saturate(math.nan, 0.1, Limits(1.0, 1.0))
    assert math.isnan(v) and omega == 0.1 and acted is False
    got, flags = FleetLimits([Limits(1.0, 1.0)]).apply(np.array([[math.nan], [0.1]]))
    assert math.isnan(got[0, 0]) and not flags[0]


def test_combined_limits_take_the_tighter_bound_of_each() -> None:
    robot = Limits(0.7, math.pi, BURGER)
    operator = Limits(v_max=0.5)
    assert robot.combined(operator) == Limits(0.5, math.pi, BURGER)
    assert operator.combined(robot) == Limits(0.5, math.pi, BURGER)


def test_two_different_drives_for_one_robot_are_refused() -> None:
    other = Wheels(0.05, 0.3, 10.0)
    with pytest.raises(FormationError, match='two different wheel limits for one robot'):
        Limits(wheels=BURGER).combined(Limits(wheels=other))


def test_speed_and_turn_bounds_include_the_wheels() -> None:
    limits = Limits(0.3, 5.0, BURGER)
    assert limits.speed_bound == pytest.approx(0.033 * 6.67)
    assert limits.turn_bound == pytest.approx(0.033 * 6.67 / 0.08)
    assert Limits().speed_bound == math.inf


@pytest.mark.parametrize(
    ('limits', 'text'),
    [
        (Limits(), 'no limits'),
        (Limits(0.7, math.pi), '|v| <= 0.7 m/s, |omega| <= 3.14159 rad/s'),
        (Limits(wheels=BURGER), '|v| + 0.08 m |omega| <= 0.22011 m/s'),
    ],
)
def test_limits_describe_themselves(limits: Limits, text: str) -> None:
    assert limits.describe().startswith(text)


def test_the_saturation_counter_counts_steps_per_robot() -> None:
    counter = SaturationCounter([3, 7])
    counter.add([True, False])
    counter.add(np.array([True, True]))
    counter.add([False, False])
    assert counter.steps == 3
    assert counter.shares() == {3: 2 / 3, 7: 1 / 3}
    assert counter.to_dict() == {'steps': 3, 'robots': {'3': 2, '7': 1}}
    assert SaturationCounter([1]).shares() == {1: 0.0}
