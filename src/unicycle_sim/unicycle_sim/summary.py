"""The simulator's machine-readable end-of-run summary (JSON, written atomically).

Written at the end of every run, complete, failed or interrupted, to the path of the node's
``summary`` parameter; launchers and benchmarks read it instead of parsing log lines. The
keys (format 3) are the fields of :class:`RunSummary`, with ``format`` first; ``period_ms``,
``tick_lateness_ms`` and ``step_delay_ms`` are null in lockstep (no schedule), ``proximity``
null when no pair was ever measured. Every duration is ``{"mean", "p50", "p99", "max"}`` [ms
of wall time] (:class:`~unicycle_sim.pacing.PeriodStats`) or null when nothing was measured.

Format 2 added ``deadline_miss_rate``, ``tick_lateness_ms``, ``step_delay_ms`` and
``hop_latency_ms`` to format 1's keys, which keep their meaning. Format 3 added
``saturation`` (:class:`SaturationSummary`: the steps in which the simulator saturated a
robot's command into its limits), ``stray_messages`` (StepCommands of another run id,
ignored) and ``malformed_messages`` (messages on a step_cmd topic that were no StepCommand,
ignored).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from formation_ctrl.core.limits import SaturationCounter
from unicycle_sim.collisions import ProximityMonitor
from unicycle_sim.pacing import HopStats, PeriodStats

__all__ = ['FORMAT', 'ProximitySummary', 'RunSummary', 'SaturationSummary', 'write_summary']

#: Version of the summary's layout; a change of keys or meanings increments it.
FORMAT = 3


@dataclass(frozen=True)
class SaturationSummary:
    """Of ``steps`` taken, the steps in which the simulator's limits changed each robot's
    command (``robots``: (robot id, steps) in robot order): commands that arrived outside the
    robot's limits (the controllers saturate first, so in a stack with the scenario's limits
    these stay 0)."""

    steps: int
    robots: tuple[tuple[int, int], ...]

    @classmethod
    def of(cls, counter: SaturationCounter) -> SaturationSummary:
        return cls(
            int(counter.steps),
            tuple(
                (int(i), int(n)) for i, n in zip(counter.robot_ids, counter.counts, strict=True)
            ),
        )

    def share(self, steps: int) -> float:
        """Saturated steps / steps (0 before the first step)."""
        return steps / self.steps if self.steps else 0.0

    def to_dict(self) -> dict[str, Any]:
        """``{'steps': K, 'robots': {'1': n_1, ...}, 'share': {'1': n_1 / K, ...}}`` (the
        keys of :meth:`SaturationCounter.to_dict` and the shares)."""
        return {
            'steps': self.steps,
            'robots': {str(i): n for i, n in self.robots},
            'share': {str(i): self.share(n) for i, n in self.robots},
        }


@dataclass(frozen=True)
class ProximitySummary:
    """The closest approach of the run [m, s] and the steps each pair spent in contact
    (pairs that were never in contact are left out of ``contacts``)."""

    closest_pair: tuple[int, int]
    min_distance: float
    min_time: float
    contacts: tuple[tuple[tuple[int, int], int], ...]

    @classmethod
    def of(cls, monitor: ProximityMonitor) -> ProximitySummary | None:
        closest = monitor.closest()
        if closest is None or not math.isfinite(closest.min_distance):
            return None
        return cls(
            closest.pair,
            closest.min_distance,
            closest.min_time,
            tuple(
                (c.pair, c.steps_in_contact)
                for c in monitor.contacts.values()
                if c.steps_in_contact
            ),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            'closest_pair': list(self.closest_pair),
            'min_distance': float(self.min_distance),
            'min_time': float(self.min_time),
            'contacts': {f'{i}-{j}': int(steps) for (i, j), steps in self.contacts},
        }


@dataclass(frozen=True)
class RunSummary:
    """One run of the simulator.

    ``mode`` 'lockstep' or 'real_time'; ``reason`` '' or why the run did not complete (the
    failure message, or the signal that interrupted it); ``steps`` taken, reaching
    ``sim_time`` [s] in ``wall_time`` [s] since t = 0 (0 if the run never started);
    ``real_time_factor`` the achieved sim s per wall s; ``robot_steps`` = steps x robots, of
    which ``deadline_misses`` held a command one step longer (real time; their share is
    ``deadline_miss_rate``); ``stopped_robots`` the robots stopped by cmd_timeout at some
    time. Real time: ``period_ms`` the gaps between due steps (ticks), ``tick_lateness_ms``
    how late after its due time each step was ticked, ``step_delay_ms`` how long after it
    each step was taken (with any wait for late commands). ``hops`` the latency of each hop
    of a step (:class:`~unicycle_sim.pacing.HopStats`; the split into hops in real time
    only, when the controllers share the simulator's clock). ``saturation`` the steps in which
    the simulator's robot limits acted, per robot; ``stray_messages`` the StepCommands of
    another run id it ignored, ``malformed_messages`` the messages that were no StepCommand.
    """

    scenario: str
    mode: str
    exit_code: int
    reason: str
    robots: tuple[int, ...]
    steps: int
    sim_time: float
    wall_time: float
    steps_per_second: float
    real_time_factor: float
    deadline_misses: int
    robot_steps: int
    period_ms: PeriodStats | None
    stopped_robots: tuple[int, ...]
    proximity: ProximitySummary | None
    deadline_miss_rate: float = 0.0
    tick_lateness_ms: PeriodStats | None = None
    step_delay_ms: PeriodStats | None = None
    hops: HopStats | None = None
    saturation: SaturationSummary | None = None
    stray_messages: int = 0
    malformed_messages: int = 0

    @classmethod
    def of(
        cls,
        *,
        scenario: str,
        lockstep: bool,
        exit_code: int,
        reason: str,
        robots: Sequence[int],
        steps: int,
        sim_time: float,
        wall_time: float,
        deadline_misses: int = 0,
        period_ms: PeriodStats | None = None,
        stopped_robots: Sequence[int] = (),
        proximity: ProximitySummary | None = None,
        tick_lateness_ms: PeriodStats | None = None,
        step_delay_ms: PeriodStats | None = None,
        hops: HopStats | None = None,
        saturation: SaturationCounter | None = None,
        stray_messages: int = 0,
        malformed_messages: int = 0,
    ) -> RunSummary:
        """A summary with the derived rates (steps/s and sim s per wall s, as the log reports
        them: over ``max(wall_time, 1 ns)``)."""
        wall = max(wall_time, 1e-9)
        return cls(
            scenario=scenario,
            mode='lockstep' if lockstep else 'real_time',
            exit_code=int(exit_code),
            reason=reason,
            robots=tuple(int(i) for i in robots),
            steps=int(steps),
            sim_time=float(sim_time),
            wall_time=float(wall_time),
            steps_per_second=steps / wall,
            real_time_factor=sim_time / wall,
            deadline_misses=int(deadline_misses),
            robot_steps=int(steps) * len(robots),
            period_ms=period_ms,
            stopped_robots=tuple(sorted(int(i) for i in stopped_robots)),
            proximity=proximity,
            deadline_miss_rate=deadline_misses / max(int(steps) * len(robots), 1),
            tick_lateness_ms=tick_lateness_ms,
            step_delay_ms=step_delay_ms,
            hops=hops,
            saturation=None if saturation is None else SaturationSummary.of(saturation),
            stray_messages=int(stray_messages),
            malformed_messages=int(malformed_messages),
        )

    def to_dict(self) -> dict[str, Any]:
        def spread(stats: PeriodStats | None) -> dict[str, float] | None:
            return None if stats is None else stats.to_dict()

        return {
            'format': FORMAT,
            'scenario': self.scenario,
            'mode': self.mode,
            'exit_code': self.exit_code,
            'reason': self.reason,
            'robots': list(self.robots),
            'steps': self.steps,
            'sim_time': self.sim_time,
            'wall_time': self.wall_time,
            'steps_per_second': self.steps_per_second,
            'real_time_factor': self.real_time_factor,
            'deadline_misses': self.deadline_misses,
            'robot_steps': self.robot_steps,
            'period_ms': spread(self.period_ms),
            'stopped_robots': list(self.stopped_robots),
            'proximity': None if self.proximity is None else self.proximity.to_dict(),
            'deadline_miss_rate': self.deadline_miss_rate,
            'tick_lateness_ms': spread(self.tick_lateness_ms),
            'step_delay_ms': spread(self.step_delay_ms),
            'hop_latency_ms': None if self.hops is None else self.hops.to_dict(),
            'saturation': None if self.saturation is None else self.saturation.to_dict(),
            'stray_messages': self.stray_messages,
            'malformed_messages': self.malformed_messages,
        }

    def log_lines(self, contact_distance: float) -> list[str]:
        """The run's closing log lines: timing, proximity (``contact_distance`` [m] is the
        limit it used) and, in real time, the step period and the deadline misses."""
        lines = [
            f'run complete: t = {self.sim_time:.3f} s, {self.steps} steps in '
            f'{self.wall_time:.2f} s wall ({self.steps_per_second:.0f} steps/s, real-time '
            f'factor {self.real_time_factor:.2f})'
        ]
        near = self.proximity
        if near is not None:
            touching = ', '.join(f'{i}-{j}: {n} steps in contact' for (i, j), n in near.contacts)
            lines.append(
                f'proximity: closest approach {near.min_distance:.3f} m (robots '
                f'{near.closest_pair[0]} and {near.closest_pair[1]} at t = {near.min_time:.3f} '
                f's); {touching or f"no pair closer than {contact_distance:g} m"}'
            )
        period = self.period_ms
        if period is not None:
            lines.append(
                f'real-time steps: period p50 {period.p50:.3f} ms, p99 {period.p99:.3f} ms, '
                f'max {period.max:.3f} ms (mean {period.mean:.3f}); deadline misses '
                f'{self.deadline_misses} of {self.robot_steps} robot steps '
                f'({100 * self.deadline_miss_rate:.2f} %: a command that had not arrived by '
                'the deadline was held one step longer)'
            )
        late, delay = self.tick_lateness_ms, self.step_delay_ms
        if late is not None and delay is not None:
            lines.append(
                f'schedule: steps ticked p50 {late.p50:.3f} ms, p99 {late.p99:.3f} ms, max '
                f'{late.max:.3f} ms after their due time, taken p50 {delay.p50:.3f} ms, p99 '
                f'{delay.p99:.3f} ms, max {delay.max:.3f} ms after it'
            )
        cut = self.saturation
        if cut is not None and any(n for _, n in cut.robots):
            robots = ', '.join(
                f'robot {i} in {n} ({100 * cut.share(n):.1f} %)' for i, n in cut.robots if n
            )
            lines.append(
                f"robot limits: the simulator saturated commands outside the robots' limits: "
                f'{robots} of {cut.steps} steps'
            )
        if self.stray_messages:
            lines.append(
                f'ignored {self.stray_messages} StepCommands of another run id (another stack '
                'on this ROS domain?)'
            )
        if self.malformed_messages:
            lines.append(
                f'ignored {self.malformed_messages} messages on step_cmd that were no StepCommand'
            )
        hops = self.hops
        if hops is not None and hops.round_trip is not None:
            parts = [
                f'{label} {stats.p50:.3f}/{stats.p99:.3f}'
                for label, stats in (
                    ('odometry -> error', hops.odom_to_error),
                    ('error -> command', hops.error_to_command),
                    ('command -> simulator', hops.command_to_sim),
                    ('round trip', hops.round_trip),
                )
                if stats is not None
            ]
            lines.append(
                f'hop latency p50/p99 [ms]: {", ".join(parts)} ({hops.commands} commands, '
                f"{hops.split} with the controllers' stamps)"
            )
        return lines

    def to_json(self) -> str:
        """The summary as JSON text (strict: a non-finite number is an error, never NaN)."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + '\n'


def write_summary(path: str | os.PathLike[str], summary: RunSummary) -> Path:
    """Write ``summary`` to ``path`` atomically: a reader sees the old file or the whole new one.

    The JSON goes to a temporary file beside ``path``, then replaces it; returns the path.
    Raises OSError if the directory cannot be written (the temporary file is removed).
    """
    target = Path(path)
    tmp = target.with_name(f'.{target.name}.{os.getpid()}.tmp')
    try:
        with open(tmp, 'w', encoding='utf-8') as f:
            f.write(summary.to_json())
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    return target
