"""Operating-system scheduling for the real-time step path (Linux): priority and timer slack.

A real-time step is three hops across processes within 5 ms, so what decides whether it keeps
its deadline beside other work is how soon each process runs once its message (or, for the
simulator, its timer) is due. Measured beside a one-core CPU hog on a 2-core machine
(docs/benchmarks.md): with normal scheduling about 1-2 % of the commands missed their
deadline and the step period's p99 was 6.5-9 ms; with SCHED_FIFO the misses were below 0.4 %
and the p99 period 5.2-5.3 ms, even with other jobs loading the machine.

* ``FORMATION_RT_PRIORITY`` (environment, like ``FORMATION_EXECUTOR``): 1-98 runs every thread
  of the simulator and of each controller with SCHED_FIFO at that priority in real time
  (:func:`use_fifo`; never in lockstep as fast as possible, where the nodes never rest and
  would starve the machine: Linux leaves normal tasks only 5 % of each core when real-time
  ones want it all). Unset or 0: normal scheduling (the default). It needs root, CAP_SYS_NICE
  or an RLIMIT_RTPRIO; without, the node says why once and runs on normally.
* :func:`tighten_timer_slack`: the simulator's timed waits end within 1 ns of their timeout
  instead of Linux's default slack of 50 us (real-time threads have no slack anyway).
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Mapping

from formation_ctrl.core.errors import FormationError

__all__ = ['RT_PRIORITY_ENV', 'rt_priority', 'tighten_timer_slack', 'use_fifo']

RT_PRIORITY_ENV = 'FORMATION_RT_PRIORITY'
#: The highest priority offered (99 is left to the kernel's own watchdogs).
MAX_PRIORITY = 98
#: prctl(2) option that sets the calling thread's timer slack [ns].
_PR_SET_TIMERSLACK = 29


def rt_priority(environ: Mapping[str, str]) -> int:
    """The SCHED_FIFO priority ``FORMATION_RT_PRIORITY`` asks for (0: none).

    Raises FormationError naming the variable if it is not an integer in 0..98.
    """
    text = environ.get(RT_PRIORITY_ENV, '').strip()
    if not text:
        return 0
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= MAX_PRIORITY:
        raise FormationError(
            f'{RT_PRIORITY_ENV}={text!r}: not an integer in 0..{MAX_PRIORITY} '
            '(0 or unset: normal scheduling)'
        )
    return value


def use_fifo(priority: int) -> str:
    """Run every thread of this process (those of rclpy and Fast DDS included) with SCHED_FIFO
    at ``priority``; '' once done, else why not (nothing changed then)."""
    if priority <= 0:
        return ''
    if not sys.platform.startswith('linux') or not hasattr(os, 'sched_setscheduler'):
        return 'SCHED_FIFO is available on Linux only'
    try:
        threads = sorted(int(t) for t in os.listdir('/proc/self/task'))
    except OSError as err:
        return f'cannot list the threads of this process ({err.strerror})'
    param = os.sched_param(priority)
    done: list[int] = []
    try:
        for tid in threads:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            except ProcessLookupError:  # the thread ended meanwhile
                continue
            done.append(tid)
    except PermissionError:
        for tid in done:
            try:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass
        return (
            f'SCHED_FIFO {priority} is not permitted (it needs root, CAP_SYS_NICE or an '
            'RLIMIT_RTPRIO): normal scheduling'
        )
    return ''


def tighten_timer_slack() -> bool:
    """Let this thread's timed waits end within 1 ns of their timeout instead of Linux's default
    slack of 50 us; False where that is not possible."""
    if not sys.platform.startswith('linux'):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return bool(libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0)
    except (OSError, AttributeError):
        return False
