"""Scenario files: the paper's four cases load, and every invalid input is a ScenarioError."""

from __future__ import annotations

import dataclasses
import math
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from formation_ctrl.core.control_law import Coupling, RobotGains, error_jacobian
from formation_ctrl.core.errors import ExpressionError, ScenarioError
from formation_ctrl.core.scenario import (
    MIN_DESIRED_SPEED,
    PeriodAnalysis,
    _check_period,
    check_period,
    fastest_mode,
    load_scenario,
    max_stable_period,
    parse_scenario,
    period_analysis,
    read_scenario_text,
    scenario_digest,
)
from formation_ctrl.core.timebase import step_time

from .conftest import CONFIG, PAPER_CASES, paper_mapping

SOURCE = 'under_test.yaml'
Mutation = Callable[[dict[str, Any]], None]


def _set(path: str, value: object) -> Mutation:
    """A mutation that sets a dotted/indexed key path, e.g. 'robots[1].gains.c_theta'."""
    keys = [int(k) if k.isdigit() else k for k in re.findall(r'[^.\[\]]+', path)]

    def mutate(data: dict[str, Any]) -> None:
        node: Any = data
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = value

    return mutate


def _delete(path: str) -> Mutation:
    keys = [int(k) if k.isdigit() else k for k in re.findall(r'[^.\[\]]+', path)]

    def mutate(data: dict[str, Any]) -> None:
        node: Any = data
        for key in keys[:-1]:
            node = node[key]
        del node[keys[-1]]

    return mutate


def _all(*mutations: Mutation) -> Mutation:
    def mutate(data: dict[str, Any]) -> None:
        for m in mutations:
            m(data)

    return mutate


def _append(path: str, value: object) -> Mutation:
    def mutate(data: dict[str, Any]) -> None:
        data[path].append(value)

    return mutate


@pytest.mark.parametrize('name', PAPER_CASES)
def test_the_paper_scenarios_load_and_describe_themselves(name: str) -> None:
    sc = load_scenario(CONFIG / f'{name}.yaml')
    assert sc.name == name
    assert sc.control_rate == 200.0
    assert sc.period_ns == 5_000_000
    assert sc.period == 0.005
    assert sc.robot_ids == (1, 2, 3)
    assert sc.variant
    assert not sc.wrap_heading_error
    assert sc.text.startswith('#')
    assert sc.source.endswith(f'{name}.yaml')
    assert sc.is_coordination == name.startswith('paper_coordination')


def test_the_tracking_scenario_uses_the_counter_clockwise_variant() -> None:
    sc = load_scenario(CONFIG / 'paper_tracking_connected.yaml')
    assert 'counter-clockwise' in sc.variant
    ref = sc.virtual_centre.reference(5.0)
    # The tangent direction of the path equals the VC heading (no side slip).
    assert math.atan2(ref.velocity[1], ref.velocity[0]) == pytest.approx(ref.theta, abs=1e-12)


def test_the_fixed_triangle_is_equilateral_with_side_0_6_m() -> None:
    sc = load_scenario(CONFIG / 'paper_tracking_connected.yaml')
    ls = [r.offset.evaluate(0.0)[0] for r in sc.robots]
    sides = [np.linalg.norm(ls[a] - ls[b]) for a, b in ((0, 1), (1, 2), (0, 2))]
    np.testing.assert_allclose(sides, 0.6, rtol=1e-12)
    np.testing.assert_allclose(np.mean(ls, axis=0), 0.0, atol=1e-15)


def test_the_connected_graph_is_the_path_1_2_3_and_couplings_are_symmetric() -> None:
    sc = load_scenario(CONFIG / 'paper_tracking_connected.yaml')
    assert sc.couplings(1) == (Coupling(2, 50.0, 120.0),)
    assert sc.couplings(2) == (Coupling(1, 50.0, 120.0), Coupling(3, 45.0, 110.0))
    assert sc.couplings(3) == (Coupling(2, 45.0, 110.0),)
    assert sc.components() == [(1, 2, 3)]
    assert load_scenario(CONFIG / 'paper_tracking_disconnected.yaml').components() == [
        (1,),
        (2,),
        (3,),
    ]


def test_the_perturbation_acts_at_the_first_step_at_or_after_its_time() -> None:
    sc = load_scenario(CONFIG / 'paper_tracking_connected.yaml')
    steps = sc.perturbation_steps()
    assert list(steps) == [5000]
    assert step_time(5000, sc.period_ns) == 25.0
    (p,) = steps[5000]
    assert (p.time, p.robot, p.dx, p.dy, p.dtheta) == (25.0, 1, 1.0, -0.5, 0.0)
    assert list(sc.perturbation_steps(3_000_000)) == [8334]  # 8333 * 3 ms < 25 s


def test_step_time_uses_integer_nanoseconds() -> None:
    assert step_time(3, 5_000_000) == (3 * 5_000_000) * 1e-9
    assert step_time(10**7, 5_000_000) == 50_000.0


def test_numpy_scalars_are_accepted_wherever_numbers_are(tracking_mapping: dict) -> None:
    tracking_mapping['duration'] = np.float64(26.0)
    tracking_mapping['control_rate'] = np.int64(200)
    robot = tracking_mapping['robots'][0]
    robot['id'] = np.int64(1)
    robot['initial_pose'] = list(np.array([4.65, -1.28, 0.43]))
    robot['gains'] = {k: np.float32(v) for k, v in robot['gains'].items()}
    robot['offset']['x'] = np.float64(-0.3)
    tracking_mapping['edges'][0]['c_x'] = np.float64(50.0)
    sc = parse_scenario(tracking_mapping, SOURCE)
    assert sc.robot(1).gains.c_ye == 30.0
    assert isinstance(sc.robot(1).id, int)


def test_ints_and_floats_and_expression_strings_are_all_numbers(tracking_mapping: dict) -> None:
    tracking_mapping['control_rate'] = 200
    tracking_mapping['virtual_centre']['theta'] = '0.13*t - pi/2'
    tracking_mapping['robots'][2]['offset'] = {'x': 0, 'y': 0.34641016151377546}
    sc = parse_scenario(tracking_mapping, SOURCE)
    assert sc.robot(3).offset.evaluate(1.0)[0][1] == pytest.approx(0.6 / math.sqrt(3))


def test_the_same_edge_listed_twice_with_equal_gains_is_merged(tracking_mapping: dict) -> None:
    tracking_mapping['edges'].append({'between': [2, 1], 'c_x': 50.0, 'c_y': 120})
    sc = parse_scenario(tracking_mapping, SOURCE)
    assert len(sc.edges) == 2
    assert sc.couplings(1) == (Coupling(2, 50.0, 120.0),)


def test_defaults_of_the_optional_keys(tracking_mapping: dict) -> None:
    for key in ('description', 'heading_error', 'edges', 'perturbations'):
        del tracking_mapping[key]
    del tracking_mapping['virtual_centre']['variant']
    sc = parse_scenario(tracking_mapping, SOURCE)
    assert (sc.description, sc.variant, sc.edges, sc.perturbations) == ('', '', (), ())
    assert not sc.wrap_heading_error


def test_wrapped_heading_policy_is_recorded(tracking_mapping: dict) -> None:
    tracking_mapping['heading_error'] = 'wrapped'
    assert parse_scenario(tracking_mapping, SOURCE).wrap_heading_error


def test_coordination_allows_zero_tracking_gains(tracking_mapping: dict) -> None:
    for robot in tracking_mapping['robots']:
        robot['gains']['c_xe'] = 0
        robot['gains']['c_ye'] = 0.0
    assert parse_scenario(tracking_mapping, SOURCE).is_coordination


INVALID: list[tuple[str, Mutation, str]] = [
    ('format_version 2', _set('format_version', 2), r'format_version: unsupported .*\(got 2\)'),
    ('format_version true', _set('format_version', True), r'format_version: unsupported'),
    ('format_version missing', _delete('format_version'), r'format_version: missing'),
    ('unknown top key', _set('gain', 1.0), r'gain: unknown key'),
    ('unknown robot key', _set('robots[0].colour', 'red'), r'robots\[0\]\.colour: unknown key'),
    ('unknown gain', _set('robots[1].gains.c_z', 1.0), r'robots\[1\]\.gains\.c_z: unknown key'),
    ('unknown edge key', _set('edges[0].weight', 1.0), r'edges\[0\]\.weight: unknown key'),
    (
        'unknown VC key',
        _set('virtual_centre.z', '0'),
        r'virtual_centre\.z: unknown key',
    ),
    ('unknown offset key', _set('robots[2].offset.z', 0), r'robots\[2\]\.offset\.z: unknown key'),
    (
        'unknown perturbation key',
        _set('perturbations[0].dz', 1.0),
        r'perturbations\[0\]\.dz: unknown key',
    ),
    ('missing gains', _delete('robots[0].gains.c_ye'), r'robots\[0\]\.gains\.c_ye: missing'),
    ('missing robots', _delete('robots'), r'robots: missing required key'),
    ('no robots', _set('robots', []), r'robots: at least one robot'),
    ('robots not a list', _set('robots', {'id': 1}), r'robots: expected a list'),
    (
        'unknown robot in edge',
        _set('edges[1].between', [2, 7]),
        r'edges\[1\]\.between\[1\]: unknown robot id \(got 7\)',
    ),
    ('edge of one robot', _set('edges[0].between', [1]), r'edges\[0\]\.between: expected two'),
    ('duplicate id', _set('robots[2].id', 1), r'robots\[2\]\.id: duplicate robot id .*\(got 1\)'),
    ('id zero', _set('robots[0].id', 0), r'robots\[0\]\.id: robot ids must be integers >= 1'),
    ('id not integer', _set('robots[0].id', 1.5), r'robots\[0\]\.id: expected an integer'),
    ('id is a bool', _set('robots[0].id', True), r'robots\[0\]\.id: expected an integer'),
    ('id is a string', _set('robots[0].id', '1'), r'robots\[0\]\.id: expected an integer'),
    ('self-loop', _set('edges[0].between', [2, 2]), r'edges\[0\]\.between: self-loop'),
    (
        'negative tracking gain',
        _set('robots[0].gains.c_xe', -5.0),
        r'robots\[0\]\.gains\.c_xe: gain must be >= 0 \(got -5\.0\)',
    ),
    (
        'negative coupling gain',
        _set('edges[1].c_y', -110),
        r'edges\[1\]\.c_y: gain must be >= 0 \(got -110\)',
    ),
    (
        'zero heading gain',
        _set('robots[1].gains.c_theta', 0.0),
        r'robots\[1\]\.gains\.c_theta: gain must be > 0 \(got 0\.0\)',
    ),
    (
        'negative heading gain',
        _set('robots[1].gains.c_theta', -0.5),
        r'robots\[1\]\.gains\.c_theta: gain must be > 0',
    ),
    (
        'asymmetric gains',
        _append('edges', {'between': [2, 1], 'c_x': 40.0, 'c_y': 120.0}),
        r'edges\[2\]: asymmetric gains: C_21 = diag\(40\.0, 120\.0\) but edges\[0\] gives C_12',
    ),
    ('nan duration', _set('duration', math.nan), r'duration: number must be finite \(got nan\)'),
    ('inf rate', _set('control_rate', math.inf), r'control_rate: number must be finite'),
    ('zero duration', _set('duration', 0), r'duration: duration must be > 0'),
    ('negative rate', _set('control_rate', -200.0), r'control_rate: control rate must be > 0'),
    ('tiny rate', _set('control_rate', 1e-300), r'control_rate: control rate must be within'),
    ('huge rate', _set('control_rate', 1e300), r'control_rate: control rate must be within'),
    (
        'duration overflowing the step count',
        _set('duration', 1e308),
        r'duration: 1e\+308 s x 200 Hz x 3 robots exceeds 2e\+07 robot-steps',
    ),
    ('huge integer duration', _set('duration', 10**400), r'duration: number too large \(got'),
    ('bool duration', _set('duration', True), r'duration: expected a number \(got True\)'),
    ('bool gain', _set('robots[0].gains.c_xe', False), r'robots\[0\]\.gains\.c_xe: expected a'),
    ('huge gain', _set('edges[0].c_y', 1e300), r'edges\[0\]\.c_y: gain must be <= 1e\+06'),
    (
        'huge heading',
        _set('robots[0].initial_pose', [0.0, 0.0, 1e308]),
        r'robots\[0\]\.initial_pose\[2\]: \|value\| must be <= 1e\+06',
    ),
    (
        'huge VC heading',
        _set('virtual_centre.theta', 1e308),
        r'virtual_centre\.theta: value 1e\+308 at t = 0 s exceeds the limit 1e\+06',
    ),
    (
        'huge VC speed',
        _set('virtual_centre.x', '1e7*t'),
        r'virtual_centre\.x: .* exceeds the limit 1e\+06',
    ),
    ('huge id', _set('robots[0].id', 10**400), r'robots\[0\]\.id: robot ids must be'),
    (
        'non-smooth expression',
        _set('robots[1].offset.x', 'sqrt((t - 10)**2)'),
        r'robots\[1\]\.offset\.x: not smooth: sympy rewrites it as .*Abs\(t - 10\)',
    ),
    (
        'deeply nested expression',
        _set('virtual_centre.y', 'sin(' * 40 + 't' + ')' * 40),
        r'virtual_centre\.y: expression nested deeper than 20 levels',
    ),
    ('string duration', _set('duration', '60'), r"duration: expected a number \(got '60'\)"),
    (
        'nan pose',
        _set('robots[1].initial_pose', [0.0, math.nan, 0.0]),
        r'robots\[1\]\.initial_pose\[1\]: number must be finite',
    ),
    (
        'short pose',
        _set('robots[1].initial_pose', [0.0, 1.0]),
        r'robots\[1\]\.initial_pose: expected',
    ),
    (
        'inf gain',
        _set('robots[2].gains.c_ye', math.inf),
        r'robots\[2\]\.gains\.c_ye: number must be',
    ),
    ('nan coupling', _set('edges[0].c_x', math.nan), r'edges\[0\]\.c_x: number must be finite'),
    (
        'nan perturbation',
        _set('perturbations[0].dx', math.nan),
        r'perturbations\[0\]\.dx: number must be finite',
    ),
    ('nan offset', _set('robots[0].offset.x', math.nan), r'robots\[0\]\.offset\.x: non-finite'),
    ('inf VC', _set('virtual_centre.y', -math.inf), r'virtual_centre\.y: non-finite'),
    (
        'non-finite expression',
        _set('virtual_centre.x', 'log(0) + t'),
        r'virtual_centre\.x: expression is not finite',
    ),
    (
        'expression overflows during the run',
        _set('robots[1].offset.y', '0.1*exp(50*t)'),
        r'robots\[1\]\.offset\.y: .* at t=1[0-9.]* s: .*not finite',
    ),
    (
        'expression outside its domain during the run',
        _set('robots[0].offset.x', 'sqrt(5 - t) - 2'),
        r'robots\[0\]\.offset\.x: .* at t=5\.0[0-9]* s',
    ),
    ('name not allowed', _set('robots[0].offset.y', 'x'), r"robots\[0\]\.offset\.y: name 'x'"),
    ('attribute', _set('virtual_centre.theta', 'math.pi'), r'virtual_centre\.theta: attribute'),
    ('other call', _set('virtual_centre.x', 'abs(t)'), r"virtual_centre\.x: call of 'abs'"),
    ('lambda', _set('virtual_centre.x', '(lambda: 1)()'), r'virtual_centre\.x: call of lambda'),
    (
        'comprehension',
        _set('virtual_centre.x', '[t for t in (1,)]'),
        r'virtual_centre\.x: comprehension',
    ),
    ('string literal', _set('virtual_centre.y', "'0.5'"), r"virtual_centre\.y: constant '0\.5'"),
    ('list value', _set('virtual_centre.y', [0.5]), r'virtual_centre\.y: expected a number'),
    (
        'desired speed reaching zero',
        _all(
            _set('virtual_centre.x', '0.4*t - 0.02*t**2'),
            _set('virtual_centre.y', 0.5),
            _set('virtual_centre.theta', 0),
        ),
        r'robots\[0\] \(id 1\): desired speed v\^d = [0-9.e-]+ m/s at t = 10 s comes within '
        r'min_desired_speed = 0\.01 m/s of zero',
    ),
    (
        'desired speed dipping between two control steps',
        _all(
            _set('virtual_centre.x', '0.2*(t - 10.0025)**2'),
            _set('virtual_centre.y', 0.5),
            _set('virtual_centre.theta', 0),
            _set('min_desired_speed', 0.0005),
        ),
        r'robots\[0\] \(id 1\): desired speed v\^d may dip to [0-9.e-]+ m/s between '
        r't = 10 and 10\.005 s',
    ),
    (
        'desired heading turning too fast for the period',
        _set('virtual_centre.theta', '200*t'),
        r'robots\[0\] \(id 1\): the desired heading turns too fast for the control period',
    ),
    ('min_desired_speed zero', _set('min_desired_speed', 0), r'min_desired_speed: must be'),
    ('min_desired_speed a bool', _set('min_desired_speed', True), r'min_desired_speed: expected'),
    (
        'perturbation of an unknown robot',
        _set('perturbations[0].robot', 4),
        r'perturbations\[0\]\.robot: unknown robot id \(got 4\)',
    ),
    (
        'perturbation turning half a turn or more',
        _set('perturbations[0].dtheta', 4.0),
        r'perturbations\[0\]\.dtheta: .*3.*\(got 4(\.0)?\)',
    ),
    (
        'perturbation after the end',
        _set('perturbations[0].time', 26.5),
        r'perturbations\[0\]\.time: time must be within \[0, duration = 26\.0\] s \(got 26\.5\)',
    ),
    (
        'perturbation before the start',
        _set('perturbations[0].time', -1.0),
        r'perturbations\[0\]\.time: time must be within',
    ),
    (
        'control period too long for the gains',
        _set('control_rate', 100.0),
        r'control_rate: control period 10 ms is too long for the gains: max stable period 5\.3',
    ),
    ('bad heading policy', _set('heading_error', 'sometimes'), r'heading_error: expected one of'),
    ('name not a string', _set('name', 3), r'name: expected a string \(got 3\)'),
]


@pytest.mark.parametrize(
    ('mutate', 'match'), [c[1:] for c in INVALID], ids=[c[0] for c in INVALID]
)
def test_every_invalid_scenario_is_a_scenario_error_naming_file_key_and_value(
    tracking_mapping: dict, mutate: Mutation, match: str
) -> None:
    mutate(tracking_mapping)
    with pytest.raises(ScenarioError, match=re.escape(SOURCE) + ': ' + match) as caught:
        parse_scenario(tracking_mapping, SOURCE)
    assert str(caught.value).startswith(f'{SOURCE}: ')


def test_a_mapping_is_required_at_the_top_level() -> None:
    with pytest.raises(
        ScenarioError, match=r'under_test\.yaml: \(top level\): expected a mapping'
    ):
        parse_scenario([1, 2], SOURCE)


def test_expression_problems_are_expression_errors(tracking_mapping: dict) -> None:
    tracking_mapping['virtual_centre']['x'] = 'x'
    with pytest.raises(ExpressionError, match=r'under_test\.yaml: virtual_centre\.x: name'):
        parse_scenario(tracking_mapping, SOURCE)


def test_yaml_syntax_errors_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / 'broken.yaml'
    path.write_text('format_version: 1\nrobots: [\n', encoding='utf-8')
    with pytest.raises(ScenarioError, match=r'broken\.yaml: invalid YAML'):
        load_scenario(path)


def test_a_missing_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r'nothing\.yaml: cannot read scenario'):
        load_scenario(tmp_path / 'nothing.yaml')


def test_yaml_nan_and_inf_are_rejected(tmp_path: Path) -> None:
    text = (CONFIG / 'paper_tracking_connected.yaml').read_text(encoding='utf-8')
    path = tmp_path / 'nan.yaml'
    path.write_text(text.replace('c_xe: 3.0', 'c_xe: .nan'), encoding='utf-8')
    with pytest.raises(ScenarioError, match=r'nan\.yaml: robots\[1\]\.gains\.c_xe: number must'):
        load_scenario(path)
    path.write_text(text.replace('dx: 1.0', 'dx: -.inf'), encoding='utf-8')
    with pytest.raises(ScenarioError, match=r'perturbations\[0\]\.dx: number must be finite'):
        load_scenario(path)


def test_the_desired_speed_threshold_defaults_to_one_centimetre_per_second(
    tracking_mapping: dict,
) -> None:
    assert MIN_DESIRED_SPEED == 0.01
    assert parse_scenario(tracking_mapping, SOURCE).min_desired_speed == 0.01
    tracking_mapping['min_desired_speed'] = 0.3
    assert parse_scenario(tracking_mapping, SOURCE).min_desired_speed == 0.3
    tracking_mapping['min_desired_speed'] = 0.36  # IV-A's desired speeds dip to 0.345 m/s
    with pytest.raises(ScenarioError, match=r'within min_desired_speed = 0\.36 m/s of zero'):
        parse_scenario(tracking_mapping, SOURCE)


@pytest.mark.parametrize(
    ('name', 'rho', 'limit_ms'),
    [
        ('paper_tracking_connected', 373.2, 5.359),
        ('paper_tracking_disconnected', 30.0, 66.67),
        ('paper_coordination_connected', 142.7, 9.002),
        ('paper_coordination_disconnected', 0.5, 4000.0),
    ],
)
def test_fastest_mode_and_max_stable_period_of_the_paper_cases(
    name: str, rho: float, limit_ms: float
) -> None:
    sc = load_scenario(CONFIG / f'{name}.yaml')
    assert fastest_mode(sc) == pytest.approx(rho, rel=1e-3)
    assert max_stable_period(sc) * 1e3 == pytest.approx(limit_ms, rel=1e-3)


@pytest.mark.parametrize('name', ['paper_tracking_connected', 'paper_coordination_connected'])
def test_five_ms_passes_and_ten_ms_is_rejected_for_the_paper_gains(name: str) -> None:
    sc = load_scenario(CONFIG / f'{name}.yaml')
    check_period(sc, 5_000_000)
    with pytest.raises(ScenarioError, match=r'period: control period 10 ms is too long'):
        check_period(sc, 10_000_000)


def test_the_period_check_can_be_skipped_explicitly(tracking_mapping: dict) -> None:
    tracking_mapping['control_rate'] = 100.0
    sc = parse_scenario(tracking_mapping, SOURCE, check_period=False)
    assert sc.period_ns == 10_000_000


def test_the_paper_mapping_helper_returns_fresh_copies() -> None:
    a = paper_mapping('paper_tracking_connected')
    a['robots'].clear()
    assert paper_mapping('paper_tracking_connected')['robots']


# --- the desired heading is continued along time: cases the theorems cover ----------------------

ACCEPTED: dict[str, dict[str, Any]] = {
    'a centre driving backwards': {
        'virtual_centre': {'x': '5 - 0.3*t', 'y': 0.5, 'theta': 0},
    },
    'a formation rotating relative to its figure-eight path': {
        'virtual_centre': {'x': '4*sin(0.1*t)', 'y': '2*sin(0.2*t)', 'theta': '0.25*t'},
    },
    'a 0.03 m/s line': {
        'virtual_centre': {'x': '0.03*t', 'y': 0, 'theta': 0},
    },
    'a centre spinning in place with the robots on a circle around it': {
        'virtual_centre': {'x': 1.0, 'y': 1.0, 'theta': '0.2*t'},
    },
}


def _accepted(tracking_mapping: dict, case: str) -> dict:
    tracking_mapping['virtual_centre'] = dict(ACCEPTED[case]['virtual_centre'])
    return tracking_mapping


def _heading_is_the_continued_velocity_angle(sc: Any, times: np.ndarray) -> None:
    for robot in sc.robots:
        thetas = np.array([sc.desired_state(robot.id, float(t)).theta for t in times])
        velocities = np.array([sc.desired_state(robot.id, float(t)).velocity for t in times])
        speeds = np.hypot(velocities[:, 0], velocities[:, 1])
        np.testing.assert_allclose(np.cos(thetas), velocities[:, 0] / speeds, atol=1e-12)
        np.testing.assert_allclose(np.sin(thetas), velocities[:, 1] / speeds, atol=1e-12)
        assert np.max(np.abs(np.diff(thetas))) < 0.1  # no 2 pi jumps


@pytest.mark.parametrize('case', ACCEPTED)
def test_scenarios_the_theorems_cover_load_with_a_continuous_desired_heading(
    tracking_mapping: dict, case: str
) -> None:
    sc = parse_scenario(_accepted(tracking_mapping, case), SOURCE)
    assert sc.warnings == ()
    _heading_is_the_continued_velocity_angle(sc, np.linspace(0.0, sc.duration, 521))


@pytest.mark.parametrize('case', [c for c in ACCEPTED if 'line' not in c])
def test_a_robot_moving_backwards_in_the_centre_frame_is_no_longer_refused(
    tracking_mapping: dict, case: str
) -> None:
    sc = parse_scenario(_accepted(tracking_mapping, case), SOURCE)
    times = sc.validation_times()
    forward = [sc.sample_desired(r.id, times).forward for r in sc.robots]
    assert min(float(np.min(f)) for f in forward) <= 0.0  # the old heading-branch refusal


def test_the_printed_iv_a_case_loads_and_moves_backwards_in_the_centre_frame_at_t0() -> None:
    sc = load_scenario(CONFIG / 'paper_tracking_connected_printed.yaml')
    twin = load_scenario(CONFIG / 'paper_tracking_disconnected_printed.yaml')
    assert twin.edges == () and twin.robot_ids == sc.robot_ids
    ref = sc.virtual_centre.reference(0.0)
    np.testing.assert_allclose(ref.position, [0.5, 0.5], atol=1e-15)
    np.testing.assert_allclose(ref.velocity, [0.0, 0.39], atol=1e-15)  # +y, heading -y
    for robot in sc.robots:
        assert sc.sample_desired(robot.id, np.array([0.0])).forward[0] < 0.0
    _heading_is_the_continued_velocity_angle(sc, np.linspace(0.0, 60.0, 1201))
    assert max_stable_period(sc) * 1e3 == pytest.approx(5.365, rel=2e-3)


def test_the_first_desired_heading_is_the_centre_relative_one_of_the_old_formula() -> None:
    for name in PAPER_CASES:
        sc = load_scenario(CONFIG / f'{name}.yaml')
        for robot in sc.robots:
            old = sc.sample_desired(robot.id, np.array([0.0])).theta[0]
            assert sc.desired_state(robot.id, 0.0).theta == pytest.approx(old, abs=1e-12)


@pytest.mark.parametrize('name', [*PAPER_CASES, 'ten_robots_ring'])
def test_existing_scenarios_keep_the_desired_heading_of_the_centre_relative_formula(
    name: str,
) -> None:
    sc = load_scenario(CONFIG / f'{name}.yaml')
    times = sc.validation_times()[::50]
    for robot in sc.robots:
        old = sc.sample_desired(robot.id, times).theta
        new = [sc.desired_state(robot.id, float(t)).theta for t in times]
        np.testing.assert_allclose(new, old, rtol=0, atol=1e-12)


def test_the_trajectories_are_checked_at_every_control_step(tracking_mapping: dict) -> None:
    sc = parse_scenario(tracking_mapping, SOURCE)
    times = sc.validation_times()
    assert times.size == sc.step_count + 1 == 26 * 200 + 1
    assert times[1] == step_time(1, sc.period_ns) and times[-1] == 26.0


# --- hypotheses lost: warned, not silent ------------------------------------------------------


def _gains(data: dict, robot: int, **gains: float) -> dict:
    data['robots'][robot]['gains'].update(gains)
    return data


def test_the_paper_cases_and_the_ring_lose_no_hypothesis() -> None:
    for name in (*PAPER_CASES, 'ten_robots_ring', 'paper_tracking_connected_printed'):
        assert load_scenario(CONFIG / f'{name}.yaml').warnings == ()


@pytest.mark.parametrize(('zero', 'other', 'value'), [('c_xe', 'c_ye', 30), ('c_ye', 'c_xe', 5)])
def test_one_tracking_axis_zero_warns_that_theorem_3_1_is_lost_and_what_still_holds(
    tracking_mapping: dict, zero: str, other: str, value: int
) -> None:
    sc = parse_scenario(_gains(tracking_mapping, 0, **{zero: 0.0}), SOURCE)
    (warning,) = sc.warnings
    assert warning.startswith(
        f'{SOURCE}: robots[0].gains (id 1): {zero} = 0 but {other} = {value}'
    )
    assert 'outside Theorem 3.1 (needs c_xe > 0 and c_ye > 0 for every robot)' in warning
    assert 'still guaranteed' in warning and 'V never increases' in warning
    # Robot 1 is coupled to tracking robots along both axes: everything still tracks.
    assert 'along x: e -> 0 for every robot; along y: e -> 0 for every robot' in warning
    assert len(warning) < 1024


def test_without_coupling_a_lost_tracking_axis_leaves_that_robot_without_convergence(
    mapping_of: Callable[[str], dict],
) -> None:
    data = _gains(mapping_of('paper_tracking_disconnected'), 0, c_xe=0.0)
    (warning,) = parse_scenario(data, SOURCE).warnings
    assert 'along x: e -> 0 for robots 2, 3; no convergence of e for robots 1' in warning


def test_robots_without_tracking_gains_among_tracking_ones_are_warned(
    tracking_mapping: dict,
) -> None:
    (warning,) = parse_scenario(_gains(tracking_mapping, 2, c_xe=0, c_ye=0), SOURCE).warnings
    assert 'robots[2].gains (id 3): C^e = 0 for robots 3 while others track' in warning
    assert 'e -> 0 for every robot' in warning  # robot 3 hangs on robot 2


def test_an_edge_with_one_axis_zero_under_the_coordination_law_loses_theorem_3_2(
    mapping_of: Callable[[str], dict],
) -> None:
    data = mapping_of('paper_coordination_connected')
    data['edges'][0]['c_x'] = 0.0
    (warning,) = parse_scenario(data, SOURCE).warnings
    assert warning.startswith(f'{SOURCE}: edges[0] (1-2): c_x = 0 but c_y = 120: outside')
    assert 'Theorem 3.2 (needs c_ij^x > 0 and c_ij^y > 0' in warning
    assert 'along x: equal e (coordination) within {2, 3}; no convergence of e for robots 1' in (
        warning
    )
    assert 'along y: equal e (coordination) within {1, 2, 3}' in warning


def test_an_edge_with_one_axis_zero_is_fine_under_theorem_3_1(tracking_mapping: dict) -> None:
    tracking_mapping['edges'][0]['c_x'] = 0.0
    assert parse_scenario(tracking_mapping, SOURCE).warnings == ()


# --- total validation: files, YAML, sizes ---------------------------------------------------


def _file(tmp_path: Path, content: str | bytes, name: str = 'case.yaml') -> Path:
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding='utf-8')
    return path


def _refused(path: Path | str, match: str) -> str:
    start = time.perf_counter()
    with pytest.raises(ScenarioError, match=match) as caught:
        load_scenario(path)
    assert time.perf_counter() - start < 5.0
    message = str(caught.value)
    assert message.startswith(f'{path}: ') and len(message) < 1024
    return message


BOMB = '\n'.join(
    ['a0: &a0 [x, x, x, x, x, x, x, x, x]']
    + [f'a{k}: &a{k} [' + ', '.join([f'*a{k - 1}'] * 9) + ']' for k in range(1, 10)]
)


@pytest.mark.parametrize(
    ('content', 'match'),
    [
        (b'\xff\xfeformat_version: 1\n', r'not UTF-8 text \(byte 0xff at offset 0\)'),
        (b'name: "caf\xe9"\n', r'not UTF-8 text \(byte 0xe9 at offset 10\)'),
        ('[' * 5000 + ']' * 5000, r'invalid YAML \(.*exceeded maximum nesting depth'),
        ('[' * 40 + ']' * 40, r'YAML nested deeper than 32 levels'),
        (''.join(f'{" " * k}a:\n' for k in range(60)) + ' ' * 60 + 'b: 1\n', r'nested deeper'),
        (BOMB, r'YAML has more than 200000 nodes with its aliases expanded'),
        ('a: &a [1, *a]\n', r'YAML alias \*a refers to a node that contains it'),
        ('a: *nothing\n', r'invalid YAML \(found undefined alias at line 1, column 4\)'),
        ('a: 1\n---\nb: 2\n', r'invalid YAML \(expected a single document'),
        ('a: !!python/object:os.system {}\n', r'invalid YAML'),
        ('format_version: 1\x00\n', r'invalid YAML'),
    ],
    ids=[
        'BOM of UTF-16',
        'Latin-1 text',
        'very deep flow nesting',
        'deep flow nesting',
        'deep block nesting',
        'alias bomb',
        'recursive alias',
        'undefined alias',
        'two documents',
        'python tag',
        'NUL byte',
    ],
)
def test_hostile_files_are_refused_quickly_with_a_short_message(
    tmp_path: Path, content: str | bytes, match: str
) -> None:
    _refused(_file(tmp_path, content), match)


def test_a_small_alias_bomb_under_a_key_gives_a_short_message(tmp_path: Path) -> None:
    text = (CONFIG / 'paper_tracking_connected.yaml').read_text(encoding='utf-8')
    bomb = '\n'.join(line for line in BOMB.splitlines()[:5])  # 9**4 = 6561 leaves
    text = bomb.replace('a0:', 'x0:', 1) + '\n' + text.replace('edges:', 'edges: *a4\nold:', 1)
    message = _refused(_file(tmp_path, text), r'unknown key|edges')
    assert len(message) < 300


def test_special_files_directories_and_huge_files_are_refused(tmp_path: Path) -> None:
    _refused('/dev/zero', r'not a regular file')
    _refused(tmp_path, r'not a regular file')
    _refused(_file(tmp_path, 'a' * (3 * 1024 * 1024)), r'file larger than 2097152 bytes')


def test_a_bool_is_never_a_number(tmp_path: Path) -> None:
    text = (CONFIG / 'paper_tracking_connected.yaml').read_text(encoding='utf-8')
    _refused(
        _file(tmp_path, text.replace('c_theta: 0.5', 'c_theta: yes', 1)), r'expected a number'
    )
    _refused(
        _file(tmp_path, text.replace('duration: 60.0', 'duration: true')), r'duration: expected'
    )


def test_a_huge_integer_literal_in_yaml_is_a_short_error(tmp_path: Path) -> None:
    text = (CONFIG / 'paper_tracking_connected.yaml').read_text(encoding='utf-8')
    huge = '9' * 3000
    message = _refused(
        _file(tmp_path, text.replace('- id: 1', f'- id: {huge}', 1)), r'robots\[0\]\.id: robot ids'
    )
    assert len(message) < 300


def test_a_period_bound_that_is_not_a_number_fails(tracking_mapping: dict) -> None:
    sc = parse_scenario(tracking_mapping, SOURCE)
    with pytest.raises(ScenarioError, match=r'control period 5 ms is too long'):
        _check_period(sc, sc.period_ns, PeriodAnalysis(math.nan, math.nan, 1), 'control_rate')
    huge = RobotGains(1e308, 1e308, 1.0)
    robots = tuple(dataclasses.replace(r, gains=huge) for r in sc.robots)
    broken = dataclasses.replace(sc, robots=robots)
    with pytest.raises(
        ScenarioError, match=r'gains: the (linearised closed loop|period bound) is'
    ):
        period_analysis(broken)


# --- validated once: digests and trusted loads -----------------------------------------------


def test_the_digest_is_a_sha256_of_the_text_and_the_validator_version() -> None:
    text = (CONFIG / 'paper_tracking_connected.yaml').read_text(encoding='utf-8')
    digest = scenario_digest(text)
    assert re.fullmatch(r'[0-9a-f]{64}', digest)
    assert scenario_digest(text) == digest != scenario_digest(text + ' ')
    assert load_scenario(CONFIG / 'paper_tracking_connected.yaml').digest == digest


def test_a_trusted_load_skips_the_trajectory_and_period_checks_but_gives_the_same_scenario() -> (
    None
):
    path = CONFIG / 'paper_tracking_connected.yaml'
    full = load_scenario(path)
    trusted = load_scenario(path, trusted_digest=full.digest)
    assert trusted.trusted and not full.trusted
    assert 'tracks' not in trusted._cache and 'period' not in trusted._cache
    for robot in full.robots:
        for t in (0.0, 12.345, 59.99):
            a, b = full.desired_state(robot.id, t), trusted.desired_state(robot.id, t)
            assert (a.theta, a.v, a.omega) == (b.theta, b.v, b.omega)
            np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(
        full.heading_track(2).headings, trusted.heading_track(2).headings
    )
    assert max_stable_period(trusted) == max_stable_period(full)  # computed on demand


def test_a_digest_of_other_text_means_a_full_validation(tmp_path: Path) -> None:
    text = (CONFIG / 'paper_tracking_connected.yaml').read_text(encoding='utf-8')
    path = _file(tmp_path, text.replace('control_rate: 200.0', 'control_rate: 100.0'))
    with pytest.raises(ScenarioError, match=r'control_rate: control period 10 ms is too long'):
        load_scenario(path, trusted_digest=scenario_digest(text))
    # With the file's own digest the caller vouches for it: the expensive checks are skipped.
    assert load_scenario(path, trusted_digest=scenario_digest(read_scenario_text(path))).trusted


def test_a_trusted_load_still_parses_and_type_checks_everything(tmp_path: Path) -> None:
    text = (CONFIG / 'paper_tracking_connected.yaml').read_text(encoding='utf-8')
    bad = text.replace('c_ye: 29.0', "c_ye: 'many'")
    path = _file(tmp_path, bad)
    with pytest.raises(ScenarioError, match=r'robots\[2\]\.gains\.c_ye: expected a number'):
        load_scenario(path, trusted_digest=scenario_digest(bad))


# --- the period bound ---------------------------------------------------------------------------


@pytest.mark.parametrize('name', ['paper_tracking_connected', 'paper_coordination_connected'])
def test_the_period_bound_equals_evaluating_the_spectrum_at_every_control_step(name: str) -> None:
    sc = load_scenario(CONFIG / f'{name}.yaml')
    headings = np.stack([sc.heading_track(i).headings for i in sc.robot_ids], axis=1)
    speeds = np.array(
        [float(np.max(sc.sample_desired(i, sc.validation_times()).v)) for i in sc.robot_ids]
    )
    jac = error_jacobian(headings, np.broadcast_to(speeds, headings.shape), sc.gains, sc.edges)
    size = np.abs(np.linalg.eigvals(jac))
    lam = np.linalg.eigvals(jac)[size > 1e-6 * size.max()]
    exact = float(np.min(2 * np.maximum(-lam.real, 0) / np.abs(lam) ** 2))
    analysis = period_analysis(sc)
    assert analysis.limit == pytest.approx(exact, rel=1e-4)
    assert analysis.rho == pytest.approx(float(size.max()), rel=1e-4)
    assert analysis.checkpoints < sc.step_count / 100  # far fewer spectra than steps


# --- robot limits and the control law ------------------------------------------------------------

BOUNDED_IV_A = 'kobuki_tracking_connected_bounded'


@pytest.fixture
def kobuki_mapping() -> dict[str, Any]:
    """IV-A with Kobuki-class limits and the bounded law, shortened to 20 s."""
    data = paper_mapping(BOUNDED_IV_A)
    data['duration'] = 20.0
    data['perturbations'] = []
    return data


def test_limits_are_fleet_wide_and_per_robot_key_by_key(kobuki_mapping: dict) -> None:
    kobuki_mapping['robots'][1]['limits'] = {'v_max': 0.68}
    kobuki_mapping['robots'][2]['limits'] = {
        'wheels': {'radius': 0.035, 'track_width': '0.23', 'max_speed': 25}
    }
    sc = parse_scenario(kobuki_mapping, SOURCE)
    first, second, third = sc.limits
    assert (first.v_max, first.omega_max, first.wheels) == (0.7, math.pi, None)
    assert (second.v_max, second.omega_max) == (0.68, math.pi)
    assert third.wheels is not None and third.wheels.bound == pytest.approx(0.035 * 25)
    assert (third.v_max, third.omega_max) == (0.7, math.pi)
    assert sc.fleet_limits().limits == sc.limits


def test_without_limits_or_a_law_a_scenario_runs_the_unlimited_paper_law(
    tracking_mapping: dict,
) -> None:
    sc = parse_scenario(tracking_mapping, SOURCE)
    assert sc.control_law == 'paper'
    assert all(not lim.active for lim in sc.limits)
    assert all(r.law.kind == 'paper' for r in sc.robots)
    assert sc.a_priori_bounds(1) is None


def test_the_bounded_law_takes_its_margin_from_the_law_or_the_robot(kobuki_mapping: dict) -> None:
    kobuki_mapping['robots'][2]['gains']['a'] = 0.1
    sc = parse_scenario(kobuki_mapping, SOURCE)
    assert sc.control_law == 'bounded'
    assert [r.law.a for r in sc.robots] == [0.25, 0.25, 0.1]
    bounds = sc.a_priori_bounds(3)
    assert bounds is not None and bounds.v == pytest.approx(0.3445 + 0.1, abs=1e-3)


def test_the_bounded_law_may_be_named_alone_with_margins_per_robot(kobuki_mapping: dict) -> None:
    kobuki_mapping['control_law'] = 'bounded'
    for r in kobuki_mapping['robots']:
        r['gains']['a'] = 0.2
    assert [r.law.a for r in parse_scenario(kobuki_mapping, SOURCE).robots] == [0.2] * 3


LIMIT_INVALID: list[tuple[str, Mutation, str]] = [
    ('unknown limit key', _set('limits.v_min', 1.0), r'limits\.v_min: unknown key'),
    ('zero speed limit', _set('limits.v_max', 0), r'limits\.v_max: must be > 0 \(got 0\)'),
    ('negative turn limit', _set('limits.omega_max', -1.0), r'limits\.omega_max: must be > 0'),
    ('limit not a number', _set('limits.v_max', [1]), r'limits\.v_max: expected a number'),
    (
        'limit varying in time',
        _set('limits.v_max', '0.7 + 0.1*t'),
        r'limits\.v_max: expected a number or a constant expression',
    ),
    ('huge limit', _set('limits.v_max', 1e7), r'limits\.v_max: must be <= 1e\+06'),
    ('limits not a mapping', _set('limits', 0.7), r'limits: expected a mapping \(got 0\.7\)'),
    (
        'wheels incomplete',
        _set('limits.wheels', {'radius': 0.03, 'track_width': 0.2}),
        r'limits\.wheels\.max_speed: missing required key',
    ),
    (
        'wheel radius zero',
        _set('robots[1].limits', {'wheels': {'radius': 0, 'track_width': 0.2, 'max_speed': 9}}),
        r'robots\[1\]\.limits\.wheels\.radius: must be > 0',
    ),
    (
        'unknown robot limit key',
        _set('robots[0].limits', {'speed': 1}),
        r'robots\[0\]\.limits\.speed: unknown key',
    ),
    ('unknown law', _set('control_law', 'pid'), r'control_law: expected one of paper, bounded'),
    (
        'unknown law type',
        _set('control_law', {'type': 'pid', 'a': 0.1}),
        r'control_law\.type: expected one of paper, bounded \(got \'pid\'\)',
    ),
    ('law without type', _set('control_law', {'a': 0.1}), r'control_law\.type: missing'),
    ('unknown law key', _set('control_law.k', 1.0), r'control_law\.k: unknown key'),
    ('margin zero', _set('control_law.a', 0.0), r'control_law\.a: must be > 0'),
    (
        'margin for the paper law',
        _set('control_law', {'type': 'paper', 'a': 0.1}),
        r'control_law\.a: a speed margin is a parameter of the bounded law only',
    ),
    (
        'robot margin for the paper law',
        _all(_set('control_law', 'paper'), _set('robots[0].gains.a', 0.1)),
        r'robots\[0\]\.gains\.a: a speed margin is a parameter of the bounded law only',
    ),
    (
        'bounded law without a margin',
        _set('control_law', 'bounded'),
        r'robots\[0\]\.gains\.a: the bounded law needs a speed margin a \[m/s\]',
    ),
    (
        'anisotropic tracking gains',
        _set('robots[1].gains.c_ye', 3.0),
        r'robots\[1\]\.gains: the bounded law needs isotropic tracking gains c_xe = c_ye \(k_i\), '
        r'got c_xe = 2, c_ye = 3',
    ),
    (
        'anisotropic coupling gains',
        _set('edges[1].c_y', 1.0),
        r'edges\[1\]: the bounded law needs isotropic coupling gains c_x = c_y \(k_ij\), got '
        r'c_x = 1\.5, c_y = 1',
    ),
    (
        'speed bound over the limit',
        _set('control_law.a', 0.3),
        r'robots\[0\] \(id 1\): bounded law: the a-priori bound \|v\| <= max_t \|v\^d\| \+ a = '
        r'0\.4144 \+ 0\.3 = 0\.7144 m/s exceeds v_max = 0\.7 m/s by 0\.0144 \(lower a',
    ),
    (
        'turn bound over the limit',
        _set('edges[1]', {'between': [2, 3], 'c_x': 3.0, 'c_y': 3.0}),
        r'robots\[1\] \(id 2\): bounded law: the a-priori bound \|omega\| <= max_t \(\|omega\^d\| '
        r'\+ M \|v\^d\|\) \+ c_theta = .* = 3\.\d+ rad/s \(M = k_i \+ sum_j k_ij = 6\.5 m/s\) '
        r'exceeds omega_max = 3\.14159 rad/s by 0\.\d+ \(lower the gains',
    ),
    (
        'wheel bound over the limit',
        _set('limits.wheels', {'radius': 0.035, 'track_width': 0.23, 'max_speed': 25}),
        r'robots\[0\] \(id 1\): bounded law: the a-priori bound \|v\| \+ \(b/2\)\|omega\| <= '
        r'0\.9036 m/s \(M = k_i \+ sum_j k_ij = 3\.5 m/s, b/2 = 0\.115 m\) exceeds the wheel '
        r'limit r w_max = 0\.875 m/s by 0\.0286',
    ),
    (
        'desired speed over the limit',
        _set('robots[0].limits', {'v_max': 0.4}),
        r'robots\[0\] \(id 1\): desired speed v\^d = 0\.4\d* m/s at t = [\d.]+ s exceeds the '
        r"robot's v_max = 0\.4 m/s by [\d.e-]+ m/s: no law can follow this trajectory",
    ),
    (
        'desired turn rate over the limit',
        _set('robots[2].limits', {'omega_max': 0.1}),
        r'robots\[2\] \(id 3\): desired turn rate \|omega\^d\| = 0\.1\d* rad/s at t = 0 s exceeds '
        r"the robot's omega_max = 0\.1 rad/s",
    ),
    (
        'desired wheel speeds over the limit',
        _set(
            'robots[1].limits', {'wheels': {'radius': 0.02, 'track_width': 0.2, 'max_speed': 20}}
        ),
        r'robots\[1\] \(id 2\): \|v\^d\| \+ \(b/2\)\|omega\^d\| \(b/2 = 0\.1 m\) = 0\.4\d* m/s at '
        r"t = [\d.]+ s exceeds the robot's wheel limit r w_max = 0\.4 m/s",
    ),
]


@pytest.mark.parametrize(
    ('mutate', 'match'), [c[1:] for c in LIMIT_INVALID], ids=[c[0] for c in LIMIT_INVALID]
)
def test_every_invalid_limit_or_law_is_a_scenario_error_naming_the_key(
    kobuki_mapping: dict, mutate: Mutation, match: str
) -> None:
    mutate(kobuki_mapping)
    with pytest.raises(ScenarioError, match=re.escape(SOURCE) + ': ' + match):
        parse_scenario(kobuki_mapping, SOURCE)


def test_the_desired_inputs_are_checked_against_the_limits_for_the_paper_law_too(
    tracking_mapping: dict,
) -> None:
    tracking_mapping['limits'] = {'v_max': 0.35}
    with pytest.raises(ScenarioError, match=r"desired speed v\^d = .* exceeds the robot's v_max"):
        parse_scenario(tracking_mapping, SOURCE)
    tracking_mapping['limits'] = {'v_max': 0.7, 'omega_max': 'pi'}
    sc = parse_scenario(tracking_mapping, SOURCE)  # the paper's gains: clipped, not refused
    assert sc.limits[0].v_max == 0.7 and sc.control_law == 'paper'


def test_the_bounded_laws_linearisation_gives_the_same_period_bound_as_the_paper_law(
    kobuki_mapping: dict,
) -> None:
    bounded = parse_scenario(kobuki_mapping, SOURCE)
    kobuki_mapping['control_law'] = 'paper'
    paper = parse_scenario(kobuki_mapping, SOURCE)
    assert max_stable_period(bounded) == max_stable_period(paper)
    assert 0.02 < max_stable_period(bounded)


@pytest.mark.parametrize(
    'name',
    [
        'kobuki_tracking_connected_bounded',
        'kobuki_tracking_connected_clipped',
        'kobuki_coordination_connected_bounded',
        'kobuki_coordination_connected_clipped',
        'turtlebot_hexagon_bounded',
        'turtlebot_hexagon_clipped',
    ],
)
def test_the_realistic_scenarios_load_with_their_limits_and_law(name: str) -> None:
    sc = load_scenario(CONFIG / f'{name}.yaml')
    assert sc.control_law == ('bounded' if name.endswith('bounded') else 'paper')
    assert all(lim.active for lim in sc.limits)
    assert 20.0 <= sc.control_rate <= 50.0
    assert sc.warnings == ()
    for r in sc.robots:
        v_d = sc.sample_desired(r.id, sc.validation_times()).v
        assert np.max(v_d) < 0.7 * r.limits.speed_bound  # well inside the limit
