"""When the simulator steps, without ROS: the step grid, the lockstep barrier, real time.

Times are integer nanoseconds of a wall clock the tests make up. Unless a test says otherwise
the grid is the paper's (5 ms steps = the control period), two robots 1 and 2, a deadline of
half a step and a cmd_timeout of 0.5 s.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest

from formation_ctrl.core.errors import ParameterError
from unicycle_sim.stepper import (
    Intake,
    LockstepBarrier,
    PeriodStats,
    RealTimeStepper,
    Step,
    StepTiming,
    every_steps,
)

MS = 1_000_000
PERIOD = 5 * MS
DEADLINE = PERIOD // 2
TIMEOUT = 500 * MS
IDS = (1, 2)


def timing(**overrides: Any) -> StepTiming:
    args: dict[str, Any] = dict(
        period_ns=PERIOD,
        control_rate=200.0,
        scenario_duration=60.0,
        lockstep=False,
        rate=0.0,
        real_time_factor=1.0,
        duration=0.0,
        clock_period=0.05,
        deadline=0.5,
        cmd_timeout=0.5,
    )
    args.update(overrides)
    return StepTiming.of(**args)


def stepper(deadline_ns: int = DEADLINE, step_ns: int = PERIOD) -> RealTimeStepper:
    return RealTimeStepper(
        IDS, step_ns=step_ns, period_ns=PERIOD, deadline_ns=deadline_ns, cmd_timeout_ns=TIMEOUT
    )


def ticking(deadline_ns: int = DEADLINE) -> RealTimeStepper:
    """A stepper whose robots sent their first commands (1: (1, 0.1), 2: (2, 0.2)) at 0."""
    s = stepper(deadline_ns)
    s.command(1, 1.0, 0.1, 0, 0)
    assert s.command(2, 2.0, 0.2, 0, 0).start
    return s


def assert_step(step: Step | None, k: int, commands: list[list[float]], stopped=()) -> None:
    assert step is not None
    assert step.k == k and step.stopped == tuple(stopped)
    np.testing.assert_array_equal(step.commands, commands)


# --- StepTiming -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('overrides', 'step_ns', 'final_step', 'clock_every'),
    [
        ({'lockstep': True, 'real_time_factor': 0.0}, PERIOD, 12000, 10),
        ({'rate': 400.0}, 2_500_000, 24000, 20),
        ({'rate': 100.0, 'duration': 2.0}, 10_000_000, 200, 5),
        # 1.0025 s is 200.5 steps: the run ends at the first step at or after it.
        ({'duration': 1.0025}, PERIOD, 201, 10),
        ({'clock_period': 0.0}, PERIOD, 12000, 1),
        ({'clock_period': 0.001}, PERIOD, 12000, 1),
        ({'lockstep': True, 'rate': 400.0}, PERIOD, 12000, 10),
    ],
)
def test_the_step_grid_follows_the_mode_the_rate_the_duration_and_the_clock_period(
    overrides: dict[str, Any], step_ns: int, final_step: int, clock_every: int
) -> None:
    t = timing(**overrides)
    assert (t.step_ns, t.final_step, t.clock_every) == (step_ns, final_step, clock_every)
    assert t.period_ns == PERIOD


@pytest.mark.parametrize(
    ('overrides', 'deadline_ns', 'cmd_timeout_ns'),
    [
        ({}, 2_500_000, 500_000_000),
        ({'real_time_factor': 2.0}, 1_250_000, 500_000_000),
        ({'deadline': 0.0, 'cmd_timeout': 0.25}, 0, 250_000_000),
        ({'rate': 400.0, 'deadline': 0.9}, 2_250_000, 500_000_000),
        # 1e-10 s is 0.1 ns: an integer wait exceeds it from 1 ns on.
        ({'cmd_timeout': 1e-10}, 2_500_000, 0),
    ],
)
def test_the_real_time_budget_is_the_deadline_fraction_of_a_wall_step_and_the_timeout_in_ns(
    overrides: dict[str, Any], deadline_ns: int, cmd_timeout_ns: int
) -> None:
    t = timing(**overrides)
    assert (t.deadline_ns, t.cmd_timeout_ns) == (deadline_ns, cmd_timeout_ns)


@pytest.mark.parametrize(
    ('overrides', 'name'),
    [
        ({'real_time_factor': 0.0}, 'real_time_factor'),
        ({'real_time_factor': math.inf}, 'real_time_factor'),
        ({'lockstep': True, 'real_time_factor': -1.0}, 'real_time_factor'),
        ({'rate': -5.0}, 'rate'),
        ({'rate': math.nan}, 'rate'),
        ({'duration': -1.0}, 'duration'),
        ({'clock_period': -0.1}, 'clock_period'),
        ({'deadline': 1.0}, 'deadline'),
        ({'deadline': -0.5}, 'deadline'),
        ({'cmd_timeout': math.inf}, 'cmd_timeout'),
    ],
)
def test_a_value_the_grid_cannot_use_is_a_parameter_error_naming_it(
    overrides: dict[str, Any], name: str
) -> None:
    value = overrides[name]
    with pytest.raises(
        ParameterError, match=re.escape(f'parameter {name}: invalid value {value!r}')
    ):
        timing(**overrides)


def test_a_lockstep_run_may_go_as_fast_as_possible() -> None:
    assert timing(lockstep=True, real_time_factor=0.0).real_time_factor == 0.0


# --- LockstepBarrier ---------------------------------------------------------------------------


def barrier(rtf: float = 0.0, start: int = 0) -> LockstepBarrier:
    b = LockstepBarrier(IDS, period_ns=PERIOD, real_time_factor=rtf)
    b.start(start)
    return b


@pytest.mark.parametrize(('robot', 'step'), [(3, 0), (0, 0), (1, 1), (1, -1), (2, 7)], ids=str)
def test_the_barrier_ignores_a_command_for_another_step_or_from_an_unknown_robot(
    robot: int, step: int
) -> None:
    b = barrier()
    offer = b.offer(robot, step, 1.0, 0.5, 10)
    assert not offer.accepted and offer.step is None and offer.problem == ''
    assert b.pending == {} and b.missing() == [1, 2]


def test_the_barrier_steps_once_every_robot_sent_its_command_in_robot_order() -> None:
    b = barrier()
    first = b.offer(2, 0, 2.0, -0.2, 10)
    assert first.accepted and first.step is None and b.missing() == [1]
    second = b.offer(1, 0, 1.0, 0.1, 20)
    assert_step(second.step, 1, [[1.0, 2.0], [0.1, -0.2]])
    assert b.k == 1 and b.pending == {} and b.missing() == [1, 2]
    # The next step takes the commands for step 1 only.
    assert not b.offer(1, 0, 9.0, 9.0, 30).accepted
    b.offer(1, 1, 3.0, 0.3, 30)
    assert_step(b.offer(2, 1, 4.0, 0.4, 40).step, 2, [[3.0, 4.0], [0.3, 0.4]])


def test_a_repeated_command_for_the_current_step_replaces_the_first() -> None:
    b = barrier()
    b.offer(1, 0, 1.0, 0.1, 10)
    b.offer(1, 0, 5.0, 0.5, 11)
    assert_step(b.offer(2, 0, 2.0, 0.2, 12).step, 1, [[5.0, 2.0], [0.5, 0.2]])


@pytest.mark.parametrize(('v', 'omega'), [(math.nan, 0.0), (0.0, math.inf), (-math.inf, math.nan)])
def test_a_non_finite_command_for_the_current_step_is_a_problem_naming_it(
    v: float, omega: float
) -> None:
    b = barrier()
    offer = b.offer(2, 0, v, omega, 10)
    assert not offer.accepted and offer.step is None
    assert offer.problem == (
        f'robot 2 sent a non-finite command v={v!r}, omega={omega!r} for step 0'
    )
    assert b.pending == {}


def test_a_non_finite_command_for_another_step_is_ignored_like_any_other() -> None:
    assert barrier().offer(2, 3, math.nan, 0.0, 10).problem == ''


@pytest.mark.parametrize(
    ('rtf', 'start', 'k', 'due'),
    [
        (1.0, 0, 0, 5 * MS),
        (1.0, 1_000, 0, 5 * MS + 1_000),
        (2.0, 0, 0, 2_500_000),
        (0.5, 7, 3, 40 * MS + 7),
        (3.0, 0, 0, 1_666_666),  # 5e6 / 3 = 1666666.67: truncated
    ],
)
def test_a_paced_step_is_due_at_the_start_plus_its_sim_time_over_the_factor(
    rtf: float, start: int, k: int, due: int
) -> None:
    b = barrier(rtf, start)
    b.k = k
    b.offer(1, k, 1.0, 0.0, start)
    offer = b.offer(2, k, 2.0, 0.0, start)
    assert offer.accepted and offer.step is None and b.pace_due == due
    assert b.pace(due - 1) is None
    assert_step(b.pace(due), k + 1, [[1.0, 2.0], [0.0, 0.0]])
    assert b.pace_due is None and b.pace(due + PERIOD) is None


def test_a_paced_step_whose_time_has_come_is_taken_when_the_last_command_arrives() -> None:
    b = barrier(1.0)
    b.offer(1, 0, 1.0, 0.0, 0)
    assert_step(b.offer(2, 0, 2.0, 0.0, 5 * MS).step, 1, [[1.0, 2.0], [0.0, 0.0]])
    assert b.pace_due is None


def test_a_repeated_command_after_the_paced_time_takes_the_step_exactly_once() -> None:
    b = barrier(1.0)
    b.offer(1, 0, 1.0, 0.0, 0)
    b.offer(2, 0, 2.0, 0.0, 0)
    assert b.pace_due == 5 * MS
    assert_step(b.offer(2, 0, 3.0, 0.0, 6 * MS).step, 1, [[1.0, 3.0], [0.0, 0.0]])
    assert b.pace(7 * MS) is None and b.k == 1


def test_the_barrier_measures_the_wait_since_the_start_and_since_the_last_step() -> None:
    b = barrier(0.0, start=100)
    assert b.waited(1_100) == 1_000
    b.offer(1, 0, 1.0, 0.0, 2_000)
    b.offer(2, 0, 1.0, 0.0, 3_000)
    assert b.waited(3_500) == 500


# --- RealTimeStepper: first commands and on-time steps -----------------------------------------


def test_the_stepper_starts_ticking_once_every_robot_sent_a_first_command() -> None:
    s = stepper()
    first = s.command(1, 1.0, 0.1, 0, 100)
    assert first.intake is Intake.FRESH and not first.start and not s.ticking
    assert s.silent() == [2]
    second = s.command(2, 2.0, 0.2, 0, 200)
    assert second.start and second.step is None and s.ticking
    assert not s.command(2, 2.5, 0.25, 0, 300).start  # only once


def test_a_step_with_every_command_on_time_is_taken_at_the_tick_without_misses() -> None:
    s = ticking()
    assert_step(s.tick(PERIOD), 1, [[1.0, 2.0], [0.1, 0.2]])
    assert s.deadline_at is None and s.silent() == [1, 2]
    for robot, v in ((1, 3.0), (2, 4.0)):
        out = s.command(robot, v, 0.0, 1, PERIOD + MS)
        assert out.intake is Intake.FRESH and out.step is None
    assert_step(s.tick(2 * PERIOD), 2, [[3.0, 4.0], [0.0, 0.0]])
    assert s.misses == 0 and s.ticks == [PERIOD, 2 * PERIOD]


# --- late commands and deadlines ---------------------------------------------------------------


def test_a_tick_with_a_command_missing_waits_until_the_deadline() -> None:
    s = ticking()
    s.tick(PERIOD)
    s.command(1, 3.0, 0.3, 1, PERIOD + MS)
    assert s.tick(2 * PERIOD) is None
    assert s.deadline_at == 2 * PERIOD + DEADLINE
    assert s.deadline(2 * PERIOD + DEADLINE - 1) is None


def test_a_command_late_but_within_the_deadline_completes_the_waiting_step_at_once() -> None:
    s = ticking()
    s.tick(PERIOD)
    s.command(1, 3.0, 0.3, 1, PERIOD + MS)
    s.tick(2 * PERIOD)
    out = s.command(2, 4.0, 0.4, 1, 2 * PERIOD + MS)
    assert out.intake is Intake.FRESH
    assert_step(out.step, 2, [[3.0, 4.0], [0.3, 0.4]])
    assert s.misses == 0 and s.deadline_at is None
    assert s.deadline(2 * PERIOD + DEADLINE) is None


def test_at_the_deadline_the_late_robot_keeps_its_previous_command_and_misses_once() -> None:
    s = ticking()
    s.tick(PERIOD)
    s.command(1, 3.0, 0.3, 1, PERIOD + MS)
    s.tick(2 * PERIOD)
    assert_step(s.deadline(2 * PERIOD + DEADLINE), 2, [[3.0, 2.0], [0.3, 0.2]])
    assert s.misses == 1 and s.deadline_at is None


def test_a_command_for_a_step_already_taken_is_held_as_newest_but_not_fresh() -> None:
    s = ticking()
    s.tick(PERIOD)
    s.command(1, 3.0, 0.3, 1, PERIOD + MS)
    s.tick(2 * PERIOD)
    s.deadline(2 * PERIOD + DEADLINE)  # step 2 taken without robot 2's command for step 1
    s.command(1, 5.0, 0.5, 2, 2 * PERIOD + 3 * MS)
    late = s.command(2, 4.0, 0.4, 1, 2 * PERIOD + 4 * MS)
    assert late.intake is Intake.LATE and late.step is None
    assert s.silent() == [2]
    # The due step waits for robot 2's own command, then goes on with the late one held.
    assert s.tick(3 * PERIOD) is None
    assert_step(s.deadline(3 * PERIOD + DEADLINE), 3, [[5.0, 4.0], [0.5, 0.4]])
    assert s.misses == 2


def test_a_command_two_steps_late_is_held_but_the_step_still_misses_it() -> None:
    s = ticking()
    s.tick(PERIOD)  # step 1, both on time
    for k in (2, 3):  # robot 2 sends nothing for steps 1 and 2
        s.command(1, float(k), 0.0, k - 1, k * PERIOD - MS)
        s.tick(k * PERIOD)
        s.deadline(k * PERIOD + DEADLINE)
    s.command(1, 4.0, 0.0, 3, 4 * PERIOD - 2 * MS)
    out = s.command(2, 7.0, 0.7, 1, 4 * PERIOD - MS)  # computed for step 1, due is 3
    assert out.intake is Intake.LATE and s.held_step[2] == 1
    assert s.tick(4 * PERIOD) is None
    assert_step(s.deadline(4 * PERIOD + DEADLINE), 4, [[4.0, 7.0], [0.0, 0.7]])
    assert s.misses == 3


def test_an_older_command_arriving_after_a_newer_one_is_ignored() -> None:
    s = ticking()
    s.command(2, 6.0, 0.6, 5, MS)
    out = s.command(2, 4.0, 0.4, 4, 2 * MS)
    assert out.intake is Intake.OVERTAKEN and out.step is None
    assert s.held_step[2] == 5 and s.last_command[2] == MS
    np.testing.assert_array_equal(s.held[:, 1], [6.0, 0.6])


def test_a_repeated_command_for_the_held_step_replaces_it() -> None:
    s = ticking()
    assert s.command(2, 6.0, 0.6, 0, MS).intake is Intake.FRESH
    np.testing.assert_array_equal(s.held[:, 1], [6.0, 0.6])


def test_with_no_deadline_a_due_step_never_waits_and_counts_the_miss() -> None:
    s = ticking(deadline_ns=0)
    s.tick(PERIOD)
    s.command(1, 3.0, 0.3, 1, PERIOD + MS)
    assert_step(s.tick(2 * PERIOD), 2, [[3.0, 2.0], [0.3, 0.2]])
    assert s.misses == 1 and s.deadline_at is None


def test_a_tick_while_a_deadline_is_pending_moves_the_deadline_on() -> None:
    s = ticking()
    s.tick(PERIOD)
    s.tick(2 * PERIOD)
    assert s.tick(2 * PERIOD + MS) is None
    assert s.deadline_at == 2 * PERIOD + MS + DEADLINE


def test_at_twice_the_control_rate_a_command_stays_fresh_for_both_steps_of_its_control_step() -> (
    None
):
    s = stepper(step_ns=PERIOD // 2)
    s.command(1, 1.0, 0.0, 0, 0)
    s.command(2, 2.0, 0.0, 0, 0)
    s.tick(PERIOD // 2)  # k = 1 is still control step 0
    assert s.due_control_step == 0
    assert s.command(1, 1.5, 0.0, 0, PERIOD // 2 + 1).intake is Intake.FRESH
    s.command(2, 2.5, 0.0, 0, PERIOD // 2 + 1)
    s.tick(PERIOD)  # k = 2 is control step 1
    assert s.due_control_step == 1 and s.misses == 0
    assert s.command(1, 1.7, 0.0, 0, PERIOD + 1).intake is Intake.LATE


# --- Twist commands, bad input -----------------------------------------------------------------


def test_a_twist_command_is_fresh_on_arrival_whatever_step_is_held() -> None:
    s = ticking()
    s.command(2, 6.0, 0.6, 9, MS)
    out = s.command(2, 0.5, -0.5, None, 2 * MS)
    assert out.intake is Intake.FRESH and s.held_step[2] == 9
    np.testing.assert_array_equal(s.held[:, 1], [0.5, -0.5])


def test_twist_commands_alone_start_and_step_the_run() -> None:
    s = stepper()
    s.command(1, 1.0, 0.0, None, 0)
    assert s.command(2, 2.0, 0.0, None, 0).start
    s.tick(PERIOD)
    s.command(1, 1.5, 0.0, None, PERIOD + MS)
    s.tick(2 * PERIOD)
    out = s.command(2, 2.5, 0.0, None, 2 * PERIOD + MS)
    assert_step(out.step, 2, [[1.5, 2.5], [0.0, 0.0]])
    assert s.misses == 0


@pytest.mark.parametrize(('v', 'omega'), [(math.nan, 0.0), (1.0, -math.inf)])
def test_a_non_finite_command_is_ignored_and_reported_once_per_robot(
    v: float, omega: float
) -> None:
    s = ticking()
    first = s.command(2, v, omega, 1, MS)
    again = s.command(2, v, omega, 2, 2 * MS)
    other = s.command(1, v, omega, 1, 3 * MS)
    assert [o.intake for o in (first, again, other)] == [Intake.NON_FINITE] * 3
    assert [o.report for o in (first, again, other)] == [True, False, True]
    np.testing.assert_array_equal(s.held, [[1.0, 2.0], [0.1, 0.2]])
    assert s.last_command == {1: 0, 2: 0} and s.held_step == {1: 0, 2: 0}


def test_a_command_from_an_unknown_robot_is_ignored() -> None:
    s = stepper()
    assert s.command(3, 1.0, 0.0, 0, 0).intake is Intake.UNKNOWN
    assert s.last_command == {} and s.silent() == [1, 2]


# --- cmd_timeout -------------------------------------------------------------------------------


def silent_robot_2(s: RealTimeStepper, until_k: int) -> list[Step]:
    """Robot 1 commands every step on time up to step ``until_k``; robot 2 stays silent."""
    steps = []
    for k in range(1, until_k + 1):
        now = k * PERIOD
        s.command(1, 1.0, 0.1, k - 1, now - MS)
        step = s.tick(now) or s.deadline(now + DEADLINE)
        assert step is not None
        steps.append(step)
    return steps


#: Robot 2 commands at 0 only. From step 2 on each step is taken at its deadline,
#: k * PERIOD + DEADLINE; the first after TIMEOUT (0.5 s) stops robot 2: k = 100 at 0.5025 s.
STOP_K = (TIMEOUT - DEADLINE) // PERIOD + 1


def test_a_robot_silent_for_longer_than_cmd_timeout_is_stopped_at_the_next_step() -> None:
    s = ticking()
    steps = silent_robot_2(s, STOP_K)
    assert STOP_K == 100
    assert all(step.stopped == () for step in steps[:-1])
    np.testing.assert_array_equal(steps[-2].commands[:, 1], [2.0, 0.2])
    assert_step(steps[-1], STOP_K, [[1.0, 0.0], [0.1, 0.0]], stopped=(2,))
    assert s.stopped == {2} and s.ever_stopped == {2}
    # Steps 2 .. 99 missed robot 2's command (step 1 had it); the stopping step is no miss.
    assert s.misses == STOP_K - 2


def test_a_stopped_robot_neither_delays_the_steps_nor_counts_misses() -> None:
    s = ticking()
    silent_robot_2(s, STOP_K)
    misses = s.misses
    s.command(1, 1.0, 0.1, STOP_K, (STOP_K + 1) * PERIOD - MS)
    step = s.tick((STOP_K + 1) * PERIOD)
    assert_step(step, STOP_K + 1, [[1.0, 0.0], [0.1, 0.0]])
    assert s.misses == misses


def test_a_stopped_robot_that_commands_again_moves_again_and_is_remembered() -> None:
    s = ticking()
    silent_robot_2(s, STOP_K)
    now = (STOP_K + 1) * PERIOD
    s.command(1, 1.0, 0.1, STOP_K, now - 2 * MS)
    out = s.command(2, 3.0, 0.3, STOP_K, now - MS)
    assert out.resumed and out.intake is Intake.FRESH and s.stopped == set()
    assert not s.command(2, 3.0, 0.3, STOP_K, now - MS).resumed
    assert_step(s.tick(now), STOP_K + 1, [[1.0, 3.0], [0.1, 0.3]])
    assert s.ever_stopped == {2}


def test_a_stopped_robot_back_with_a_late_command_is_waited_for_and_misses() -> None:
    s = ticking()
    silent_robot_2(s, STOP_K)
    misses = s.misses
    now = (STOP_K + 1) * PERIOD
    s.command(1, 1.0, 0.1, STOP_K, now - 2 * MS)
    out = s.command(2, 3.0, 0.3, STOP_K - 1, now - MS)
    assert out.intake is Intake.LATE and out.resumed
    assert s.tick(now) is None
    assert_step(s.deadline(now + DEADLINE), STOP_K + 1, [[1.0, 3.0], [0.1, 0.3]])
    assert s.misses == misses + 1


# --- period statistics -------------------------------------------------------------------------


def percentile(values: list[float], q: float) -> float:
    """Linear interpolation between the closest ranks (numpy's default), by hand."""
    ordered = sorted(values)
    pos = q / 100 * (len(ordered) - 1)
    low = math.floor(pos)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (pos - low) * (ordered[high] - ordered[low])


@pytest.mark.parametrize(
    'ticks',
    [
        [0, 5 * MS],
        [0, 5 * MS, 10 * MS, 20 * MS],
        [1_000, 6_000_123, 11_000_000, 15_999_999, 21_000_000, 40_000_000],
        [7 * MS * k + (k % 3) * 123_456 for k in range(200)],
    ],
)
def test_the_period_statistics_are_those_of_the_gaps_between_ticks_in_ms(
    ticks: list[int],
) -> None:
    gaps = [(b - a) / 1e6 for a, b in zip(ticks, ticks[1:], strict=False)]
    stats = PeriodStats.of_ticks(ticks)
    assert stats is not None
    assert stats.mean == pytest.approx(sum(gaps) / len(gaps), rel=1e-12)
    assert stats.p50 == pytest.approx(percentile(gaps, 50), rel=1e-12)
    assert stats.p99 == pytest.approx(percentile(gaps, 99), rel=1e-12)
    assert stats.max == pytest.approx(max(gaps), rel=1e-12)


@pytest.mark.parametrize('ticks', [[], [5 * MS]])
def test_fewer_than_two_ticks_have_no_period_statistics(ticks: list[int]) -> None:
    assert PeriodStats.of_ticks(ticks) is None


def test_the_stepper_records_every_tick_for_the_statistics() -> None:
    s = ticking()
    for now in (5 * MS, 10 * MS, 16 * MS):
        s.tick(now)
    stats = s.period_stats()
    assert stats is not None and (stats.mean, stats.max) == pytest.approx((5.5, 6.0))


@pytest.mark.parametrize(
    ('rate', 'step_ns', 'every'),
    [
        (20.0, PERIOD, 10),
        (0.0, PERIOD, 0),
        (1e6, PERIOD, 1),
        (30.0, PERIOD, 7),
        (1.0, 20 * MS, 50),
    ],
)
def test_a_rate_of_sim_time_is_the_nearest_whole_number_of_steps_at_least_one(
    rate: float, step_ns: int, every: int
) -> None:
    assert every_steps(rate, step_ns, 'tf_rate') == every


@pytest.mark.parametrize('rate', [math.nan, -1.0, math.inf, 1e-300])
def test_an_unusable_tf_rate_is_a_parameter_error_naming_it(rate: float) -> None:
    with pytest.raises(ParameterError, match='parameter tf_rate: invalid value'):
        timing(tf_rate=rate)


def test_the_tf_decimation_is_of_sim_time_in_both_modes() -> None:
    assert timing(lockstep=True, tf_rate=20.0).tf_every == 10
    assert timing(rate=100.0, tf_rate=20.0).tf_every == 5
    assert timing(rate=50.0, tf_rate=100.0).tf_every == 1  # at most every step
    assert timing(rate=1000.0, tf_rate=20.0).tf_every == 50
    assert timing().tf_every == 0
