"""The bounded law in closed loop (reference simulator): it converges and never exceeds a limit.

Tracking (IV-A, Kobuki-class limits, 50 Hz), coordination (IV-B, 20 Hz) and six robots with
wheel limits (TurtleBot3 Burger class); the clipped-paper-law twins for contrast.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from formation_ctrl.core.reference import (
    RunResult,
    max_coordination_error,
    max_tracking_error,
    settling_time,
    simulate_continuous,
    simulate_sampled,
)

from .conftest import paper

BOUNDED = (
    'kobuki_tracking_connected_bounded',
    'kobuki_coordination_connected_bounded',
    'turtlebot_hexagon_bounded',
)
CLIPPED = tuple(name.replace('bounded', 'clipped') for name in BOUNDED)


@functools.cache
def _run(name: str) -> RunResult:
    return simulate_sampled(paper(name))


def _signal(name: str, run: RunResult) -> np.ndarray:
    return max_coordination_error(run) if 'coordination' in name else max_tracking_error(run)


def _first_push(name: str) -> float:
    times = [p.time for p in paper(name).perturbations]
    return min(times) if times else float('inf')


@pytest.mark.parametrize('name', BOUNDED + CLIPPED)
def test_no_robot_ever_moves_outside_its_limits(name: str) -> None:
    sc = paper(name)
    run = _run(name)
    for col, r in enumerate(sc.robots):
        v, omega = run.inputs[:, 0, col], run.inputs[:, 1, col]
        assert np.all(np.abs(v) <= r.limits.v_max)
        assert np.all(np.abs(omega) <= r.limits.omega_max)
        wheels = r.limits.wheels
        if wheels is not None:
            assert np.all(np.abs(v) + wheels.half_track * np.abs(omega) <= wheels.bound)


@pytest.mark.parametrize('name', BOUNDED)
def test_the_bounded_law_never_reaches_a_limit_so_it_is_never_saturated(name: str) -> None:
    run = _run(name)
    assert run.saturated is not None and not run.saturated.any()
    assert run.law_inputs is not None
    np.testing.assert_array_equal(run.inputs, run.law_inputs)
    sc = paper(name)
    for col, r in enumerate(sc.robots):
        bounds = sc.a_priori_bounds(r.id)
        assert bounds is not None
        assert np.max(np.abs(run.inputs[:, 0, col])) <= bounds.v
        assert np.max(np.abs(run.inputs[:, 1, col])) <= bounds.omega


@pytest.mark.parametrize('name', CLIPPED)
def test_the_clipped_twins_are_saturated_and_say_so(name: str) -> None:
    run = _run(name)
    assert run.saturated is not None and run.law_inputs is not None
    changed = np.any(run.law_inputs != run.inputs, axis=1)
    np.testing.assert_array_equal(changed, run.saturated)
    assert run.saturated[0].any()


@pytest.mark.parametrize('name', BOUNDED)
def test_the_bounded_law_converges_before_the_push_and_again_after_it(name: str) -> None:
    run = _run(name)
    signal = _signal(name, run)
    push = _first_push(name)
    assert signal[0] > 0.3
    assert settling_time(run.t, signal, 0.01, stop=push) is not None
    assert signal[-1] < 0.01 if 'hexagon' in name else signal[-1] < 1e-3
    if push < run.t[-1]:
        assert settling_time(run.t, signal, 0.01, start=push) is not None


def test_the_bounded_coordination_law_keeps_the_common_offset_of_theorem_3_2() -> None:
    run = _run('kobuki_coordination_connected_bounded')
    assert np.min(np.linalg.norm(run.errors[-1], axis=0)) > 0.5
    assert max_coordination_error(run)[-1] < 1e-3


@pytest.mark.parametrize('name', BOUNDED)
def test_v_never_rises_in_the_sampled_loop_except_at_rounding_level_and_at_the_push(
    name: str,
) -> None:
    run = _run(name)
    steps = np.diff(run.V)
    push = [int(np.searchsorted(run.t, p.time - 1e-9)) for p in paper(name).perturbations]
    for k in push:
        assert steps[k - 1] > 0  # the displacement raises V
        steps[k - 1] = 0.0
    significant = run.V[:-1] > 1e-6 * run.V.max()
    assert np.all(steps[significant] <= 1e-9 * run.V[:-1][significant])


def test_in_continuous_time_the_bounded_v_never_increases() -> None:
    sc = paper('kobuki_tracking_connected_bounded')
    run = simulate_continuous(sc, t_end=40.0, output_period_ns=50_000_000)
    steps = np.diff(run.V)
    assert np.all(steps <= 1e-9 * run.V[0])
    assert run.saturated is not None and not run.saturated.any()
    assert max_tracking_error(run)[-1] < 0.01
