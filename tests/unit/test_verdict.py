"""The verdict of a run, against runs whose answers are known."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from formation_ctrl.analysis import verdict as verdict_module
from formation_ctrl.analysis.metrics import compute_metrics
from formation_ctrl.analysis.run_data import PerturbationMark, RunData, from_run_result
from formation_ctrl.analysis.verdict import Collision, compute_verdict, main
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.reference import (
    max_coordination_error,
    max_tracking_error,
    settling_time,
    simulate_sampled,
)
from formation_ctrl.core.scenario import Scenario, load_scenario

from .conftest import CONFIG

KOBUKI = 'kobuki_tracking_connected_bounded'


@functools.cache
def _scenario(name: str, calm: bool = False) -> Scenario:
    sc = load_scenario(CONFIG / f'{name}.yaml')
    return dataclasses.replace(sc, perturbations=()) if calm else sc


@functools.cache
def _reference(name: str, calm: bool = False) -> RunData:
    sc = _scenario(name, calm)
    return from_run_result(simulate_sampled(sc), sc, f'reference {name}')


def _synthetic(**changes: Any) -> RunData:
    """Three robots over 10 s at 10 Hz: robots 1 and 2 cross at the origin at t = 5 s (1 m/s
    each, along x and along y), robot 3 stays at (10, 10); errors decay as exp(-t)."""
    t = np.round(np.arange(101) * 0.1, 10)
    poses = np.zeros((t.size, 3, 3))
    poses[:, 0, 0] = t - 5.0
    poses[:, 1, 1] = t - 5.0
    poses[:, 2, 1] = math.pi / 2
    poses[:, :2, 2] = 10.0
    errors = np.zeros((t.size, 2, 3))
    errors[:, 0, :] = np.exp(-t)[:, None] * np.array([1.0, 2.0, 3.0])
    values: dict[str, Any] = {
        'name': 'synthetic',
        'source': 'synthetic run',
        't': t,
        'poses': poses,
        'errors': errors,
        'heading_errors': np.zeros((t.size, 3)),
        'inputs': np.zeros((t.size, 2, 3)),
        'V': np.exp(-2.0 * t),
        'robot_ids': (1, 2, 3),
        'perturbations': (),
        'edges': ((1, 2), (2, 3)),
        'components': ((1, 2, 3),),
        'coordination': False,
        'desired': poses[:, :2, :] + errors,
        'saturated': np.zeros((t.size, 3)),
        'missing': np.zeros((t.size, 3)),
    }
    values.update(changes)
    return RunData(**values)


def test_a_reference_runs_convergence_and_recovery_are_those_of_its_metrics() -> None:
    run = _reference(KOBUKI)
    metrics = compute_metrics(run)
    v = compute_verdict(run)
    conv = metrics['convergence']
    assert v.primary == 'tracking' and v.converged
    assert v.tracking.t_1cm == conv['tracking']['1cm']['whole_run']
    assert v.tracking.t_1mm == conv['tracking']['1mm']['whole_run']
    assert v.tracking.initial_1cm == conv['tracking']['1cm']['segments'][0]['time']
    assert v.coordination.t_1cm == conv['coordination']['1cm']['whole_run']
    assert v.tracking.final == metrics['final']['max_error']
    (push,) = v.perturbations
    expected = metrics['perturbations'][0]
    assert (push.time, push.robot, push.dx, push.dy) == (45.0, 1, 1.0, -0.5)
    assert push.tracking_1cm == pytest.approx(expected['tracking_recovery_1cm'])
    assert push.tracking_1mm == pytest.approx(expected['tracking_recovery_1mm'])
    assert push.formation_1cm == pytest.approx(expected['sigma_recovery_1cm'])
    assert push.formation_1mm == pytest.approx(expected['sigma_recovery_1mm'])


def test_the_bounded_law_is_never_saturated_and_its_v_is_monotone() -> None:
    v = compute_verdict(_reference(KOBUKI))
    assert v.control_law == 'bounded'
    assert v.saturation_source == 'run (every sample)'
    assert [(s.robot, s.saturated, s.steps) for s in v.saturation] == [
        (i, 0, 4501) for i in (1, 2, 3)
    ]
    assert v.v_monotone and v.v_rises == ()


def test_the_clipped_twin_is_saturated_at_the_share_of_its_flags() -> None:
    run = _reference('kobuki_tracking_connected_clipped')
    v = compute_verdict(run)
    assert run.saturated is not None
    for col, share in enumerate(v.saturation):
        assert share.share == pytest.approx(float(run.saturated[:, col].mean()))
        assert share.share > 0.01


def test_without_perturbations_the_initial_convergence_is_the_whole_runs() -> None:
    v = compute_verdict(_reference(KOBUKI, calm=True))
    assert v.perturbations == ()
    assert (v.tracking.initial_1cm, v.tracking.initial_1mm) == (v.tracking.t_1cm, v.tracking.t_1mm)
    run = _reference(KOBUKI, calm=True)
    assert v.tracking.t_1cm == settling_time(run.t, max_tracking_error_of(run), 0.01)


def max_tracking_error_of(run: RunData) -> np.ndarray:
    return np.asarray(np.hypot(run.errors[:, 0], run.errors[:, 1]).max(axis=1))


def test_a_coordination_run_is_judged_on_its_coordination_error() -> None:
    sc = _scenario('kobuki_coordination_connected_bounded')
    result = simulate_sampled(sc)
    v = compute_verdict(from_run_result(result, sc))
    assert v.primary == 'coordination' and v.converged
    assert v.coordination.t_1cm == settling_time(result.t, max_coordination_error(result), 0.01)
    assert not v.tracking.converged
    assert settling_time(result.t, max_tracking_error(result), 0.01) is None


def test_two_robots_crossing_collide_exactly_where_they_are_closer_than_the_distance() -> None:
    v = compute_verdict(_synthetic(), collision_distance=0.5)
    # |p1 - p2| = sqrt(2) |t - 5| < 0.5 for |t - 5| <= 0.3 at these samples
    assert v.proximity.collisions == (Collision((1, 2), 4.7, 5.3, 7, 0.0),)
    assert v.proximity.min_distance == 0.0
    assert v.proximity.pair == (1, 2) and v.proximity.t == 5.0
    assert 'collision episode' in v.issues[0]


def test_a_smaller_collision_distance_finds_no_collision() -> None:
    v = compute_verdict(_synthetic(), collision_distance=1e-3)
    assert len(v.proximity.collisions) == 1 and v.proximity.collisions[0].samples == 1
    assert compute_verdict(_synthetic(poses=_shifted()), collision_distance=0.1).issues == ()


def _shifted() -> np.ndarray:
    poses = _synthetic().poses.copy()
    poses[:, 1, 0] += 1.0  # robot 1 passes 1 m beside the crossing
    return poses


@pytest.mark.parametrize('block', [9, 18, 45, 10_000])
def test_collision_episodes_do_not_depend_on_how_the_samples_are_blocked(
    monkeypatch: pytest.MonkeyPatch, block: int
) -> None:
    monkeypatch.setattr(verdict_module, 'DISTANCE_BLOCK', block)
    poses = _synthetic().poses.copy()
    poses[60:70, :2, 2] = poses[60:70, :2, 1] + 0.01  # robot 3 shadows robot 2 for 1 s
    v = compute_verdict(_synthetic(poses=poses), collision_distance=0.5)
    first, second = v.proximity.collisions
    assert first == Collision((1, 2), 4.7, 5.3, 7, 0.0)
    assert (second.pair, second.start, second.end, second.samples) == ((2, 3), 6.0, 6.9, 10)
    assert second.min_distance == pytest.approx(0.01 * math.sqrt(2))


def test_a_rise_of_v_is_located_and_a_perturbation_jump_is_not_counted() -> None:
    t = _synthetic().t
    values = np.exp(-0.3 * t)
    values[20:23] = values[19] * np.array([1.01, 1.03, 1.04])  # rises at samples 19..21
    values[50:] *= 3.0  # a perturbation at t = 5.0 s
    mark = PerturbationMark(5.0, 2, 0.5, 0.0, 0.0)
    v = compute_verdict(_synthetic(V=values, perturbations=(mark,)))
    assert v.v_rise_count == 3 and not v.v_monotone
    (rise,) = v.v_rises
    assert (rise.start, rise.end, rise.steps) == (1.9, 2.2, 3)
    assert rise.V_before == values[19]
    assert rise.largest_relative == pytest.approx(0.02 / 1.01)
    assert v.perturbations[0].robot == 2


def test_rises_of_v_at_rounding_level_are_below_the_floor() -> None:
    values = np.exp(-2.0 * _synthetic().t)
    values[-5:] = values[-6] * (1 + np.arange(5) * 1e-3)  # V ~ 2e-9 of its largest value
    v = compute_verdict(_synthetic(V=values))
    assert v.v_monotone


def test_the_simulator_summary_gives_timing_saturation_and_proximity() -> None:
    summary = {
        'mode': 'real_time',
        'exit_code': 0,
        'reason': '',
        'deadline_misses': 3,
        'robot_steps': 300,
        'stopped_robots': [2],
        'saturation': {'steps': 100, 'robots': {'1': 10, '2': 0, '3': 5}},
        'proximity': {'min_distance': 0.004, 'closest_pair': [1, 2]},
    }
    v = compute_verdict(_synthetic(), summary)
    assert v.timing is not None
    assert (v.timing.mode, v.timing.deadline_misses, v.timing.stopped_robots) == (
        'real_time',
        3,
        (2,),
    )
    assert v.saturation_source == 'run (every sample)'  # what the laws asked, from the run
    assert [(s.saturated, s.steps) for s in v.saturation] == [(0, 101)] * 3
    assert [s.share for s in v.enforced] == [0.1, 0.0, 0.05]  # what the simulator had to do
    assert 'the simulator had to saturate itself' in v.to_markdown()
    assert v.proximity.summary_min_distance == 0.004
    assert '3 deadline miss(es)' in v.issues


def test_status_flags_known_at_some_samples_give_a_sampled_share() -> None:
    flags = np.full((101, 3), np.nan)
    flags[::10] = 0.0
    flags[::20, 0] = 1.0
    v = compute_verdict(_synthetic(saturated=flags))
    assert v.saturation_source == 'controller status (sampled)'
    assert [(s.saturated, s.steps) for s in v.saturation] == [(6, 11), (0, 11), (0, 11)]


def test_stale_neighbour_episodes_are_runs_of_known_samples_with_a_neighbour_left_out() -> None:
    missing = np.full((101, 3), np.nan)
    missing[::2] = 0.0
    missing[10:21:2, 1] = 1.0
    missing[40:43:2, 1] = 2.0
    v = compute_verdict(_synthetic(missing=missing))
    assert [(s.robot, s.start, s.end, s.samples, s.max_missing) for s in v.stale] == [
        (2, 1.0, 2.0, 6, 1),
        (2, 4.0, 4.2, 2, 2),
    ]
    assert '2 stale-neighbour episode(s)' in v.issues


def test_json_is_strict_and_markdown_has_the_headline() -> None:
    v = compute_verdict(_reference(KOBUKI))
    data = json.loads(v.to_json())
    assert data['format'] == 1 and data['converged'] is True and data['v_monotone'] is True
    assert data['saturation'][0]['share'] == 0.0
    assert data['tracking']['t_1cm'] == v.tracking.t_1cm
    text = v.to_markdown()
    assert text.startswith(f'# Verdict: {KOBUKI}\n\n**verdict {KOBUKI}: converged')
    assert '## Perturbations' in text and '| 45 s | 1 |' in text


def test_a_run_that_does_not_converge_says_so() -> None:
    errors = np.ones((101, 2, 3))
    v = compute_verdict(_synthetic(errors=errors))
    assert not v.converged
    assert v.headline().startswith('verdict synthetic: NOT converged (tracking error 1.41 m')


def test_the_collision_distance_must_be_positive() -> None:
    with pytest.raises(FormationError, match='collision_distance must be > 0 m'):
        compute_verdict(_synthetic(), collision_distance=0.0)


def test_the_command_line_writes_the_verdict_beside_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sc = _scenario(KOBUKI)
    path = tmp_path / 'run.npz'
    simulate_sampled(sc, t_end=10.0).save(path)
    (tmp_path / 'summary.json').write_text(
        json.dumps({'mode': 'lockstep', 'exit_code': 0, 'deadline_misses': 0}), encoding='utf-8'
    )
    assert main([str(path)]) == 0
    data = json.loads((tmp_path / 'verdict.json').read_text(encoding='utf-8'))
    assert data['name'] == KOBUKI and data['timing']['mode'] == 'lockstep'
    assert (tmp_path / 'verdict.md').read_text(encoding='utf-8').startswith('# Verdict:')
    assert capsys.readouterr().out.startswith(f'verdict {KOBUKI}: NOT converged')


def test_the_command_line_reports_an_unreadable_run_and_bad_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([str(tmp_path / 'missing.npz')]) == 1
    assert capsys.readouterr().err.startswith('verdict: ')
    with pytest.raises(SystemExit) as stopped:
        main([str(tmp_path), '--collision-distance', '-1'])
    assert stopped.value.code == 2
    bad = tmp_path / 'bad.json'
    bad.write_text('[1, 2]', encoding='utf-8')
    path = tmp_path / 'run.npz'
    simulate_sampled(_scenario(KOBUKI), t_end=1.0).save(path)
    assert main([str(path), '--summary', str(bad)]) == 1
    assert 'not a JSON object' in capsys.readouterr().err


def test_the_summary_lines_are_the_headline_then_errors_proximity_saturation_v_and_timing() -> (
    None
):
    v = compute_verdict(
        _reference(KOBUKI),
        {'mode': 'lockstep', 'exit_code': 0, 'deadline_misses': 2, 'robot_steps': 300},
    )
    lines = v.summary_lines()
    assert lines[0] == v.headline()
    assert lines[1].startswith(f'  errors: tracking final {v.tracking.final:.3g} m, below 1 cm')
    assert lines[2].startswith('  closest approach ')
    assert lines[3].startswith('  saturation: largest share 0.0 %')
    assert lines[4] == '  V monotone'
    assert lines[5] == (
        '  timing: lockstep, 2 deadline miss(es) of 300 robot steps, simulator exit 0'
    )


def test_the_summary_lines_of_a_run_that_does_not_converge_say_so() -> None:
    lines = compute_verdict(_synthetic(errors=np.ones((101, 2, 3)))).summary_lines()
    assert lines[1].startswith('  errors: tracking final 1.41 m, not below 1 cm to the end')
