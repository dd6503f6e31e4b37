"""When the simulator takes a step, and under which commands, without ROS or clocks.

Sim time advances in fixed steps of ``step_ns`` (:class:`StepTiming`). Two policies decide when
the step after step k is taken; the node feeds them the commands it receives and the wall
time [ns, a steady clock it reads] of every event, and integrates the :class:`Step` they hand
back (``fleet.step(step.commands, step_ns * 1e-9)``):

* :class:`LockstepBarrier`: step k+1 is taken once every robot's command for step k is in
  (and, with ``real_time_factor`` r > 0, not before wall time ``start + t_{k+1} / r``);
* :class:`RealTimeStepper`: steps are due at the wall-clock pace, on an absolute
  :class:`~unicycle_sim.pacing.Schedule` that starts once every robot has sent a first
  command; a due step waits at most ``deadline_ns`` for commands still missing, then goes on
  holding the previous ones (a deadline miss); a robot silent for longer than
  ``cmd_timeout_ns`` is stopped until it commands again. The node arms one timer for
  :meth:`RealTimeStepper.next_wake` and calls :meth:`RealTimeStepper.wake` when it fires (no
  polling).

Commands are ``(2, N)`` ``(v, omega)`` [m/s, rad/s], columns in the order of ``robot_ids``.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.core.errors import ParameterError
from unicycle_sim.pacing import PeriodStats, Schedule

__all__ = [
    'CommandOutcome',
    'Intake',
    'LockstepBarrier',
    'Offer',
    'PeriodStats',
    'RealTimeStepper',
    'Step',
    'StepTiming',
    'every_steps',
]


@dataclass(frozen=True)
class StepTiming:
    """The simulator's step grid and real-time budget (integer nanoseconds).

    ``step_ns`` is one simulator step: the control period ``period_ns`` in lockstep,
    ``1/rate`` in real time; the run of ``duration`` [s] ends after ``final_step`` steps;
    /clock goes out every ``clock_every`` steps, /tf every ``tf_every`` steps (0: never).
    Real time: ``deadline_ns`` is how long [wall ns] a due step waits for missing commands,
    ``cmd_timeout_ns`` how long [wall ns] a robot may stay silent.
    """

    lockstep: bool
    duration: float
    period_ns: int
    step_ns: int
    final_step: int
    clock_every: int
    real_time_factor: float
    deadline_ns: int
    cmd_timeout_ns: int
    tf_every: int = 0

    @classmethod
    def of(
        cls,
        *,
        period_ns: int,
        control_rate: float,
        scenario_duration: float,
        lockstep: bool,
        rate: float,
        real_time_factor: float,
        duration: float,
        clock_period: float,
        deadline: float,
        cmd_timeout: float,
        tf_rate: float = 0.0,
    ) -> StepTiming:
        """The timing of a run from the scenario and the node's parameters [s, Hz].

        ``rate`` 0 means the control rate, ``duration`` 0 the scenario's. ``tf_rate`` [Hz of
        sim time] is how often /tf goes out, in both modes (0: never; at most every step).
        Raises :class:`ParameterError` naming the parameter whose value cannot be used.
        """
        rate = rate or control_rate
        duration = duration or scenario_duration
        for name, value, ok in (
            ('rate', rate, rate > 0.0 and math.isfinite(rate) and round(1e9 / rate) >= 1),
            (
                'real_time_factor',
                real_time_factor,
                real_time_factor >= 0.0
                and math.isfinite(real_time_factor)
                and (lockstep or real_time_factor > 0),
            ),
            ('duration', duration, duration > 0.0 and math.isfinite(duration)),
            ('clock_period', clock_period, clock_period >= 0.0 and math.isfinite(clock_period)),
            ('deadline', deadline, 0.0 <= deadline < 1.0),
            ('cmd_timeout', cmd_timeout, cmd_timeout >= 0.0 and math.isfinite(cmd_timeout)),
            ('tf_rate', tf_rate, tf_rate >= 0.0 and math.isfinite(tf_rate)),
        ):
            if not ok:
                raise ParameterError(f'parameter {name}: invalid value {value!r}')
        step_ns = period_ns if lockstep else round(1e9 / rate)
        return cls(
            lockstep=lockstep,
            duration=duration,
            period_ns=period_ns,
            step_ns=step_ns,
            final_step=math.ceil(round(duration * 1e9) / step_ns),
            clock_every=max(1, round(clock_period * 1e9 / step_ns)),
            real_time_factor=real_time_factor,
            deadline_ns=int(deadline * step_ns / max(real_time_factor, 1e-9)),
            # floor: an integer wait d exceeds the timeout x [ns] exactly when d > floor(x).
            cmd_timeout_ns=math.floor(cmd_timeout * 1e9),
            tf_every=every_steps(tf_rate, step_ns, 'tf_rate'),
        )


def every_steps(rate: float, step_ns: int, name: str) -> int:
    """Every how many steps of ``step_ns`` [ns] something ``rate`` times per second of sim time
    goes out: the nearest whole number, at least 1 (at most every step); 0 for ``rate`` 0.
    Raises :class:`ParameterError` naming ``name`` for a rate too small to count in steps."""
    if rate == 0:
        return 0
    steps = 1e9 / (rate * step_ns)
    if not steps < 2**53:
        raise ParameterError(f'parameter {name}: invalid value {rate!r} (too small)')
    return max(1, round(steps))


@dataclass(frozen=True)
class Step:
    """A step to take: hold ``commands (2, N)`` over it to reach step ``k``.

    ``stopped`` are the robots stopped (cmd_timeout) at this step, in ``robot_ids`` order.
    """

    k: int
    commands: NDArray[np.float64]
    stopped: tuple[int, ...] = ()


def _finite(v: float, omega: float) -> bool:
    return math.isfinite(v) and math.isfinite(omega)


# --- lockstep -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Offer:
    """What the barrier did with a command: ``step`` to take now, or a ``problem`` (bad input)."""

    accepted: bool
    step: Step | None = None
    problem: str = ''


class LockstepBarrier:
    """Step k+1 once every robot's command for step k is in (paced if ``real_time_factor`` > 0).

    ``k`` is the current step (the state of step k is out; commands for step k are awaited).
    """

    def __init__(
        self, robot_ids: Sequence[int], *, period_ns: int, real_time_factor: float
    ) -> None:
        self.ids = tuple(robot_ids)
        self.period_ns = int(period_ns)
        self.real_time_factor = float(real_time_factor)
        self.k = 0
        self.pending: dict[int, tuple[float, float]] = {}
        #: Wall time [ns] at which the complete step k+1 is due (paced runs), else None.
        self.pace_due: int | None = None
        self.wall_start = 0
        self.last_step_at = 0

    def start(self, now: int) -> None:
        """The run starts (t = 0) at wall time ``now`` [ns]."""
        self.wall_start = self.last_step_at = int(now)

    def offer(self, robot_id: int, step: int, v: float, omega: float, now: int) -> Offer:
        """A command of ``robot_id`` for control step ``step``, received at wall time ``now``.

        Only the current step's commands from known robots count; a non-finite one is a
        ``problem`` (the run cannot go on deterministically).
        """
        if step != self.k or robot_id not in self.ids:
            return Offer(False)
        if not _finite(v, omega):
            return Offer(
                False,
                problem=f'robot {robot_id} sent a non-finite command v={v!r}, omega={omega!r} '
                f'for step {step}',
            )
        self.pending[robot_id] = (v, omega)
        if len(self.pending) < len(self.ids):
            return Offer(True)
        if self.real_time_factor > 0.0:
            due = self.due_at()
            if due > now:
                self.pace_due = due
                return Offer(True)
        return Offer(True, self._take(now))

    def due_at(self) -> int:
        """Paced runs: the wall time [ns] at which step k+1 may be taken."""
        return int(self.wall_start + ((self.k + 1) * self.period_ns) / self.real_time_factor)

    def pace(self, now: int) -> Step | None:
        """Paced runs: the complete step once its wall time ``pace_due`` has come."""
        if self.pace_due is not None and now >= self.pace_due:
            return self._take(now)
        return None

    def missing(self) -> list[int]:
        """Robots whose command for step k has not arrived, in ``robot_ids`` order."""
        return [i for i in self.ids if i not in self.pending]

    def waited(self, now: int) -> int:
        """Wall time [ns] since the last step was taken (or the run started)."""
        return int(now) - self.last_step_at

    def _take(self, now: int) -> Step:
        commands = np.array([[self.pending[i][c] for i in self.ids] for c in range(2)], float)
        self.pending = {}
        self.pace_due = None
        self.k += 1
        self.last_step_at = int(now)
        return Step(self.k, commands)


# --- real time ----------------------------------------------------------------------------------


class Intake(enum.Enum):
    """What became of one real-time command."""

    #: Held, and fresh for the due step (computed for it or later, or a Twist).
    FRESH = 'fresh'
    #: Held as the newest known command, but computed for an earlier step: not fresh.
    LATE = 'late'
    #: Ignored: a newer command of that robot is held already.
    OVERTAKEN = 'overtaken'
    #: Ignored: v or omega is not finite.
    NON_FINITE = 'non-finite'
    #: Ignored: not a robot of this simulation.
    UNKNOWN = 'unknown'


@dataclass(frozen=True)
class CommandOutcome:
    """The stepper's answer to a command.

    ``start``: every robot has its first command, the node starts its tick (and deadline)
    timer; ``step``: a step waiting for its deadline is complete, take it now; ``resumed``:
    the robot had been stopped by cmd_timeout and moves again; ``report``: the first
    non-finite command of this robot (log it once).
    """

    intake: Intake
    start: bool = False
    step: Step | None = None
    resumed: bool = False
    report: bool = False


#: Real time: steps behind the schedule are ticked at up to this many times the pace.
CATCH_UP = 2.0


class RealTimeStepper:
    """Held and fresh commands, deadlines, cmd_timeout stops and deadline misses.

    ``k`` is the current step. A command is *fresh* for step k if it was computed for the
    control step due then, ``(k * step_ns) // period_ns``, or a later one; a Twist (``step``
    None) is fresh on arrival. Every command newer than the held one is held (zero-order
    hold); an older one is ignored. At a tick (step due) robots still owing a fresh command
    get up to ``deadline_ns`` from the tick; when the step is taken, each robot that commanded
    at some time and is not stopped either times out (no command for more than
    ``cmd_timeout_ns``: held (0, 0), stopped until it commands again) or, if its command is
    not fresh, counts a miss.

    Pacing: once every robot has commanded (``ticking``), step k is due at
    ``schedule.due(k)``, ``step_ns / real_time_factor`` of wall time apart from the first
    one's; :meth:`wake` ticks a due step (recording how late it woke in ``lateness``) or takes
    a waiting one at its deadline, :meth:`next_wake` says when to call it next. Steps that
    fell behind the schedule (a stall) catch up instead of drifting, at up to
    :data:`CATCH_UP` times the pace: a step is never ticked sooner than a wall step /
    CATCH_UP after the previous tick, which leaves every command at least that plus the
    deadline to come back. ``lags`` records for every step taken how long after its
    ``schedule`` time it was taken.
    """

    def __init__(
        self,
        robot_ids: Sequence[int],
        *,
        step_ns: int,
        period_ns: int,
        deadline_ns: int,
        cmd_timeout_ns: int,
        real_time_factor: float = 1.0,
    ) -> None:
        self.ids = tuple(robot_ids)
        self._column = {rid: col for col, rid in enumerate(self.ids)}
        self.step_ns = int(step_ns)
        self.real_time_factor = float(real_time_factor)
        #: The shortest wall time [ns] between two ticks (catching up).
        self.min_gap_ns = int(self.step_ns / self.real_time_factor / CATCH_UP)
        self.period_ns = int(period_ns)
        self.deadline_ns = int(deadline_ns)
        self.cmd_timeout_ns = int(cmd_timeout_ns)
        self.k = 0
        self.held = np.zeros((2, len(self.ids)))
        self.fresh: set[int] = set()
        self.held_step: dict[int, int] = {}
        self.last_command: dict[int, int] = {}
        self.stopped: set[int] = set()
        #: Every robot stopped by cmd_timeout at some time of the run.
        self.ever_stopped: set[int] = set()
        self.misses = 0
        #: Wall time [ns] until which the due step waits for missing commands, else None.
        self.deadline_at: int | None = None
        #: Wall times [ns] of every tick (a step became due).
        self.ticks: list[int] = []
        #: True once every robot had its first command (steps are due on ``schedule``).
        self.ticking = False
        self.schedule: Schedule | None = None
        #: How late [wall ns] each due step was ticked (wake-up latency and work before it).
        self.lateness: list[int] = []
        #: How long after its schedule time [wall ns] each step was taken (lateness, waiting
        #: for commands, and how far the run was behind).
        self.lags: list[int] = []
        self._reported: set[int] = set()

    @property
    def due_control_step(self) -> int:
        """The control step whose command is fresh for the current step k."""
        return (self.k * self.step_ns) // self.period_ns

    def silent(self) -> list[int]:
        """Robots with no fresh command for the current step, in ``robot_ids`` order."""
        return [i for i in self.ids if i not in self.fresh]

    def command(
        self, robot_id: int, v: float, omega: float, step: int | None, now: int
    ) -> CommandOutcome:
        """A command of ``robot_id`` computed for control ``step`` (None: a Twist) at ``now``."""
        if robot_id not in self._column:
            return CommandOutcome(Intake.UNKNOWN)
        if not _finite(v, omega):
            report = robot_id not in self._reported
            self._reported.add(robot_id)
            return CommandOutcome(Intake.NON_FINITE, report=report)
        if step is not None and step < self.held_step.get(robot_id, -1):
            return CommandOutcome(Intake.OVERTAKEN)
        col = self._column[robot_id]
        self.held[0, col] = v
        self.held[1, col] = omega
        if step is not None:
            self.held_step[robot_id] = step
        intake = Intake.LATE
        if step is None or step >= self.due_control_step:
            self.fresh.add(robot_id)
            intake = Intake.FRESH
        self.last_command[robot_id] = int(now)
        all_in = all(i in self.fresh or i in self.stopped for i in self.ids)
        start = False
        taken = None
        if not self.ticking and all_in:
            self.ticking = start = True
            self.schedule = Schedule(int(now), self.k, self.step_ns, self.real_time_factor)
        elif self.deadline_at is not None and all_in:
            taken = self._step(now)
        resumed = robot_id in self.stopped
        self.stopped.discard(robot_id)
        return CommandOutcome(intake, start=start, step=taken, resumed=resumed)

    def tick(self, now: int) -> Step | None:
        """A step is due at ``now``: the step, or None if it waits for its deadline."""
        self.ticks.append(int(now))
        waiting = [i for i in self.ids if i not in self.fresh and i not in self.stopped]
        if waiting and self.deadline_ns > 0 and self.last_command:
            self.deadline_at = int(now) + self.deadline_ns
            return None
        return self._step(now)

    def deadline(self, now: int) -> Step | None:
        """The waiting step once its deadline has passed (late robots keep their command)."""
        if self.deadline_at is not None and now >= self.deadline_at:
            return self._step(now)
        return None

    def next_wake(self) -> int | None:
        """When [wall ns] to call :meth:`wake` next: the waiting step's deadline, else the due
        time of the next step; None before the schedule starts."""
        if self.deadline_at is not None:
            return self.deadline_at
        return self._next_due()

    def _next_due(self) -> int | None:
        """When the next step is due: on the schedule, or, catching up, a minimal gap after
        the last tick."""
        if self.schedule is None:
            return None
        due = self.schedule.due(self.k + 1)
        if self.ticks:
            due = max(due, self.ticks[-1] + self.min_gap_ns)
        return due

    def wake(self, now: int) -> Step | None:
        """The node's timer fired at ``now``: the step to take now, if any (a due step whose
        commands are all in, or a waiting one whose deadline has passed)."""
        if self.deadline_at is not None:
            return self.deadline(now)
        due = self._next_due()
        if due is None or now < due:
            return None
        self.lateness.append(int(now) - due)
        return self.tick(now)

    def period_stats(self) -> PeriodStats | None:
        return PeriodStats.of_ticks(self.ticks)

    def _step(self, now: int) -> Step:
        self.deadline_at = None
        stopped = []
        for col, i in enumerate(self.ids):
            last = self.last_command.get(i)
            if last is None or i in self.stopped:
                continue
            if now - last > self.cmd_timeout_ns:
                self.held[:, col] = 0.0
                self.stopped.add(i)
                self.ever_stopped.add(i)
                stopped.append(i)
            elif i not in self.fresh:
                self.misses += 1
        self.fresh = set()
        self.k += 1
        if self.schedule is not None:
            self.lags.append(int(now) - self.schedule.due(self.k))
        return Step(self.k, self.held.copy(), tuple(stopped))
