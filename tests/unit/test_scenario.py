"""Scenario files: the paper's four cases load, and every invalid input is a ScenarioError."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from formation_ctrl.core.control_law import Coupling
from formation_ctrl.core.errors import ExpressionError, ScenarioError
from formation_ctrl.core.scenario import (
    MIN_DESIRED_SPEED,
    check_period,
    fastest_mode,
    load_scenario,
    max_stable_period,
    parse_scenario,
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
        'desired speed near zero',
        _set('virtual_centre.x', '3*sin(0.13*t - pi/2) + 3.5 - 0.37*t'),
        r'robots\[0\] \(id 1\): desired speed v\^d = [0-9.e-]+ m/s at t = [0-9.]+ s is below 0\.05'
        r' m/s',
    ),
    (
        'robot moves backwards in the VC frame',
        _set('virtual_centre.theta', '0.13*t + pi/2'),
        r'robots\[0\] \(id 1\): desired velocity points backwards .* at t = 0\.000 s',
    ),
    (
        'perturbation of an unknown robot',
        _set('perturbations[0].robot', 4),
        r'perturbations\[0\]\.robot: unknown robot id \(got 4\)',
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
    with pytest.raises(ScenarioError, match=r'under_test\.yaml: : expected a mapping'):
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


def test_the_desired_speed_threshold_is_documented() -> None:
    assert MIN_DESIRED_SPEED == 0.05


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
