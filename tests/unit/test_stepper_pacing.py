"""Real-time pacing without ROS: the absolute schedule, wake-ups, catching up, hop latencies.

Times are integer nanoseconds of a wall clock the tests make up; the grid is the paper's (5 ms
steps = the control period), two robots 1 and 2, a deadline of half a step.
"""

from __future__ import annotations

import math
import random

import pytest

from unicycle_sim.pacing import HOPS, HopLog, HopStats, PeriodStats, Schedule
from unicycle_sim.stepper import CATCH_UP, RealTimeStepper, Step

MS = 1_000_000
PERIOD = 5 * MS
DEADLINE = PERIOD // 2
IDS = (1, 2)


def stepper(real_time_factor: float = 1.0, deadline_ns: int = DEADLINE) -> RealTimeStepper:
    return RealTimeStepper(
        IDS,
        step_ns=PERIOD,
        period_ns=PERIOD,
        deadline_ns=deadline_ns,
        cmd_timeout_ns=500 * MS,
        real_time_factor=real_time_factor,
    )


def started(start: int = 0, real_time_factor: float = 1.0) -> RealTimeStepper:
    """A stepper whose robots both sent their first command at ``start``."""
    s = stepper(real_time_factor)
    s.command(1, 1.0, 0.1, 0, start)
    assert s.command(2, 2.0, 0.2, 0, start).start
    return s


def both_command(s: RealTimeStepper, now: int) -> Step | None:
    """Both robots send their command for the control step due next (fresh); the step this
    completes, if one was waiting for them."""
    k = s.k
    return [s.command(i, float(i), 0.0, k, now) for i in IDS][-1].step


# --- the schedule ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('schedule', 'k', 'due'),
    [
        (Schedule(1_000, 0, PERIOD), 0, 1_000),
        (Schedule(1_000, 0, PERIOD), 7, 1_000 + 7 * PERIOD),
        (Schedule(1_000, 4, PERIOD), 5, 1_000 + PERIOD),
        (Schedule(0, 0, PERIOD, 2.0), 3, 7_500_000),
        (Schedule(0, 0, PERIOD, 0.5), 3, 30 * MS),
        # 1/3 of a 5 ms step per step: 5e6 / 3 * 2 = 3333333.33 ns, rounded.
        (Schedule(0, 0, PERIOD, 3.0), 2, 3_333_333),
        (Schedule(0, 0, PERIOD), 12_000, 60_000 * MS),
    ],
)
def test_step_k_is_due_at_the_start_plus_its_sim_time_over_the_factor(
    schedule: Schedule, k: int, due: int
) -> None:
    assert schedule.due(k) == due


@pytest.mark.parametrize(('step_ns', 'factor'), [(0, 1.0), (PERIOD, 0.0), (PERIOD, math.nan)])
def test_a_schedule_needs_a_positive_step_and_factor(step_ns: int, factor: float) -> None:
    with pytest.raises(ValueError, match='real-time factor > 0'):
        Schedule(0, 0, step_ns, factor)


def test_the_schedule_starts_with_the_first_commands_of_every_robot() -> None:
    s = stepper()
    assert s.next_wake() is None and s.wake(10 * PERIOD) is None and s.ticks == []
    s.command(1, 1.0, 0.1, 0, 3 * MS)
    assert s.schedule is None
    s.command(2, 2.0, 0.2, 0, 4 * MS)
    assert s.schedule == Schedule(4 * MS, 0, PERIOD)
    assert s.next_wake() == 4 * MS + PERIOD


def test_jittered_wake_ups_never_shift_the_schedule() -> None:
    """Each step is ticked late by a random 0-2.5 ms; the next step stays due on the grid."""
    rng = random.Random(7)
    s = started(start=1_000)
    jitters = []
    for k in range(1, 400):
        due = 1_000 + k * PERIOD
        assert s.next_wake() == due
        both_command(s, due - MS)
        jitter = rng.randrange(PERIOD // 2)
        jitters.append(jitter)
        step = s.wake(due + jitter)
        assert step is not None and step.k == k
    assert s.lateness == jitters and s.lags == jitters
    assert s.misses == 0 and s.next_wake() == 1_000 + 400 * PERIOD


def test_a_wake_up_before_the_due_time_does_nothing() -> None:
    s = started()
    assert s.wake(PERIOD - 1) is None
    assert s.ticks == [] and s.lateness == [] and s.next_wake() == PERIOD


def test_a_due_step_waiting_for_a_command_wakes_at_its_deadline_counted_from_the_tick() -> None:
    s = started()
    assert s.wake(PERIOD) is not None  # step 1: the first commands are fresh for it
    s.command(1, 1.0, 0.0, 1, PERIOD + MS)  # robot 2 owes its command for step 2
    late_tick = 2 * PERIOD + 2 * MS
    assert s.wake(late_tick) is None
    assert s.next_wake() == late_tick + DEADLINE == s.deadline_at
    assert s.wake(late_tick + DEADLINE - 1) is None
    step = s.wake(late_tick + DEADLINE)
    assert step is not None and step.k == 2 and s.misses == 1
    assert s.lateness == [0, 2 * MS] and s.lags == [0, 2 * MS + DEADLINE]
    assert s.next_wake() == 3 * PERIOD  # back on the grid


def test_a_stalled_run_catches_up_at_twice_the_pace_and_skips_no_step() -> None:
    """Step 1 is ticked 21 ms late; the steps due meanwhile are ticked every half step (2.5
    ms, CATCH_UP = 2), the controllers answering each step 1 ms after it is taken, until the
    run is back on the schedule (step 10 at 50 ms)."""
    assert CATCH_UP == 2.0
    s = started()
    both_command(s, MS)
    taken_at = PERIOD + 21 * MS
    taken = [s.wake(taken_at)]
    ticks = [taken_at]
    while s.k < 10:
        now = s.next_wake()
        assert now is not None
        both_command(s, taken_at + MS)  # the answer to the step just taken
        step = s.wake(max(now, taken_at + MS))
        assert step is not None
        taken_at = max(now, taken_at + MS)
        ticks.append(now)
        taken.append(step)
    assert [step.k for step in taken if step is not None] == list(range(1, 11))
    assert ticks == [26 * MS + g * 2_500_000 for g in range(9)] + [50 * MS]
    assert s.misses == 0 and s.lateness == [21 * MS] + [0] * 9
    assert s.lags == [(21 - 2.5 * g) * MS for g in range(9)] + [0]


def test_a_run_at_twice_real_time_is_due_every_half_period() -> None:
    s = started(real_time_factor=2.0)
    for k in range(1, 5):
        both_command(s, 0)
        assert s.next_wake() == k * PERIOD // 2
        assert s.wake(k * PERIOD // 2) is not None


# --- hop latencies -----------------------------------------------------------------------------


def hop_log() -> HopLog:
    log = HopLog(IDS, PERIOD)
    for k in range(3):
        for col in range(2):
            log.published(col, k, 100 * MS * k + col * MS)
    return log


def test_a_command_with_stamps_in_order_gives_every_hop() -> None:
    log = hop_log()
    # Robot 2's odometry of step 1 went out at 101 ms; its error at 101.4, command at 101.9,
    # received at 102.2.
    log.command(2, PERIOD, 101_400_000, 101_900_000, 102_200_000)
    assert log.commands == 1
    assert log.hops == {
        'odom_to_error': [400_000],
        'error_to_command': [500_000],
        'command_to_sim': [300_000],
        'round_trip': [1_200_000],
    }


@pytest.mark.parametrize(
    ('error_sent', 'sent', 'why'),
    [
        (0, 0, 'lockstep: no stamps'),
        (5 * 10**15, 5 * 10**15 + 1, "another host's clock"),
        (99 * MS, 101_900_000, 'error before the odometry'),
        (101_900_000, 101_400_000, 'command before the error'),
        (101_400_000, 103 * MS, 'command after its reception'),
    ],
)
def test_a_command_without_stamps_on_our_clock_counts_the_round_trip_only(
    error_sent: int, sent: int, why: str
) -> None:
    log = hop_log()
    log.command(2, PERIOD, error_sent, sent, 102_200_000)
    assert log.hops['round_trip'] == [1_200_000], why
    assert all(log.hops[h] == [] for h in HOPS[:3]), why
    assert log.stats().split == 0 and log.stats().commands == 1


@pytest.mark.parametrize(
    ('robot', 'stamp', 'received'),
    [
        (3, PERIOD, 102 * MS),
        (1, 3 * PERIOD, 400 * MS),
        (1, PERIOD + 1, 102 * MS),
        (1, PERIOD, 99 * MS),
    ],
    ids=['unknown robot', 'step never published', 'off the step grid', 'received before sent'],
)
def test_a_command_that_matches_no_published_odometry_is_not_counted(
    robot: int, stamp: int, received: int
) -> None:
    log = hop_log()
    log.command(robot, stamp, 0, 0, received)
    assert log.commands == 0 and log.hops['round_trip'] == []


def test_an_odometry_published_twice_for_a_step_keeps_its_first_time() -> None:
    log = HopLog(IDS, PERIOD)
    log.published(0, 0, 10)
    log.published(0, 0, 20)
    log.published(0, 2, 30)  # step 1 missing: not recorded out of order
    log.command(1, 0, 0, 0, 50)
    assert log.hops['round_trip'] == [40]


def test_the_hop_statistics_are_those_of_each_hop_in_ms() -> None:
    log = hop_log()
    log.command(1, 0, 1 * MS, 2 * MS, 4 * MS)
    log.command(2, 0, 2 * MS, 4 * MS, 5 * MS)
    log.command(1, PERIOD, 0, 0, 103 * MS)
    stats = log.stats()
    assert (stats.commands, stats.split) == (3, 2)
    assert stats.odom_to_error == PeriodStats(1.0, 1.0, 1.0, 1.0)
    assert stats.error_to_command == PeriodStats(1.5, 1.5, 1.99, 2.0)
    assert stats.command_to_sim == PeriodStats(1.5, 1.5, 1.99, 2.0)
    assert stats.round_trip == PeriodStats(11 / 3, 4.0, 4.0, 4.0)
    assert HopLog(IDS, PERIOD).stats() == HopStats(0, 0, None, None, None, None)
    assert stats.to_dict()['round_trip'] == {'mean': 11 / 3, 'p50': 4.0, 'p99': 4.0, 'max': 4.0}


# --- spreads ------------------------------------------------------------------------------------


def percentile(values: list[float], q: float) -> float:
    """Linear interpolation between the closest ranks (numpy's default), by hand."""
    ordered = sorted(values)
    pos = q / 100 * (len(ordered) - 1)
    low = math.floor(pos)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (pos - low) * (ordered[high] - ordered[low])


@pytest.mark.parametrize(
    'durations',
    [[0], [5 * MS], [3, 1, 2], [7 * MS * k % 11_000_017 for k in range(1, 300)]],
)
def test_a_spread_is_the_mean_median_99th_percentile_and_maximum_in_ms(
    durations: list[int],
) -> None:
    stats = PeriodStats.of_ns(durations)
    ms = [d / 1e6 for d in durations]
    assert stats is not None
    assert stats.mean == pytest.approx(sum(ms) / len(ms), rel=1e-12, abs=1e-15)
    assert stats.p50 == pytest.approx(percentile(ms, 50), rel=1e-12, abs=1e-15)
    assert stats.p99 == pytest.approx(percentile(ms, 99), rel=1e-12, abs=1e-15)
    assert stats.max == max(ms)


def test_there_is_no_spread_of_nothing() -> None:
    assert PeriodStats.of_ns([]) is None
