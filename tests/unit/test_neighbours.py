"""The neighbour buffer and policy of a controller: waiting, newest errors, stale neighbours."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_ctrl.core.controller_core import LinkImpairment
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.neighbours import (
    Arrival,
    NeighbourBuffer,
    NeighbourPolicy,
    Selection,
    Trigger,
)

DT = 0.005  # [s] one control step


def t_of(k: int) -> float:
    return k * DT


def error(j: int, k: int) -> np.ndarray:
    """A distinct error of neighbour j at step k [m]."""
    return np.array((j + 0.001 * k, -j - 0.001 * k))


def buffer(
    *,
    lockstep: bool = False,
    wait: bool = False,
    stale_after: float = 0.25,
    links: LinkImpairment | None = None,
    neighbours: tuple[int, ...] = (1, 3),
    buffer_steps: int = 64,
) -> NeighbourBuffer:
    return NeighbourBuffer(
        2,
        neighbours,
        links if links is not None else LinkImpairment(),
        NeighbourPolicy(lockstep, wait, stale_after),
        buffer_steps,
    )


def hear(buf: NeighbourBuffer, j: int, k: int) -> Arrival:
    return buf.receive(j, k, t_of(k), error(j, k))


def used(selection: Selection) -> dict[int, tuple[float, float]] | None:
    if selection.errors is None:
        return None
    return {j: (float(e[0]), float(e[1])) for j, e in selection.errors.items()}


def as_used(*pairs: tuple[int, int]) -> dict[int, tuple[float, float]]:
    """``{j: error(j, k)}`` for ``(j, k)`` pairs, in the form :func:`used` returns."""
    return {j: (float(error(j, k)[0]), float(error(j, k)[1])) for j, k in pairs}


@pytest.mark.parametrize('trigger', list(Trigger))
def test_lockstep_waits_for_every_neighbour_of_the_same_step_whatever_the_trigger(trigger):
    buf = buffer(lockstep=True)
    hear(buf, 1, 7)
    hear(buf, 3, 6)
    assert buf.select(7, t_of(7), trigger) == Selection(None, ())
    hear(buf, 3, 7)
    assert used(buf.select(7, t_of(7), trigger)) == as_used((1, 7), (3, 7))


def test_lockstep_never_drops_a_silent_neighbour_however_long_it_is_silent():
    buf = buffer(lockstep=True)
    hear(buf, 1, 0)
    hear(buf, 3, 0)
    assert used(buf.select(0, 0.0, Trigger.OWN_SAMPLE)) == as_used((1, 0), (3, 0))
    hear(buf, 1, 1000)
    assert buf.select(1000, t_of(1000), Trigger.NEXT_SAMPLE) == Selection(None, ())
    assert buf.stale == frozenset()


def test_messages_of_robots_that_are_not_neighbours_are_ignored():
    buf = buffer(lockstep=True)
    assert hear(buf, 4, 0) is Arrival.IGNORED
    assert hear(buf, 1, 0) is Arrival.STORED
    hear(buf, 3, 0)
    assert set(buf.select(0, 0.0, Trigger.OWN_SAMPLE).errors or {}) == {1, 3}


def test_real_time_computes_at_once_with_the_newest_error_of_a_slower_neighbour():
    buf = buffer()
    hear(buf, 1, 10)
    hear(buf, 3, 8)
    hear(buf, 3, 9)
    assert used(buf.select(10, t_of(10), Trigger.OWN_SAMPLE)) == as_used((1, 10), (3, 9))


def test_real_time_prefers_the_error_of_the_same_step_over_a_newer_one():
    buf = buffer()
    hear(buf, 1, 10)
    hear(buf, 1, 11)
    hear(buf, 3, 10)
    assert used(buf.select(10, t_of(10), Trigger.OWN_SAMPLE)) == as_used((1, 10), (3, 10))


def test_real_time_leaves_out_a_neighbour_not_yet_heard_during_the_grace_period():
    buf = buffer()
    hear(buf, 1, 0)
    selection = buf.select(0, 0.0, Trigger.OWN_SAMPLE)
    assert used(selection) == as_used((1, 0)) and selection.dropped == ()
    assert buf.stale == frozenset()


def test_waiting_for_neighbours_waits_until_the_step_is_in_or_the_next_sample_arrives():
    buf = buffer(wait=True)
    hear(buf, 1, 20)
    hear(buf, 3, 19)
    assert buf.select(20, t_of(20), Trigger.OWN_SAMPLE).errors is None
    hear(buf, 3, 18)  # an older one (reordered): still not step 20
    assert buf.select(20, t_of(20), Trigger.NEIGHBOUR).errors is None
    assert used(buf.select(20, t_of(20), Trigger.NEXT_SAMPLE)) == as_used((1, 20), (3, 18))
    hear(buf, 1, 21)
    hear(buf, 3, 21)
    assert used(buf.select(21, t_of(21), Trigger.NEIGHBOUR)) == as_used((1, 21), (3, 21))


def test_a_neighbour_arrival_never_forces_a_command_in_the_default_real_time_mode():
    buf = buffer()
    hear(buf, 1, 5)
    hear(buf, 3, 4)
    assert buf.select(5, t_of(5), Trigger.NEIGHBOUR).errors is None


def test_a_neighbour_is_used_up_to_stale_after_and_dropped_beyond_it_reported_once():
    buf = buffer(stale_after=0.25)
    for k in range(0, 11):
        hear(buf, 1, k)
    hear(buf, 3, 0)
    # 50 steps = 0.25 s after its last error: still used (the bound is inclusive).
    hear(buf, 1, 50)
    assert used(buf.select(50, t_of(50), Trigger.OWN_SAMPLE)) == as_used((1, 50), (3, 0))
    hear(buf, 1, 51)
    first = buf.select(51, t_of(51), Trigger.OWN_SAMPLE)
    assert used(first) == as_used((1, 51)) and first.dropped == (3,)
    hear(buf, 1, 52)
    again = buf.select(52, t_of(52), Trigger.OWN_SAMPLE)
    assert used(again) == as_used((1, 52)) and again.dropped == ()
    assert buf.stale == frozenset({3})


def test_a_stale_neighbour_that_speaks_again_is_back_and_is_never_reported_twice():
    buf = buffer(stale_after=0.01)
    hear(buf, 1, 0)
    hear(buf, 3, 0)
    buf.select(0, 0.0, Trigger.OWN_SAMPLE)
    hear(buf, 1, 10)
    assert buf.select(10, t_of(10), Trigger.OWN_SAMPLE).dropped == (3,)
    assert hear(buf, 3, 11) is Arrival.BACK
    assert hear(buf, 3, 12) is Arrival.STORED
    assert buf.stale == frozenset()
    hear(buf, 1, 30)
    selection = buf.select(30, t_of(30), Trigger.OWN_SAMPLE)
    assert used(selection) == as_used((1, 30)) and selection.dropped == ()
    assert buf.stale == frozenset({3})


def test_the_grace_period_of_a_neighbour_never_heard_starts_at_the_first_sample():
    buf = buffer(stale_after=0.25)
    hear(buf, 1, 1000)
    assert buf.select(1000, t_of(1000), Trigger.OWN_SAMPLE).dropped == ()
    hear(buf, 1, 1050)
    assert buf.select(1050, t_of(1050), Trigger.OWN_SAMPLE).dropped == ()
    hear(buf, 1, 1051)
    assert buf.select(1051, t_of(1051), Trigger.OWN_SAMPLE).dropped == (3,)


def test_a_stale_neighbour_is_marked_even_when_another_one_makes_the_sample_wait():
    buf = buffer(wait=True, stale_after=0.01, neighbours=(3, 1))
    hear(buf, 3, 0)
    hear(buf, 1, 0)
    buf.select(0, 0.0, Trigger.OWN_SAMPLE)
    hear(buf, 1, 9)
    selection = buf.select(10, t_of(10), Trigger.OWN_SAMPLE)
    assert selection == Selection(None, (3,))
    assert buf.stale == frozenset({3})


def test_a_new_stale_after_takes_effect_at_the_next_selection():
    buf = buffer(stale_after=0.25)
    hear(buf, 1, 0)
    hear(buf, 3, 0)
    buf.select(0, 0.0, Trigger.OWN_SAMPLE)
    hear(buf, 1, 20)
    assert used(buf.select(20, t_of(20), Trigger.OWN_SAMPLE)) == as_used((1, 20), (3, 0))
    buf.policy = NeighbourPolicy(lockstep=False, stale_after=0.05)
    hear(buf, 1, 21)
    assert buf.select(21, t_of(21), Trigger.OWN_SAMPLE).dropped == (3,)


def test_a_link_delay_uses_older_steps_and_nothing_before_the_first_delivered_one():
    buf = buffer(lockstep=True, links=LinkImpairment(delay_steps=3))
    for k in range(6):
        hear(buf, 1, k)
        hear(buf, 3, k)
    assert used(buf.select(2, t_of(2), Trigger.OWN_SAMPLE)) == {}
    assert used(buf.select(5, t_of(5), Trigger.OWN_SAMPLE)) == as_used((1, 2), (3, 2))


def test_a_lost_message_is_ignored_and_the_newest_delivered_one_is_used_instead():
    links = LinkImpairment(loss=0.5, seed=3)
    k = next(k for k in range(1, 100) if links.lost(1, 2, k) and not links.lost(1, 2, k - 1))
    buf = buffer(lockstep=True, links=links, neighbours=(1,))
    assert hear(buf, 1, k - 1) is Arrival.STORED
    assert hear(buf, 1, k) is Arrival.IGNORED
    assert used(buf.select(k, t_of(k), Trigger.OWN_SAMPLE)) == as_used((1, k - 1))


def test_only_the_newest_buffer_steps_are_kept():
    buf = buffer(lockstep=True, neighbours=(1,), buffer_steps=4)
    for k in range(10):
        hear(buf, 1, k)
    assert buf.select(5, t_of(5), Trigger.OWN_SAMPLE).errors is None
    assert used(buf.select(6, t_of(6), Trigger.OWN_SAMPLE)) == as_used((1, 6))


def test_a_received_error_is_copied():
    buf = buffer(lockstep=True, neighbours=(1,))
    e = np.array((1.0, 2.0))
    buf.receive(1, 0, 0.0, e)
    e[0] = 99.0
    assert used(buf.select(0, 0.0, Trigger.OWN_SAMPLE)) == {1: (1.0, 2.0)}


@pytest.mark.parametrize('stale_after', [0.0, -1.0, math.nan, math.inf])
def test_a_policy_without_a_positive_finite_stale_after_is_rejected(stale_after):
    with pytest.raises(FormationError, match='stale_after must be a positive number'):
        NeighbourPolicy(lockstep=False, stale_after=stale_after)
