"""formation_ctrl.recording.timing: the recorder's log times and drain, the replay's pacing."""

from __future__ import annotations

import math

import pytest

from formation_ctrl.recording.timing import ClockSchedule, LogTimes, Pacing, drained

from .bag_helpers import clock, tracking_error, twist


def receive_at(t_ns: int):
    calls = []

    def receive() -> int:
        calls.append(t_ns)
        return t_ns

    return receive, calls


def test_stamped_messages_are_filed_under_their_stamp_and_the_clock_under_its_value():
    times = LogTimes('stamp')
    receive, calls = receive_at(999)
    assert times.of(tracking_error(1, 0, 30, 0.0, 0.0, 0.0), True, False, receive) == 30
    assert times.of(clock(20), True, True, receive) == 20
    assert (times.last_stamp, times.last_clock) == (30, 20)
    assert not calls  # the reception time is not even asked for


def test_a_message_without_stamp_takes_the_clock_else_the_last_stamp_else_its_reception():
    times = LogTimes('stamp')
    receive, calls = receive_at(999)
    assert times.of(twist(0.1), False, False, receive) == 999
    assert calls == [999]
    times.of(tracking_error(1, 0, 40, 0.0, 0.0, 0.0), True, False, receive)
    assert times.of(twist(0.1), False, False, receive) == 40
    times.of(clock(35), True, True, receive)
    assert times.of(twist(0.1), False, False, receive) == 35


def test_the_receive_policy_files_everything_at_its_reception_and_never_before_zero():
    times = LogTimes('receive')
    receive, _ = receive_at(-5)
    assert times.of(tracking_error(1, 0, 30, 0.0, 0.0, 0.0), True, False, receive) == 0
    receive, _ = receive_at(77)
    assert times.of(clock(20), True, True, receive) == 77
    with pytest.raises(ValueError, match='wall'):
        LogTimes('wall')


@pytest.mark.parametrize(
    ('now', 'expected'),
    [(10.1, False), (10.25, True), (11.9, False), (12.0, True)],
)
def test_a_stop_waits_for_a_quiet_spell_or_the_timeout(now, expected):
    last_message = now - 0.1 if now < 10.2 or now > 11 else now - 0.3
    assert drained(now, 10.0, last_message, quiet=0.2, timeout=2.0) is expected


def test_messages_are_due_at_their_log_time_spacing_divided_by_the_rate():
    pacing = Pacing(rate=2.0, wall0=100.0, log0=1_000_000_000)
    assert pacing.due(1_000_000_000) == 100.0
    assert pacing.due(3_000_000_000) == pytest.approx(101.0, abs=1e-12)
    assert pacing.position(101.0) == 3_000_000_000
    fast = Pacing(rate=0.0, wall0=100.0, log0=5)
    assert fast.due(10**18) == -math.inf and fast.position(1e9) == 5


def test_a_rate_change_goes_on_from_the_replay_time_reached():
    slow = Pacing(rate=0.5, wall0=0.0, log0=0)
    faster = slow.at_rate(4.0, wall=2.0, last_log=900_000_000)  # reached 1 s of replay
    assert faster.log0 == 1_000_000_000 and faster.wall0 == 2.0
    assert faster.due(1_000_000_000) == 2.0
    assert faster.due(3_000_000_000) == pytest.approx(2.5, abs=1e-12)
    fast = Pacing(rate=0.0, wall0=0.0, log0=0)
    paced = fast.at_rate(1.0, wall=7.0, last_log=4_000_000_000)
    assert (paced.wall0, paced.log0) == (7.0, 4_000_000_000)
    assert paced.due(4_500_000_000) == pytest.approx(7.5, abs=1e-12)


def test_the_clock_goes_to_each_later_message_time_once_and_never_backwards():
    ticks = ClockSchedule(period=0.01, wall0=5.0)
    assert [ticks.before(t) for t in (100, 100, 250, 200, 250, 300)] == [
        100,
        None,
        250,
        None,
        None,
        300,
    ]
    assert ticks.last == 300


def test_while_waiting_the_clock_ticks_once_a_period_from_the_replay_time_reached():
    ticks = ClockSchedule(period=0.5, wall0=10.0)
    assert ticks.waiting(9.9, 1_000) is None  # before the first tick is due
    assert ticks.waiting(10.0, 1_000) == 1_000
    assert ticks.waiting(10.4, 2_000) is None  # within the period
    assert ticks.waiting(10.5, 2_000) == 2_000
    assert ticks.next_wall == 11.0
    assert ticks.before(1_500) is None  # a message behind the clock does not set it back
    assert ticks.waiting(11.0, 2_000) is None  # nothing new reached: not published again
    assert ticks.before(2_001) == 2_001


@pytest.mark.parametrize('period', [0.0, -1.0, math.nan])
def test_a_clock_schedule_needs_a_positive_period(period):
    with pytest.raises(ValueError, match='clock period'):
        ClockSchedule(period, 0.0)


def test_a_replay_as_fast_as_possible_is_due_at_once_and_stays_where_it_started():
    pacing = Pacing(rate=0.0, wall0=3.0, log0=7)
    assert all(pacing.due(t) == -math.inf for t in (0, 7, 10**18))
    assert pacing.position(1e9) == 7
    assert pacing.at_rate(0.0, wall=9.0, last_log=42) == Pacing(0.0, 9.0, 42)


def test_slowing_down_never_sends_the_replay_back_before_what_was_published():
    pacing = Pacing(rate=1.0, wall0=0.0, log0=0)
    slower = pacing.at_rate(0.5, wall=0.25, last_log=400_000_000)  # published ahead: 0.4 s
    assert slower.log0 == 400_000_000 and slower.due(400_000_000) == 0.25
    assert slower.due(600_000_000) == pytest.approx(0.65, abs=1e-12)
