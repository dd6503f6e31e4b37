"""SCHED_FIFO for the real-time step path and the timer slack (formation_ctrl.ros.scheduling)."""

from __future__ import annotations

import os
import sys

import pytest

from formation_ctrl.core.errors import FormationError
from formation_ctrl.ros import scheduling
from formation_ctrl.ros.scheduling import RT_PRIORITY_ENV, rt_priority, use_fifo

linux_only = pytest.mark.skipif(not sys.platform.startswith('linux'), reason='Linux only')


@pytest.mark.parametrize(
    ('environ', 'priority'),
    [
        ({}, 0),
        ({RT_PRIORITY_ENV: ''}, 0),
        ({RT_PRIORITY_ENV: ' 10 '}, 10),
        ({RT_PRIORITY_ENV: '98'}, 98),
    ],
)
def test_the_priority_comes_from_the_environment_and_defaults_to_none(environ, priority):
    assert rt_priority(environ) == priority


@pytest.mark.parametrize('text', ['99', '-1', 'high', '1.5'])
def test_a_priority_out_of_range_is_an_error_naming_the_variable(text):
    with pytest.raises(
        FormationError, match=rf"{RT_PRIORITY_ENV}='{text}': not an integer in 0..98"
    ):
        rt_priority({RT_PRIORITY_ENV: text})


class Scheduler:
    """Stands in for os.sched_setscheduler: records calls; refuses from the ``refuse``-th on."""

    def __init__(self, refuse: int | None = None, gone: frozenset[int] = frozenset()) -> None:
        self.calls: list[tuple[int, int, int]] = []
        self.refuse = refuse
        self.gone = gone

    def __call__(self, tid: int, policy: int, param: os.sched_param) -> None:
        if tid in self.gone:
            raise ProcessLookupError(tid)
        if self.refuse is not None and len(self.calls) >= self.refuse and policy == os.SCHED_FIFO:
            raise PermissionError('EPERM')
        self.calls.append((tid, policy, param.sched_priority))


@linux_only
def test_every_thread_of_the_process_gets_sched_fifo(monkeypatch):
    scheduler = Scheduler(gone=frozenset({12}))
    monkeypatch.setattr(os, 'sched_setscheduler', scheduler)
    monkeypatch.setattr(
        os, 'listdir', lambda path: ['11', '12', '10'] if path == '/proc/self/task' else []
    )
    assert use_fifo(10) == ''
    assert scheduler.calls == [(10, os.SCHED_FIFO, 10), (11, os.SCHED_FIFO, 10)]


@linux_only
def test_without_permission_nothing_changes_and_the_reason_is_given(monkeypatch):
    scheduler = Scheduler(refuse=1)
    monkeypatch.setattr(os, 'sched_setscheduler', scheduler)
    monkeypatch.setattr(os, 'listdir', lambda path: ['10', '11'])
    assert 'not permitted (it needs root, CAP_SYS_NICE' in use_fifo(10)
    # Thread 10 had been switched: it is back to normal scheduling.
    assert scheduler.calls == [(10, os.SCHED_FIFO, 10), (10, os.SCHED_OTHER, 0)]


def test_priority_zero_changes_nothing(monkeypatch):
    scheduler = Scheduler()
    monkeypatch.setattr(os, 'sched_setscheduler', scheduler)
    assert use_fifo(0) == '' and scheduler.calls == []


@linux_only
def test_the_timer_slack_of_this_thread_becomes_one_nanosecond():
    import ctypes
    import threading

    libc = ctypes.CDLL(None)
    slack: list[int] = []

    def probe() -> None:  # in a thread of its own: the test runner's keeps its slack
        assert scheduling.tighten_timer_slack()
        slack.append(libc.prctl(30, 0, 0, 0, 0))  # PR_GET_TIMERSLACK

    thread = threading.Thread(target=probe)
    thread.start()
    thread.join()
    assert slack == [1]
