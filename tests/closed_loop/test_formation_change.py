"""Formation changes in closed loop (config/formation_change.yaml): after each change the new
formation is reached, no limit is ever reached, and V never rises between the changes."""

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
    simulate_sampled,
)
from formation_ctrl.core.scenario import schedule_of

from .conftest import paper

NAME = 'formation_change'


@functools.cache
def _run() -> RunResult:
    return simulate_sampled(paper(NAME))


@pytest.mark.parametrize(
    ('start', 'stop', 'within'), [(0.0, 20.0, 15.0), (20.0, 40.0, 18.0), (40.0, 60.0, 5.0)]
)
def test_each_formation_is_reached_before_the_next_change(
    start: float, stop: float, within: float
) -> None:
    run = _run()
    reached = settling_time(run.t, max_tracking_error(run), 0.01, start, stop)
    assert reached is not None and reached - start <= within


def test_the_robots_end_in_the_line_abreast_of_the_first_change() -> None:
    sc = paper(NAME)
    run = _run()
    line = schedule_of(sc).configuration(sc.step_count)
    centre = sc.virtual_centre.reference(float(run.t[-1])).position
    for col, robot in enumerate(line.robots):
        offset, _, _ = robot.offset.evaluate(float(run.t[-1]))
        np.testing.assert_allclose(run.poses[-1, :2, col], centre + offset, atol=1e-3)


def test_the_change_shows_as_a_jump_of_the_error_and_nowhere_else() -> None:
    run = _run()
    error = max_tracking_error(run)
    jumps = np.flatnonzero(np.diff(error) > 0.1)
    assert [float(run.t[k + 1]) for k in jumps] == [20.0]


def test_no_limit_is_reached_and_v_never_rises_between_the_changes() -> None:
    run = _run()
    assert run.saturated is not None and not run.saturated.any()
    verdict = compute_verdict(from_run_result(run, paper(NAME)), **verdict_inputs(run))
    assert verdict.changes == (20.0, 40.0)
    assert verdict.v_monotone, verdict.v_rises
    assert verdict.converged
