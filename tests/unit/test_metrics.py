"""formation_ctrl.analysis.metrics on runs whose answers are known in closed form."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from formation_ctrl.analysis.metrics import (
    compute_metrics,
    coordination_signal,
    metrics_markdown,
    pair_norms,
    segments,
    tracking_norms,
)
from formation_ctrl.analysis.run_data import PerturbationMark, RunData
from formation_ctrl.core.paths import repository_root

DT = 0.01


def make_run(
    errors: np.ndarray,
    *,
    inputs: np.ndarray | None = None,
    heading: np.ndarray | None = None,
    v_total: np.ndarray | None = None,
    perturbations: tuple[PerturbationMark, ...] = (),
    edges: tuple[tuple[int, int], ...] = ((1, 2), (2, 3)),
    components: tuple[tuple[int, ...], ...] = ((1, 2, 3),),
    coordination: bool = False,
) -> RunData:
    k, _, n = errors.shape
    t = np.arange(k, dtype=np.float64) * DT
    poses = np.zeros((k, 3, n))
    return RunData(
        name='synthetic',
        source='test',
        t=t,
        poses=poses,
        errors=errors,
        heading_errors=np.zeros((k, n)) if heading is None else heading,
        inputs=np.zeros((k, 2, n)) if inputs is None else inputs,
        V=np.linspace(2.0, 1.0, k) if v_total is None else v_total,
        robot_ids=tuple(range(1, n + 1)),
        perturbations=perturbations,
        edges=edges,
        components=components,
        coordination=coordination,
        desired=poses[:, :2, :] + errors,
    )


def decaying(amplitudes: list[float], steps: int = 1001, rate: float = 1.0) -> np.ndarray:
    t = np.arange(steps) * DT
    errors = np.zeros((steps, 2, len(amplitudes)))
    for col, a in enumerate(amplitudes):
        errors[:, 0, col] = a * np.exp(-rate * t)
    return errors


def first_grid_time_after(value: float) -> float:
    """The first sample time strictly after ``value`` [s]."""
    return (math.floor(value / DT + 1e-9) + 1) * DT


def test_time_to_a_threshold_is_the_first_sample_from_which_the_signal_stays_below():
    run = make_run(decaying([1.0, 0.5, 0.25]))
    conv = compute_metrics(run)['convergence']['tracking']
    assert conv['1cm']['whole_run'] == pytest.approx(first_grid_time_after(math.log(100)))
    assert conv['1mm']['whole_run'] == pytest.approx(first_grid_time_after(math.log(1000)))
    segment = conv['1cm']['segments'][0]
    assert segment['start'] == 0.0 and segment['end'] is None
    assert segment['after_start'] == pytest.approx(segment['time'])


def test_a_signal_that_never_settles_reports_none_and_the_json_stays_valid():
    errors = decaying([1.0, 1.0, 1.0], rate=0.1)  # still 0.37 m at t = 10 s
    metrics = compute_metrics(make_run(errors))
    assert metrics['convergence']['tracking']['1cm']['whole_run'] is None
    json.dumps(metrics, allow_nan=False)
    assert 'not reached' in metrics_markdown(metrics)


def test_a_perturbation_splits_the_run_and_reports_its_effect_per_robot():
    errors = decaying([0.2, 0.2, 0.2])
    tp = 5.0
    kp = int(round(tp / DT))
    t = np.arange(errors.shape[0]) * DT
    errors[kp:, 1, 0] = 0.5 * np.exp(-(t[kp:] - tp))  # robot 1 displaced along y at t_p
    errors[kp:, 0, 1] += 0.004  # robot 2 pulled a little, never past 1 cm
    mark = PerturbationMark(tp, 1, 0.0, -0.5, 0.0)
    run = make_run(errors, perturbations=(mark,))
    assert segments(run) == [(0.0, tp), (tp, math.inf)]
    metrics = compute_metrics(run)
    (p,) = metrics['perturbations']
    assert (p['time'], p['robot'], p['dy']) == (tp, 1, -0.5)
    robot1 = p['robots']['1']
    assert robot1['error_before'] == pytest.approx(0.2 * math.exp(-(tp - DT)))
    assert robot1['peak_error'] == pytest.approx(math.hypot(0.5, 0.2 * math.exp(-tp)))
    assert robot1['t_peak'] == pytest.approx(tp)
    expected = first_grid_time_after(math.log(50))  # 0.5 e^-s < 1 cm (the x part is tiny)
    assert robot1['recovery_1cm'] == pytest.approx(expected, abs=DT)
    assert p['robots']['2']['recovery_1cm'] == 0.0
    assert p['robots']['2']['peak_error'] == pytest.approx(0.2 * math.exp(-tp) + 0.004)
    assert p['tracking_recovery_1cm'] == pytest.approx(robot1['recovery_1cm'])
    before = metrics['convergence']['tracking']['1cm']['segments'][0]
    assert before['time'] == pytest.approx(first_grid_time_after(math.log(20)))
    md = metrics_markdown(metrics)
    assert 'Robot 1 displaced by (0, -0.5) m' in md


def test_coordination_errors_use_the_pairs_and_components():
    errors = decaying([1.0, 0.5, 0.0])
    run = make_run(
        errors,
        edges=(),
        components=((1, 2), (3,)),
        coordination=True,
    )
    sigma = pair_norms(run, [(1, 2), (1, 3)])
    assert sigma[0] == pytest.approx([0.5, 1.0])
    assert coordination_signal(run)[0] == pytest.approx(1.0)
    assert coordination_signal(run, [(1, 2)])[0] == pytest.approx(0.5)
    metrics = compute_metrics(run)
    assert metrics['run']['primary_signal'] == 'coordination'
    assert 'coordination_in_components' in metrics['convergence']
    assert run.plotted_pairs == ((1, 2), (1, 3), (2, 3))
    assert tracking_norms(errors).shape == (errors.shape[0], 3)


def test_final_values_peaks_and_lyapunov_increases():
    steps = 101
    errors = np.zeros((steps, 2, 2))
    errors[-1, :, 0] = (0.3, 0.1)
    errors[-1, :, 1] = (0.1, 0.1)
    inputs = np.zeros((steps, 2, 2))
    inputs[10, 0, 1] = -7.0
    inputs[20, 1, 0] = 3.0
    v_total = np.linspace(1.0, 0.0, steps)
    v_total[50] = 2.0  # a rise that is not at a perturbation
    v_total[70] = 3.0  # a rise at the perturbation instant: excluded
    mark = PerturbationMark(70 * DT, 1, 0.1, 0.0, 0.0)
    run = make_run(
        errors,
        inputs=inputs,
        v_total=v_total,
        perturbations=(mark,),
        edges=((1, 2),),
        components=((1, 2),),
    )
    metrics = compute_metrics(run)
    final = metrics['final']
    assert final['robots']['1']['norm'] == pytest.approx(math.hypot(0.3, 0.1))
    assert final['mean_error'] == pytest.approx([0.2, 0.1])
    assert final['spread'] == pytest.approx(0.1)
    assert final['pairs'] == {'1-2': pytest.approx(0.2)}
    assert metrics['peaks']['robots']['2'] == {
        'v': 7.0,
        't_v': pytest.approx(10 * DT),
        'omega': 0.0,
        't_omega': 0.0,
    }
    assert metrics['peaks']['omega'] == 3.0
    lyap = metrics['lyapunov']
    assert lyap['increases'] == 1
    assert lyap['max_relative_increase'] == pytest.approx(2.0 / v_total[49] - 1.0)


def test_markdown_tables_keep_their_columns():
    metrics = compute_metrics(make_run(decaying([1.0, 0.5, 0.25])))
    md = metrics_markdown(metrics)
    tables: list[list[str]] = []
    for line in md.splitlines():
        if line.startswith('|'):
            if not tables or not tables[-1]:
                tables.append([])
            tables[-1].append(line)
        elif tables and tables[-1]:
            tables.append([])
    for table in filter(None, tables):
        widths = {line.replace(r'\|', '').count('|') for line in table}
        assert len(widths) == 1, table


def test_a_run_inside_the_repository_is_recorded_by_its_path_relative_to_the_root():
    inside = repository_root() / 'bags' / 'some-run'
    run = dataclasses.replace(make_run(decaying([1.0, 0.5, 0.25])), source=str(inside))
    metrics = compute_metrics(run)
    assert metrics['run']['source'] == 'bags/some-run'
    assert str(repository_root()) not in metrics_markdown(metrics)
