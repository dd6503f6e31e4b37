"""The collision-avoidance filter: its QP, its guarantees at random states, its scenario key."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy.optimize import minimize

from formation_ctrl.core.controller_core import ControllerConfig, RobotController
from formation_ctrl.core.errors import FormationError, ScenarioError
from formation_ctrl.core.limits import Limits, Wheels, saturate
from formation_ctrl.core.reference import _Law
from formation_ctrl.core.safety import (
    HalfPlane,
    SafetySettings,
    barrier,
    cbf_constraints,
    look_ahead_point,
    project,
    safety_filter,
    sensed_within,
)
from formation_ctrl.core.scenario import parse_scenario
from formation_ctrl.core.timebase import step_time

from .conftest import paper_mapping

SETTINGS = SafetySettings(min_distance=0.3, sensing_radius=3.5, look_ahead=0.1, gamma=1.0)
KOBUKI = Limits(0.7, math.pi)
BURGER = Limits(0.22, 2.84, Wheels(0.033, 0.16, 6.67))
LIMITS = {'kobuki': KOBUKI, 'burger': BURGER, 'none': Limits()}


def _random_case(
    rng: np.random.Generator, limits: Limits, settings: SafetySettings = SETTINGS
) -> tuple[np.ndarray, float, float, list[tuple[int, np.ndarray]]]:
    """A pose, a command inside the limits, and 1-4 robots around it, every barrier >= 0."""
    own = np.array([*rng.uniform(-1.0, 1.0, 2), rng.uniform(-math.pi, math.pi)])
    others: list[tuple[int, np.ndarray]] = []
    while len(others) < int(rng.integers(1, 5)):
        pose = np.array([*(own[:2] + rng.uniform(-1.5, 1.5, 2)), rng.uniform(-4.0, 4.0)])
        if barrier(own, pose, settings) >= 0.0:
            others.append((int(rng.integers(1, 100)) * 10 + len(others), pose))
    speed = limits.speed_bound if math.isfinite(limits.speed_bound) else 2.0
    turn = limits.turn_bound if math.isfinite(limits.turn_bound) else 5.0
    v, omega, _ = saturate(rng.uniform(-speed, speed), rng.uniform(-turn, turn), limits)
    return own, v, omega, others


def _violation(pose: np.ndarray, v: float, omega: float, others: Any) -> float:
    """The largest relative violation of the robot's CBF constraints by (v, omega)."""
    planes, _ = cbf_constraints(pose, others, SETTINGS)
    z1, z2 = v, SETTINGS.look_ahead * omega
    worst = 0.0
    for p in planes:
        scale = abs(p.a * z1) + abs(p.b * z2) + abs(p.c) + 1e-300
        worst = max(worst, (p.a * z1 + p.b * z2 - p.c) / scale)
    return worst


# --- the filter at random states -----------------------------------------------------------------


@pytest.mark.parametrize('name', sorted(LIMITS))
@pytest.mark.parametrize('seed', range(40))
def test_after_the_filter_every_sensed_robots_constraint_holds_within_the_limits(
    name: str, seed: int
) -> None:
    limits = LIMITS[name]
    rng = np.random.default_rng(seed)
    own, v, omega, others = _random_case(rng, limits)
    out = safety_filter(own, v, omega, others, SETTINGS, limits)
    assert not out.fallback
    assert _violation(own, out.v, out.omega, others) <= 1e-9
    assert limits.contains(out.v, out.omega)
    assert out.sensed == len(others)
    assert out.margin == min(barrier(own, p, SETTINGS) for _, p in others)


@pytest.mark.parametrize('name', ['kobuki', 'burger'])
@pytest.mark.parametrize('seed', range(25))
def test_the_filtered_command_is_the_nearest_feasible_one(name: str, seed: int) -> None:
    limits = LIMITS[name]
    rng = np.random.default_rng(100 + seed)
    own, v, omega, others = _random_case(rng, limits)
    out = safety_filter(own, v, omega, others, SETTINGS, limits)
    l = SETTINGS.look_ahead  # noqa: E741
    planes, _ = cbf_constraints(own, others, SETTINGS)
    cons = [
        {'type': 'ineq', 'fun': lambda z, p=p: p.c - p.a * z[0] - p.b * z[1] * l} for p in planes
    ]
    w = limits.wheels
    bounds = [(-limits.v_max, limits.v_max), (-limits.omega_max, limits.omega_max)]
    if w is not None:
        for sa in (1.0, -1.0):
            for sb in (1.0, -1.0):
                cons.append(
                    {
                        'type': 'ineq',
                        'fun': lambda z, sa=sa, sb=sb: (
                            w.bound - sa * z[0] - sb * w.half_track * z[1]
                        ),
                    }
                )

    def cost(z: np.ndarray) -> float:
        return float((z[0] - v) ** 2 + l * l * (z[1] - omega) ** 2)

    best = minimize(cost, np.zeros(2), method='SLSQP', bounds=bounds, constraints=cons, tol=1e-14)
    assert best.success
    assert cost(np.array([out.v, out.omega])) <= best.fun + 1e-9
    assert np.hypot(out.v - best.x[0], l * (out.omega - best.x[1])) < 1e-5


def test_without_a_sensed_robot_the_filter_returns_the_same_floats() -> None:
    v, omega = 0.4321, -1.2345
    out = safety_filter(np.array([0.0, 0.0, 0.3]), v, omega, (), SETTINGS, KOBUKI)
    assert out.v is v and out.omega is omega
    assert (out.filtered, out.fallback, out.sensed, out.margin) == (False, False, 0, math.inf)


@pytest.mark.parametrize('seed', range(20))
def test_a_robot_whose_constraint_does_not_bind_changes_nothing_bit_for_bit(seed: int) -> None:
    rng = np.random.default_rng(300 + seed)
    own = np.array([0.0, 0.0, rng.uniform(-math.pi, math.pi)])
    far = np.array([*rng.uniform(2.5, 3.0, 2) * rng.choice([-1, 1], 2), 0.0])
    v, omega = rng.uniform(-0.7, 0.7), rng.uniform(-3.0, 3.0)
    out = safety_filter(own, v, omega, [(2, far)], SETTINGS, KOBUKI)
    assert out.v is v and out.omega is omega and not out.filtered


@pytest.mark.parametrize('seed', range(20))
def test_the_order_in_which_robots_are_sensed_does_not_change_a_bit(seed: int) -> None:
    rng = np.random.default_rng(400 + seed)
    own, v, omega, others = _random_case(rng, KOBUKI)
    a = safety_filter(own, v, omega, others, SETTINGS, KOBUKI)
    b = safety_filter(own, v, omega, list(reversed(others)), SETTINGS, KOBUKI)
    assert (a.v, a.omega, a.filtered) == (b.v, b.omega, b.filtered)


@pytest.mark.parametrize('seed', range(20))
def test_robots_beyond_the_binding_radius_never_change_the_command(seed: int) -> None:
    radius = SETTINGS.binding_radius(KOBUKI)
    settings = SafetySettings(0.3, radius, 0.1, 1.0)
    rng = np.random.default_rng(500 + seed)
    own, v, omega, others = _random_case(rng, KOBUKI)
    beyond = [
        (900 + n, np.array([*(own[:2] + radius * 1.0001 * np.array([c, s])), 0.0]))
        for n, (c, s) in enumerate([(1.0, 0.0), (0.0, -1.0), (-0.6, 0.8)])
    ]
    everybody = safety_filter(own, v, omega, others + beyond, settings, KOBUKI)
    sensed = sensed_within(own, others + beyond, settings.sensing_radius)
    assert [i for i, _ in sensed] == sorted(i for i, _ in others)
    within = safety_filter(own, v, omega, sensed, settings, KOBUKI)
    assert everybody.v == pytest.approx(within.v, abs=1e-12)
    assert everybody.omega == pytest.approx(within.omega, abs=1e-12)


def test_the_binding_radius_follows_from_the_largest_look_ahead_speed() -> None:
    s = math.hypot(0.7, 0.1 * math.pi)
    expected = 2 * s + math.hypot(2 * s, 0.5) + 0.2
    assert SETTINGS.binding_radius(KOBUKI) == pytest.approx(expected, rel=1e-15)
    assert SETTINGS.binding_radius(Limits()) == math.inf


@pytest.mark.parametrize(
    ('others', 'why'),
    [
        ([(2, np.array([0.2, 0.0, 0.0])), (3, np.array([-0.2, 0.0, 0.0]))], 'squeezed'),
        ([(2, np.array([0.0, 0.0, 0.0]))], 'the same look-ahead point'),
    ],
)
def test_an_infeasible_qp_stops_the_robot_and_says_so(others: Any, why: str) -> None:
    out = safety_filter(np.array([0.0, 0.0, 0.0]), 0.5, 1.0, others, SETTINGS, KOBUKI)
    assert (out.v, out.omega, out.filtered, out.fallback) == (0.0, 0.0, True, True), why
    assert out.margin < 0.0


def test_stopping_satisfies_every_constraint_while_every_barrier_is_nonnegative() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        own, _v, _w, others = _random_case(rng, KOBUKI)
        planes, margin = cbf_constraints(own, others, SETTINGS)
        assert margin >= 0.0 and all(0.0 <= p.c for p in planes)


def test_a_head_on_pair_is_slowed_and_keeps_its_distance_in_continuous_time() -> None:
    """Two robots driving at each other at 0.5 m/s, both filtered, integrated finely."""
    poses = np.array([[-2.0, 2.0], [0.0, 0.01], [0.0, math.pi]])
    dt = 1e-3
    closest = math.inf
    for _ in range(8000):
        commands = []
        for k in range(2):
            other = [(2 - k, poses[:, 1 - k].copy())]
            out = safety_filter(poses[:, k], 0.5, 0.0, other, SETTINGS, KOBUKI)
            commands.append((out.v, out.omega))
        for k, (v, omega) in enumerate(commands):
            poses[0, k] += dt * v * math.cos(poses[2, k])
            poses[1, k] += dt * v * math.sin(poses[2, k])
            poses[2, k] += dt * omega
        closest = min(closest, math.hypot(*(poses[:2, 0] - poses[:2, 1])))
        assert barrier(poses[:, 0], poses[:, 1], SETTINGS) >= -1e-3
    assert closest >= SETTINGS.min_distance


# --- the pieces --------------------------------------------------------------------------------


def test_the_look_ahead_point_is_ahead_of_the_axle() -> None:
    assert look_ahead_point([1.0, 2.0, math.pi / 2], 0.5) == pytest.approx((1.0, 2.5))


def test_the_barrier_is_the_squared_look_ahead_distance_minus_the_squared_barrier_distance() -> (
    None
):
    h = barrier([0.0, 0.0, 0.0], [1.0, 0.0, math.pi], SETTINGS)
    assert h == pytest.approx(0.8**2 - 0.5**2)


def test_sensing_keeps_the_robots_within_the_radius_sorted_by_id() -> None:
    own = [0.0, 0.0, 0.0]
    others = [(7, [1.0, 0.0, 0.0]), (3, [0.0, 2.0, 0.0]), (5, [0.0, -2.0001, 0.0])]
    assert [i for i, _ in sensed_within(own, others, 2.0)] == [3, 7]


@pytest.mark.parametrize(
    ('z', 'planes', 'expected'),
    [
        ((0.5, 0.5), [HalfPlane(1.0, 0.0, 1.0)], (0.5, 0.5)),
        ((2.0, 0.5), [HalfPlane(1.0, 0.0, 1.0)], (1.0, 0.5)),
        ((2.0, 2.0), [HalfPlane(1.0, 0.0, 1.0), HalfPlane(0.0, 1.0, 1.0)], (1.0, 1.0)),
        ((2.0, 0.0), [HalfPlane(1.0, 1.0, 1.0), HalfPlane(1.0, -1.0, 1.0)], (1.0, 0.0)),
        ((0.0, 0.0), [HalfPlane(1.0, 0.0, -1.0), HalfPlane(-1.0, 0.0, -1.0)], None),
    ],
)
def test_the_projection_onto_half_planes_is_exact(
    z: tuple[float, float], planes: list[HalfPlane], expected: tuple[float, float] | None
) -> None:
    got = project(*z, planes)
    if expected is None:
        assert got is None
    else:
        assert got == pytest.approx(expected, abs=1e-15)


@pytest.mark.parametrize('name', ['min_distance', 'sensing_radius', 'look_ahead', 'gamma'])
@pytest.mark.parametrize('value', [0.0, -1.0, math.inf, math.nan])
def test_settings_must_be_positive_numbers(name: str, value: float) -> None:
    values = {'min_distance': 0.3, 'sensing_radius': 2.0, 'look_ahead': 0.1, 'gamma': 1.0}
    values[name] = value
    with pytest.raises(FormationError, match=f'SafetySettings.{name}'):
        SafetySettings(**values)


# --- the scenario key ----------------------------------------------------------------------------


def _with_safety(safety: object, **changes: Any) -> dict[str, Any]:
    data = paper_mapping('kobuki_tracking_connected_bounded')
    data['safety'] = safety
    data['duration'] = 10.0
    data['perturbations'] = []
    data.update(changes)
    return data


def test_the_safety_key_gives_every_controller_and_the_reference_the_same_settings() -> None:
    sc = parse_scenario(
        _with_safety({'min_distance': 0.2, 'sensing_radius': 4.0, 'gamma': 2}), 'x.yaml'
    )
    assert sc.safety == SafetySettings(0.2, 4.0, 0.1, 2.0)
    assert ControllerConfig.from_scenario(sc, 2).safety == sc.safety
    assert _Law(sc).safety == sc.safety


@pytest.mark.parametrize(
    ('safety', 'match'),
    [
        ({'sensing_radius': 3.0}, r'safety\.min_distance: missing required key'),
        ({'min_distance': 0.3}, r'safety\.sensing_radius: missing required key'),
        ({'min_distance': -0.3, 'sensing_radius': 3}, r'safety\.min_distance: must be > 0'),
        ({'min_distance': 0.3, 'sensing_radius': 3, 'rate': 1}, r'safety\.rate: unknown key'),
        (
            {'min_distance': 0.3, 'sensing_radius': 0.6},
            r'safety\.sensing_radius: must be >= min_distance \+ 4 look_ahead = 0\.7 m',
        ),
        (
            {'min_distance': 0.3, 'sensing_radius': 3, 'gamma': 60},
            r'safety\.gamma: gamma \* control period = 1\.2 > 1',
        ),
        ('yes', r'safety: expected a mapping'),
    ],
)
def test_a_bad_safety_key_is_refused_with_the_reason(safety: object, match: str) -> None:
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(_with_safety(safety), 'x.yaml')


def test_robots_starting_inside_the_barrier_and_a_short_radius_are_warned_about() -> None:
    data = _with_safety({'min_distance': 0.3, 'sensing_radius': 1.0})
    data['robots'][1]['initial_pose'] = [4.75, -1.28, 0.43]
    sc = parse_scenario(data, 'x.yaml')
    assert any('robots 1 and 2 start 0.1 m apart' in w for w in sc.warnings)
    assert any('safety.sensing_radius = 1 m is below' in w for w in sc.warnings)


def test_the_controller_filters_against_the_sensed_poses_as_the_reference_does() -> None:
    data = paper_mapping('crossing_paths')
    sc = parse_scenario(data, 'crossing_paths.yaml')
    assert sc.safety is not None
    k = 60
    t = step_time(k, sc.period_ns)
    rng = np.random.default_rng(3)
    poses = np.stack([r.initial_pose for r in sc.robots], axis=1) * 0.3
    poses[2] += rng.uniform(-0.3, 0.3, 4)
    law = _Law(sc)
    _e, _th, inputs, *_ = law(t, poses)
    assert law.filtered.any()
    ref = sc.virtual_centre.reference(t)
    samples = {}
    controllers = {}
    for col, rid in enumerate(sc.robot_ids):
        controllers[rid] = RobotController(ControllerConfig.from_scenario(sc, rid))
        x, y, yaw = poses[:, col]
        samples[rid] = controllers[rid].observe(k, t, x, y, yaw, ref, t)
    for col, rid in enumerate(sc.robot_ids):
        heard = {j: samples[j].e for j in controllers[rid].config.neighbours}
        others = [(j, samples[j].pose) for j in sc.robot_ids if j != rid]
        sensed = sensed_within(samples[rid].pose, others, sc.safety.sensing_radius)
        command = controllers[rid].command(samples[rid], heard, sensed)
        assert command.filtered == law.filtered[col]
        assert command.v == pytest.approx(inputs[0, col], abs=1e-12)
        assert command.omega == pytest.approx(inputs[1, col], abs=1e-12)
