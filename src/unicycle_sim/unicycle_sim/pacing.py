"""Real-time pacing and the latency of a step's hops, without ROS or clocks.

Times are integer nanoseconds of the simulator's steady clock (CLOCK_MONOTONIC, which every
process on one host shares).

* :class:`Schedule`: steps start on an absolute grid, ``start + (k - first) * step / r``
  (r the real-time factor), so timer jitter or a late step never shifts the later ones; a
  step that is late is due at once, and the run catches up as fast as commands come back.
* :class:`HopLog`: the latency of each hop of a step, from the simulator's publication of
  step k's odometry (P) to the controller's publication of its tracking error of step k (E,
  stamped in its StepCommand), to its command (C, ditto), to the simulator's reception of
  that command (R): ``odom_to_error`` E - P, ``error_to_command`` C - E, ``command_to_sim``
  R - C, and ``round_trip`` R - P. The round trip is the simulator's own clock only; the
  split needs the controller's stamps on the same clock: it is used only for commands whose
  stamps are in order (P <= E <= C <= R), which a controller on another host (another
  monotonic origin) or in lockstep (no stamps) does not give.
* :class:`PeriodStats`: mean, median, 99th percentile and maximum [ms] of any of these
  durations (numpy's percentiles: linear interpolation between the closest ranks).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ['HOPS', 'HopLog', 'HopStats', 'PeriodStats', 'Schedule']

#: The hops of a step, in order, and the whole round trip.
HOPS = ('odom_to_error', 'error_to_command', 'command_to_sim', 'round_trip')


@dataclass(frozen=True)
class PeriodStats:
    """The spread of wall durations [ms]: step periods, lateness, hop latencies."""

    mean: float
    p50: float
    p99: float
    max: float

    @classmethod
    def of_ns(cls, durations: Sequence[int] | NDArray[np.int64]) -> PeriodStats | None:
        """Statistics of ``durations`` [ns], in ms; None if there are none."""
        if len(durations) == 0:
            return None
        ms = np.asarray(durations, dtype=np.float64) * 1e-6
        p50, p99 = np.percentile(ms, (50, 99))
        return cls(float(ms.mean()), float(p50), float(p99), float(ms.max()))

    @classmethod
    def of_ticks(cls, ticks: Sequence[int]) -> PeriodStats | None:
        """Statistics of the gaps between wall times ``ticks`` [ns]; None for fewer than two."""
        if len(ticks) < 2:
            return None
        return cls.of_ns(np.diff(np.asarray(ticks, dtype=np.int64)).astype(np.int64))

    def to_dict(self) -> dict[str, float]:
        return {'mean': self.mean, 'p50': self.p50, 'p99': self.p99, 'max': self.max}


@dataclass(frozen=True)
class Schedule:
    """Step k is due at ``start_ns + (k - first_step) * step_ns / real_time_factor`` [wall ns].

    ``start_ns`` is the wall time at which step ``first_step`` was due (the start of the
    clock), ``step_ns`` the sim time of one step [ns], ``real_time_factor`` > 0 sim seconds
    per wall second.
    """

    start_ns: int
    first_step: int
    step_ns: int
    real_time_factor: float = 1.0

    def __post_init__(self) -> None:
        if not self.real_time_factor > 0.0 or self.step_ns <= 0:
            raise ValueError(
                f'a schedule needs step_ns > 0 and a real-time factor > 0, got {self.step_ns} '
                f'and {self.real_time_factor!r}'
            )

    def due(self, k: int) -> int:
        """The wall time [ns] at which step ``k`` is due (rounded to the nanosecond)."""
        return self.start_ns + round((k - self.first_step) * self.step_ns / self.real_time_factor)


@dataclass(frozen=True)
class HopStats:
    """The spread [ms] of each hop over the commands received (None where none counted).

    ``commands``: commands counted for the round trip; ``split``: those whose stamps gave the
    hops (the rest came without stamps or with stamps of another clock).
    """

    commands: int
    split: int
    odom_to_error: PeriodStats | None
    error_to_command: PeriodStats | None
    command_to_sim: PeriodStats | None
    round_trip: PeriodStats | None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {'commands': self.commands, 'split': self.split}
        for hop in HOPS:
            stats: PeriodStats | None = getattr(self, hop)
            out[hop] = None if stats is None else stats.to_dict()
        return out


class HopLog:
    """The publication time of every robot's odometry per step and the hops of every command.

    Robots are columns in the order of ``robot_ids``; steps count from 0, one odometry per
    robot per step, in order.
    """

    def __init__(self, robot_ids: Sequence[int], step_ns: int) -> None:
        self._column = {rid: col for col, rid in enumerate(robot_ids)}
        self.step_ns = int(step_ns)
        self._sent: list[list[int]] = [[] for _ in robot_ids]
        self.hops: dict[str, list[int]] = {hop: [] for hop in HOPS}
        self.commands = 0

    def published(self, col: int, k: int, now: int) -> None:
        """Robot column ``col``'s odometry of step ``k`` went out at ``now``."""
        sent = self._sent[col]
        if k == len(sent):
            sent.append(int(now))

    def command(
        self, robot_id: int, stamp_ns: int, error_sent_ns: int, sent_ns: int, now: int
    ) -> None:
        """A command received at ``now``, computed from the odometry stamped ``stamp_ns`` [ns of
        sim time], with the controller's stamps (0: none). Commands of unknown robots, of
        steps not published, or stamped off the step grid are not counted."""
        col = self._column.get(robot_id)
        k, off_grid = divmod(int(stamp_ns), self.step_ns)
        if col is None or off_grid or not 0 <= k < len(self._sent[col]):
            return
        published = self._sent[col][k]
        if now < published:
            return
        self.commands += 1
        hops = self.hops
        hops['round_trip'].append(now - published)
        if 0 < error_sent_ns and published <= error_sent_ns <= sent_ns <= now:
            hops['odom_to_error'].append(error_sent_ns - published)
            hops['error_to_command'].append(sent_ns - error_sent_ns)
            hops['command_to_sim'].append(now - sent_ns)

    def stats(self) -> HopStats:
        spread = {hop: PeriodStats.of_ns(values) for hop, values in self.hops.items()}
        return HopStats(self.commands, len(self.hops['odom_to_error']), **spread)
