"""The safety filter in closed loop: four robots whose paths cross (config/crossing_paths.yaml).

Without the filter they meet in the middle (a collision: closer than the simulator's 0.1 m
contact distance); with it no pair comes closer than min_distance, sampled at 20 Hz and in
continuous time, the QP is never infeasible, and the formation still converges.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from formation_ctrl.analysis.run_data import from_run_result
from formation_ctrl.analysis.verdict import compute_verdict, verdict_inputs
from formation_ctrl.core.reference import (
    RunResult,
    max_tracking_error,
    settling_time,
    simulate_continuous,
    simulate_sampled,
)
from formation_ctrl.core.safety import barrier
from formation_ctrl.core.scenario import Scenario, parse_scenario

from .conftest import paper, paper_mapping

NAME = 'crossing_paths'


@functools.cache
def _unfiltered() -> Scenario:
    data = paper_mapping(NAME)
    del data['safety']
    return parse_scenario(data, f'{NAME} without the safety filter')


@functools.cache
def _run(filtered: bool, continuous: bool = False) -> RunResult:
    sc = paper(NAME) if filtered else _unfiltered()
    if continuous:
        return simulate_continuous(sc, output_period_ns=10_000_000)
    return simulate_sampled(sc)


def _distances(run: RunResult) -> np.ndarray:
    """Pairwise distances ``(K, P)`` [m]."""
    xy = run.poses[:, :2, :]
    iu, ju = np.triu_indices(xy.shape[2], 1)
    return np.asarray(np.hypot(xy[:, 0, iu] - xy[:, 0, ju], xy[:, 1, iu] - xy[:, 1, ju]))


def test_without_the_filter_the_robots_collide_in_the_middle() -> None:
    run = _run(False)
    assert _distances(run).min() < 0.05
    verdict = compute_verdict(from_run_result(run, _unfiltered()))
    assert verdict.proximity.collisions
    assert verdict.proximity.min_distance is not None and verdict.proximity.min_distance < 0.05


@pytest.mark.parametrize('continuous', [False, True])
def test_with_the_filter_no_pair_ever_comes_closer_than_min_distance(continuous: bool) -> None:
    sc = paper(NAME)
    assert sc.safety is not None
    run = _run(True, continuous)
    closest = float(_distances(run).min())
    assert closest >= sc.safety.min_distance
    assert closest > 0.5
    assert run.filtered is not None and run.filtered.any()
    assert run.fallback is not None and not run.fallback.any()


def test_the_barrier_of_every_pair_stays_within_rounding_of_its_safe_set() -> None:
    sc = paper(NAME)
    assert sc.safety is not None
    run = _run(True)
    n = len(sc.robots)
    worst = min(
        barrier(run.poses[k, :, a], run.poses[k, :, b], sc.safety)
        for k in range(run.t.size)
        for a in range(n)
        for b in range(a + 1, n)
    )
    assert worst >= -1e-3


def test_with_the_filter_the_formation_still_converges_within_the_limits() -> None:
    sc = paper(NAME)
    run = _run(True)
    assert settling_time(run.t, max_tracking_error(run), 0.01) is not None
    assert run.saturated is not None and not run.saturated.any()
    for col, r in enumerate(sc.robots):
        assert np.all(np.abs(run.inputs[:, 0, col]) <= r.limits.v_max)
        assert np.all(np.abs(run.inputs[:, 1, col]) <= r.limits.omega_max)


def test_the_verdict_reports_the_filter_and_no_violation() -> None:
    run = _run(True)
    verdict = compute_verdict(from_run_result(run, paper(NAME)), **verdict_inputs(run))
    assert verdict.safety is not None
    assert verdict.safety.min_distance == 0.3 and verdict.safety.violations == ()
    assert verdict.safety.fallback_count == 0
    assert run.filtered is not None
    assert sum(f.saturated for f in verdict.safety.filtered) == int(run.filtered.sum())
    assert not verdict.proximity.collisions
    assert '## Safety filter' in verdict.to_markdown()
