"""The timing policies of the recorder and the replayer, pure (no rclpy, no clocks read here).

* :class:`LogTimes`: the log time the recorder files a message under (docs/recording.md).
* :func:`drained`: when a recorder asked to stop may close its bag.
* :class:`Pacing`: when the replayer publishes a message of a given log time, and which replay
  time it has reached; re-anchored when the rate changes during a replay.
* :class:`ClockSchedule`: which /clock values the replayer publishes (before a message of a
  later log time, and every clock period of wall time while it waits), never one twice or
  backwards.

Log times are integers [ns]; wall times are floats [s of a monotonic clock].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from formation_ctrl.recording.types import stamp_ns

__all__ = ['LOG_TIME_POLICIES', 'ClockSchedule', 'LogTimes', 'Pacing', 'drained']

#: ``stamp``: the message's own time (header stamp, clock value); ``receive``: reception time.
LOG_TIME_POLICIES = ('stamp', 'receive')


class LogTimes:
    """The recorder's log-time policy, with the state it keeps (the latest clock and stamp).

    With ``policy='stamp'``: a stamped message (first field a Header or a Time) is filed under
    that stamp (for ``/clock``: the clock value); a message without one under the latest
    /clock value, else the latest stamp of any topic, else its reception time. With
    ``policy='receive'``: the reception time. Negative times are filed at 0.
    """

    def __init__(self, policy: str) -> None:
        if policy not in LOG_TIME_POLICIES:
            raise ValueError(f'log time policy {policy!r} is not one of {LOG_TIME_POLICIES}')
        self.by_stamp = policy == 'stamp'
        self.last_clock: int | None = None
        self.last_stamp: int | None = None

    def of(self, data: bytes, stamped: bool, is_clock: bool, receive_ns: Callable[[], int]) -> int:
        """The log time [ns] of one serialized message; ``receive_ns()`` is called only if
        the reception time is needed."""
        if not self.by_stamp:
            return max(receive_ns(), 0)
        if stamped:
            t = stamp_ns(data)
            if is_clock:
                self.last_clock = t
            else:
                self.last_stamp = t
        elif self.last_clock is not None:
            t = self.last_clock
        elif self.last_stamp is not None:
            t = self.last_stamp
        else:
            t = receive_ns()
        return max(t, 0)


def drained(
    now: float, stop_requested_at: float, last_message_at: float, quiet: float, timeout: float
) -> bool:
    """True once no message has arrived for ``quiet`` seconds, or ``timeout`` seconds after
    the stop request, whichever comes first [s]."""
    return now - last_message_at >= quiet or now - stop_requested_at >= timeout


@dataclass(frozen=True)
class Pacing:
    """Log time ``log0`` [ns] is due at wall time ``wall0`` [s]; later log times follow at
    ``rate`` times real time (``rate == 0``: everything is due at once)."""

    rate: float
    wall0: float
    log0: int

    def due(self, log_ns: int) -> float:
        """The wall time [s] at which a message of log time ``log_ns`` is published."""
        if self.rate <= 0:
            return float('-inf')
        return self.wall0 + (log_ns - self.log0) * 1e-9 / self.rate

    def position(self, wall: float) -> int:
        """The replay time [ns] reached at wall time ``wall`` (``log0`` if ``rate == 0``)."""
        if self.rate <= 0:
            return self.log0
        return self.log0 + int((wall - self.wall0) * self.rate * 1e9)

    def at_rate(self, rate: float, wall: float, last_log: int) -> Pacing:
        """The pacing after a change to ``rate`` at wall time ``wall``: the replay goes on from
        the time it has reached (from ``last_log``, the last published log time, if it was
        publishing as fast as possible), so nothing jumps or repeats."""
        reached = self.position(wall) if self.rate > 0 else last_log
        return Pacing(rate, wall, max(reached, last_log))


class ClockSchedule:
    """The /clock values of a replay pass: strictly increasing log times [ns].

    :meth:`before` is asked before each message is published, :meth:`waiting` while the
    replay waits for the next message; each returns the value to publish now, or None.
    ``period``: wall time between two clock values while waiting [s].
    """

    def __init__(self, period: float, wall0: float) -> None:
        if not period > 0:
            raise ValueError(f'clock period {period!r} is not a positive number of seconds')
        self.period = period
        self.last: int | None = None
        self.next_wall = wall0

    def _take(self, log_ns: int) -> int | None:
        if self.last is not None and log_ns <= self.last:
            return None
        self.last = log_ns
        return log_ns

    def before(self, log_ns: int) -> int | None:
        """The clock value to publish before a message of log time ``log_ns``: that log time,
        unless the clock is there already."""
        return self._take(log_ns)

    def waiting(self, wall: float, reached: int) -> int | None:
        """The clock value to publish at wall time ``wall`` [s] while waiting, the replay
        having reached log time ``reached`` [ns]: once a period, and only forwards."""
        if wall < self.next_wall:
            return None
        self.next_wall = wall + self.period
        return self._take(reached)
