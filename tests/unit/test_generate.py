"""Scenario generation: graphs, shapes, trajectories, initial poses, gains, the written file."""

from __future__ import annotations

import math
import shlex
from pathlib import Path

import numpy as np
import pytest

from formation_ctrl.cli import scenario_cli
from formation_ctrl.core.errors import ScenarioError
from formation_ctrl.core.expressions import TimeFunction
from formation_ctrl.core.generate import (
    BaseGains,
    GenerateSpec,
    GraphSpec,
    InitialSpec,
    ShapeSpec,
    TrajectorySpec,
    centre_expressions,
    formation_offsets,
    generate,
    graph_edges,
)
from formation_ctrl.core.scenario import load_scenario, max_stable_period

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / 'config' / 'scale').glob('ring_*.yaml'))


def connected(n: int, edges: tuple[tuple[int, int], ...]) -> bool:
    reached, frontier = {1}, [1]
    while frontier:
        a = frontier.pop()
        for i, j in edges:
            for b in (j,) if i == a else (i,) if j == a else ():
                if b not in reached:
                    reached.add(b)
                    frontier.append(b)
    return len(reached) == n


# --- graphs --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('kind', 'n', 'expected'),
    [
        ('path', 1, ()),
        ('path', 4, ((1, 2), (2, 3), (3, 4))),
        ('ring', 2, ((1, 2),)),
        ('ring', 4, ((1, 2), (1, 4), (2, 3), (3, 4))),
        ('grid', 5, ((1, 2), (1, 4), (2, 3), (2, 5), (4, 5))),
    ],
)
def test_the_regular_graphs_have_exactly_their_edges(kind, n, expected):
    assert graph_edges(n, GraphSpec(kind)) == expected


@pytest.mark.parametrize('seed', range(6))
@pytest.mark.parametrize('n', [2, 7, 40])
def test_a_random_graph_is_connected_has_its_extra_edges_and_follows_its_seed(n, seed):
    spec = GraphSpec('random', extra_edges=min(3, n * (n - 1) // 2 - (n - 1)), seed=seed)
    edges = graph_edges(n, spec)
    assert connected(n, edges)
    assert len(edges) == len(set(edges)) == n - 1 + spec.extra_edges
    assert all(1 <= i < j <= n for i, j in edges)
    assert graph_edges(n, spec) == edges


def test_two_seeds_give_different_random_graphs():
    assert graph_edges(30, GraphSpec('random', seed=1)) != graph_edges(30, GraphSpec('random'))


@pytest.mark.parametrize(
    ('n', 'spec', 'match'),
    [
        (0, GraphSpec('ring'), 'at least one robot'),
        (5, GraphSpec('star'), "unknown kind 'star'"),
        (5, GraphSpec('grid', columns=0), 'columns must be >= 1'),
        (4, GraphSpec('random', extra_edges=4), '4 extra edges asked for, only 3'),
        (4, GraphSpec('random', extra_edges=-1), 'extra_edges must be >= 0'),
    ],
)
def test_an_impossible_graph_is_refused_naming_why(n, spec, match):
    with pytest.raises(ScenarioError, match=match):
        graph_edges(n, spec)


# --- shapes --------------------------------------------------------------------------------------


@pytest.mark.parametrize('n', [3, 4, 25, 100])
def test_a_polygon_puts_ring_neighbours_spacing_apart_around_the_origin(n):
    points = formation_offsets(n, ShapeSpec('polygon', spacing=0.7))
    gaps = np.linalg.norm(points - np.roll(points, -1, axis=0), axis=1)
    np.testing.assert_allclose(gaps, 0.7, rtol=1e-12)
    np.testing.assert_allclose(points.mean(axis=0), 0.0, atol=1e-12)


def test_a_line_is_abreast_along_the_centres_y_axis():
    points = formation_offsets(4, ShapeSpec('line', spacing=2.0))
    np.testing.assert_allclose(points, [[0, -3], [0, -1], [0, 1], [0, 3]])


def test_a_grid_fills_rows_of_columns_the_first_row_ahead():
    points = formation_offsets(5, ShapeSpec('grid', spacing=1.0, columns=2))
    expected = np.array([[0, 0], [0, 1], [-1, 0], [-1, 1], [-2, 0]], dtype=float)
    np.testing.assert_allclose(points, expected - expected.mean(axis=0))


def test_given_offsets_are_used_with_their_centroid_moved_to_the_origin():
    points = formation_offsets(3, ShapeSpec('offsets', offsets=((1, 1), (3, 1), (2, 4))))
    np.testing.assert_allclose(points, [[-1, -1], [1, -1], [0, 2]])


@pytest.mark.parametrize(
    ('n', 'shape', 'match'),
    [
        (3, ShapeSpec('offsets', offsets=((0, 0), (1, 0))), '2 offsets given for 3 robots'),
        (2, ShapeSpec('offsets', offsets=((0, 0), (0, 0))), 'robots 1 and 2 have the same'),
        (2, ShapeSpec('offsets', offsets=((0, math.nan), (0, 1))), 'must be finite'),
        (3, ShapeSpec('polygon', spacing=0.0), 'spacing must be a finite number > 0'),
        (3, ShapeSpec('star'), "unknown kind 'star'"),
    ],
)
def test_an_impossible_formation_is_refused_naming_why(n, shape, match):
    with pytest.raises(ScenarioError, match=match):
        formation_offsets(n, shape)


# --- trajectories --------------------------------------------------------------------------------


def evaluate(texts: tuple[str, str, str, str], t: float) -> tuple[np.ndarray, np.ndarray, float]:
    x, y, theta = (TimeFunction.parse(text, 'x').derivatives(t) for text in texts[1:])
    return np.array((x[0], y[0])), np.array((x[1], y[1])), theta[0]


@pytest.mark.parametrize('kind', ['circle', 'line', 'figure8'])
@pytest.mark.parametrize('t', [0.0, 3.7, 11.0, 40.0, 77.3])
def test_a_tangent_heading_is_the_direction_of_the_centres_velocity(kind, t):
    texts = centre_expressions(TrajectorySpec(kind, speed=0.4, heading=0.6), 5.0)
    _, velocity, theta = evaluate(texts, t)
    assert math.remainder(theta - math.atan2(velocity[1], velocity[0]), 2 * math.pi) == (
        pytest.approx(0.0, abs=1e-9)
    )


@pytest.mark.parametrize(('kind', 'speed_at_zero'), [('circle', 0.4), ('line', 0.4)])
def test_circle_and_line_start_at_the_origin_at_their_speed(kind, speed_at_zero):
    texts = centre_expressions(TrajectorySpec(kind, speed=0.4), 5.0)
    for t in (0.0, 9.0):
        position, velocity, _ = evaluate(texts, t)
        assert np.linalg.norm(velocity) == pytest.approx(speed_at_zero, rel=1e-9)
    assert np.allclose(evaluate(texts, 0.0)[0], 0.0)


def test_a_fixed_heading_does_not_turn():
    texts = centre_expressions(TrajectorySpec('figure8', theta='fixed'), 5.0)
    assert {evaluate(texts, t)[2] for t in (0.0, 5.0, 30.0)} == {0.0}


@pytest.mark.parametrize(
    ('spec', 'size', 'match'),
    [
        (TrajectorySpec('circle', speed=0.0), 1.0, 'speed must be a finite number > 0'),
        (TrajectorySpec('circle'), -1.0, 'size must be a finite number > 0'),
        (TrajectorySpec('spiral'), 1.0, "unknown kind 'spiral'"),
        (TrajectorySpec('circle', theta='sideways'), 1.0, "unknown heading 'sideways'"),
    ],
)
def test_an_impossible_trajectory_is_refused_naming_why(spec, size, match):
    with pytest.raises(ScenarioError, match=match):
        centre_expressions(spec, size)


# --- whole scenarios -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('graph', 'shape', 'trajectory'),
    [
        ('path', 'polygon', 'circle'),
        ('ring', 'line', 'line'),
        ('grid', 'grid', 'figure8'),
        ('random', 'polygon', 'figure8'),
    ],
)
def test_a_generated_scenario_is_valid_and_as_asked(graph, shape, trajectory):
    spec = GenerateSpec(
        robots=9,
        duration=20.0,
        graph=GraphSpec(graph, seed=3),
        shape=ShapeSpec(shape),
        trajectory=TrajectorySpec(trajectory),
    )
    result = generate(spec)
    scenario = result.scenario
    assert scenario.robot_ids == tuple(range(1, 10))
    assert {(e.i, e.j) for e in scenario.edges} == set(graph_edges(9, spec.graph))
    assert scenario.control_rate == 50.0 and scenario.duration == 20.0
    assert scenario.period <= spec.period_margin * max_stable_period(scenario)
    assert not scenario.warnings


def test_gains_too_fast_for_the_rate_are_scaled_down_to_the_margin_and_no_further():
    strong = BaseGains(c_xe=20.0, c_ye=80.0, c_theta=10.0, c_x=40.0, c_y=100.0)
    result = generate(GenerateSpec(robots=6, duration=10.0, gains=strong))
    assert 0.0 < result.factor < 0.5
    ratio = result.scenario.period / max_stable_period(result.scenario)
    assert 0.6 < ratio <= 0.8
    values = np.array(result.gains.values) / np.array(strong.values)
    np.testing.assert_allclose(values, result.factor, rtol=2e-3)


def test_gains_that_are_stable_at_the_rate_are_kept():
    result = generate(GenerateSpec(robots=6, duration=10.0))
    assert result.factor == 1.0 and result.gains == BaseGains()


def test_a_rate_no_gain_factor_can_stabilise_is_refused():
    with pytest.raises(ScenarioError, match='no gain factor makes the control period 500 ms'):
        generate(GenerateSpec(robots=3, control_rate=2.0, duration=10.0))


def test_a_path_too_tight_for_the_formation_is_refused_by_the_validation():
    spec = GenerateSpec(robots=12, duration=10.0, trajectory=TrajectorySpec('circle', size=0.966))
    with pytest.raises(ScenarioError, match='desired speed'):
        generate(spec)


def test_initial_poses_are_the_desired_ones_plus_seeded_noise():
    spec = GenerateSpec(robots=5, duration=10.0, initial=InitialSpec(0.0, 0.0))
    exact = generate(spec).scenario
    for r in exact.robots:
        desired = exact.desired_state(r.id, 0.0)
        np.testing.assert_allclose(r.initial_pose[:2], desired.position, atol=1e-6)
        assert r.initial_pose[2] == pytest.approx(desired.theta, abs=1e-6)
    noisy = [generate(GenerateSpec(robots=5, duration=10.0, initial=InitialSpec(seed=s)))
             for s in (4, 4, 5)]  # fmt: skip
    assert noisy[0].text == noisy[1].text != noisy[2].text


# --- the CLI and the committed examples ----------------------------------------------------------


def test_the_cli_writes_a_file_the_loader_accepts_and_will_not_overwrite_it(tmp_path, capsys):
    out = tmp_path / 'sub' / 'eight.yaml'
    args = ['generate', '4', '--trajectory', 'figure8', '--duration', '12', '-o', str(out)]
    assert scenario_cli.main(args) == 0
    assert load_scenario(out).robot_ids == (1, 2, 3, 4)
    assert 'max stable' in capsys.readouterr().out
    before = out.read_text()
    assert scenario_cli.main([*args, '--seed', '9']) == 2
    assert 'exists (give --force' in capsys.readouterr().err
    assert out.read_text() == before
    assert scenario_cli.main([*args, '--seed', '9', '--force']) == 0
    assert out.read_text() != before
    assert [p.name for p in out.parent.iterdir()] == ['eight.yaml']


@pytest.mark.parametrize(
    ('text', 'name'),
    [('- [1, 0]\n- [0, 1]\n- [-1, 0]\n', 'offsets.yaml'), ('1, 0\n0 1  # b\n\n-1,0\n', 'o.csv')],
)
def test_the_cli_reads_offsets_as_yaml_or_as_lines(tmp_path, text, name):
    path = tmp_path / name
    path.write_text(text)
    assert scenario_cli.read_offsets(path) == ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0))
    out = tmp_path / 's.yaml'
    args = ['generate', '3', '--shape', 'offsets', '--offsets', str(path), '--duration', '5']
    assert scenario_cli.main([*args, '-o', str(out)]) == 0


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        (['generate', '3', '--shape', 'offsets', '--duration', '5'], 'needs --offsets FILE'),
        (['generate', '300', '--duration', '5'], 'robots: must be within 1..250'),
        (['generate', '3', '--rate', '1', '--duration', '5'], 'no gain factor'),
    ],
)
def test_the_cli_exits_2_naming_the_problem(tmp_path, capsys, args, message):
    assert scenario_cli.main([*args, '-o', str(tmp_path / 'x.yaml')]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / 'x.yaml').exists()


def test_a_bad_offsets_line_is_named(tmp_path):
    path = tmp_path / 'o.csv'
    path.write_text('1, 0\n2\n')
    with pytest.raises(ScenarioError, match=r'o.csv \(line 2\): expected two numbers'):
        scenario_cli.read_offsets(path)


@pytest.mark.parametrize('path', EXAMPLES, ids=lambda p: p.stem)
def test_a_committed_example_is_what_its_recorded_command_generates(path, tmp_path):
    lines = path.read_text().splitlines()
    assert lines[0].startswith('# Generated by: scripts/scenario.sh generate ')
    command = lines[0].removeprefix('# Generated by: ')
    for line in lines[1:]:
        if not line.startswith('# ') or line.startswith('# Gains'):
            break
        command += ' ' + line[2:]
    args = shlex.split(command)[1:]
    out = tmp_path / path.name
    args[args.index('-o') + 1] = str(out)
    assert scenario_cli.main(args) == 0

    def body(text: str) -> str:  # all but the command line
        return text[text.index('# Gains') :]

    assert body(out.read_text()) == body(path.read_text())


def test_examples_for_25_50_and_100_robots_at_50_hz_are_committed():
    found = {load_scenario(p).robot_ids[-1]: load_scenario(p).control_rate for p in EXAMPLES}
    assert found == {25: 50.0, 50: 50.0, 100: 50.0}
