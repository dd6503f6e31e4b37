"""One run of the simulator without ROS: the fleet, its steps, displacements, proximity, the end.

The node owns the clocks and the ROS graph; it hands a :class:`Simulation` the wall time [ns]
of every event and publishes the :class:`Boundary` it gets back for each step: sim time starts
with :meth:`Simulation.start` (step 0), and every :class:`~unicycle_sim.stepper.Step` that the
step policy (``barrier`` in lockstep, ``stepper`` in real time) hands out is taken with
:meth:`Simulation.take`. Each boundary first applies the displacements due at that step, then
records the poses for the proximity report, so what goes out is the state the controllers see.

A robot never moves faster than it can: every step's commands go through the scenario's robot
limits (``scenario.fleet_limits().apply``, after the controllers' own saturation, as the
sampled-data reference simulator does: a no-op on commands already inside them, so lockstep
stays equal to the reference), and the steps in which they acted are counted per robot
(``saturation``). StepCommands stamped with another run's id are ignored and counted
(:meth:`Simulation.stray`); :meth:`Simulation.health` gives the counts of a /diagnostics window.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.core.limits import SaturationCounter
from formation_ctrl.core.perturbation import MAX_TURN
from formation_ctrl.core.scenario import Scenario
from unicycle_sim.collisions import Contact, ProximityMonitor
from unicycle_sim.errors import PerturbationError
from unicycle_sim.fleet import Fleet, Rows, check_perturbation
from unicycle_sim.pacing import HopLog, PeriodStats
from unicycle_sim.perturbations import Displacement, PerturbationQueue
from unicycle_sim.stepper import LockstepBarrier, RealTimeStepper, Step, StepTiming
from unicycle_sim.summary import ProximitySummary, RunSummary

__all__ = ['Boundary', 'Reply', 'Simulation']


@dataclass(frozen=True)
class Boundary:
    """The state of step ``k`` at ``t_ns`` [ns of sim time], to publish.

    ``poses`` ``(xs, ys, thetas)`` [m, rad; world] and ``commands`` ``(vs, omegas)`` the
    commands held over the step that led here [m/s, rad/s], each a tuple of N floats in
    ``robot_ids`` order (``np.asarray`` gives the ``(3, N)`` and ``(2, N)`` arrays); ``clock``:
    /clock goes out at this step; ``displaced``: each displacement applied and the pose ``(3,)``
    it gave; ``contacts``: contact episodes that started at this step; ``frames``: /tf goes out
    at this step.
    """

    k: int
    t_ns: int
    poses: Rows
    commands: Rows
    clock: bool
    displaced: tuple[tuple[Displacement, NDArray[np.float64]], ...]
    contacts: tuple[Contact, ...]
    frames: bool = False


@dataclass(frozen=True)
class Reply:
    """The answer to a displacement request: ``time`` [s] of the step it acts on and ``pose``
    (x, y, theta) [m, rad; world], the current pose plus the displacement (zeros if refused)."""

    success: bool
    message: str
    time: float = 0.0
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Simulation:
    """The robots of ``scenario`` stepped on ``timing``'s grid (see the module docstring).

    ``run_id`` is this run's id (0: none, every StepCommand is taken).
    """

    def __init__(
        self, scenario: Scenario, timing: StepTiming, contact_distance: float, run_id: int = 0
    ) -> None:
        self.scenario = scenario
        self.timing = timing
        self.ids = scenario.robot_ids
        poses = [[r.initial_pose[c] for r in scenario.robots] for c in range(3)]
        self.fleet = Fleet(self.ids, poses)
        self.proximity = ProximityMonitor(self.ids, contact_distance)
        #: The robots' limits, applied to every step's commands, and the steps they acted in.
        self.limits = scenario.fleet_limits()
        self.saturation = SaturationCounter(self.ids)
        self._inside = np.zeros(len(self.ids), dtype=bool)
        self.run_id = int(run_id)
        #: StepCommands of another run (ignored), and the (robot, run id) pairs seen so far;
        #: messages on a step_cmd topic that are no StepCommand (ignored).
        self.strays = 0
        self.malformed_messages = 0
        self._stray_sources: set[tuple[int, int]] = set()
        self.perturbations = PerturbationQueue(scenario.perturbation_steps(timing.step_ns))
        #: The lockstep policy (idle in real time).
        self.barrier = LockstepBarrier(
            self.ids, period_ns=timing.period_ns, real_time_factor=timing.real_time_factor
        )
        #: The real-time policy (idle in lockstep).
        self.stepper = RealTimeStepper(
            self.ids,
            step_ns=timing.step_ns,
            period_ns=timing.period_ns,
            deadline_ns=timing.deadline_ns,
            cmd_timeout_ns=timing.cmd_timeout_ns,
            real_time_factor=timing.real_time_factor if not timing.lockstep else 1.0,
        )
        #: When each odometry went out and the hops of each command that came back.
        self.hops = HopLog(self.ids, timing.step_ns)
        self.k = 0
        self.started_at: int | None = None
        self.ended_at: int | None = None
        #: Where the current health window started: wall time [ns], step, misses, saturated
        #: robot-steps, strays (None: at the first :meth:`health`; the start starts one).
        self._window: tuple[int, int, int, NDArray[np.int64], int] | None = None

    @property
    def started(self) -> bool:
        return self.started_at is not None

    @property
    def complete(self) -> bool:
        """Whether the last step of the run has been taken."""
        return self.k >= self.timing.final_step

    @property
    def t(self) -> float:
        """Sim time [s] of the current step."""
        return self.k * self.timing.step_ns * 1e-9

    def wall(self, now: int) -> float:
        """Wall time [s] from t = 0 to ``now`` or to the end (0 before the start)."""
        if self.started_at is None:
            return 0.0
        return ((now if self.ended_at is None else self.ended_at) - self.started_at) * 1e-9

    def start(self, now: int) -> Boundary:
        """Sim time starts (t = 0) at wall time ``now``: the boundary of step 0."""
        self.started_at = int(now)
        self.barrier.start(now)
        self._window = (int(now), 0, 0, self.saturation.counts.copy(), self.strays)
        return self._boundary()

    def take(self, step: Step) -> Boundary:
        """Hold ``step.commands`` over one step, each saturated into its robot's limits: the
        boundary of step ``step.k``."""
        commands = step.commands
        if self.limits.active:
            commands, acted = self.limits.apply(commands)
            self.saturation.add(acted)
        else:
            self.saturation.add(self._inside)
        self.fleet.step(commands, self.timing.step_ns * 1e-9)
        self.k = step.k
        return self._boundary()

    def stray(self, robot_id: int, run_id: int) -> str | None:
        """None if a StepCommand of ``robot_id`` stamped ``run_id`` is of this run (the same
        id, or either is 0); else it is counted (to be ignored) and the answer is a warning
        the first time this robot sends this foreign id, '' after."""
        if run_id == self.run_id or not run_id or not self.run_id:
            return None
        self.strays += 1
        source = (int(robot_id), int(run_id))
        if source in self._stray_sources:
            return ''
        self._stray_sources.add(source)
        return (
            f'robot {robot_id}: ignoring StepCommands of run {run_id} (this run is '
            f'{self.run_id}): another stack on this ROS domain? (warned once per run id)'
        )

    def end(self, now: int) -> None:
        """The run ends at wall time ``now`` (the first call counts)."""
        if self.ended_at is None:
            self.ended_at = int(now)

    def request(self, robot_id: object, dx: object, dy: object, dtheta: object) -> Reply:
        """A displacement request (the /perturb service): validated, then queued for the next
        step boundary (step 0 before the start); refused once the run has ended."""
        try:
            robot, x, y, theta = check_perturbation(self.ids, robot_id, dx, dy, dtheta)
        except PerturbationError as err:
            return Reply(False, f'rejected: {err}; nothing changed')
        if self.ended_at is not None:
            return Reply(False, 'rejected: the run has ended; nothing changed')
        step = self.k + 1 if self.started else 0
        turn = self.perturbations.turn_at(robot, step) + theta
        if abs(turn) > MAX_TURN:
            return Reply(
                False,
                f'rejected: robot {robot} would turn by {turn:g} rad at step {step} with the '
                f'requests before this one: at most {MAX_TURN:g} rad per step (a controller '
                'sees its heading modulo 2 pi); nothing changed',
            )
        # The displacement acts on the state of the next step, before any controller sees it,
        # so the run stays a well-defined sampled-data run (and lockstep stays deterministic).
        self.perturbations.request(robot, x, y, theta)
        t = step * self.timing.step_ns * 1e-9
        pose = self.fleet.pose(robot) + (x, y, theta)
        return Reply(
            True,
            f'robot {robot} displaced by ({x:g}, {y:g}, {theta:g}); it acts on the state '
            f'of step {step} (t = {t:.3f} s); the pose above is the current pose plus the '
            'displacement, /perturbations reports the pose it took effect on',
            t,
            (float(pose[0]), float(pose[1]), float(pose[2])),
        )

    def progress(self, now: int) -> str:
        """The progress line: sim time, steps per second and real-time factor so far."""
        wall = max(self.wall(now), 1e-9)
        t, duration = self.t, self.timing.duration
        return (
            f'progress: t = {t:.2f} / {duration:g} s ({100 * t / duration:.0f} %), '
            f'{self.k / wall:.0f} steps/s, real-time factor {t / wall:.2f}'
        )

    def overdue(
        self,
        now: int,
        *,
        step_timeout: float,
        startup_timeout: float,
        absent: Callable[[], Sequence[str]],
    ) -> str | None:
        """Why the run cannot go on, or None (the watchdog).

        Real time: no first command from every robot ``startup_timeout`` [s] after t = 0.
        Lockstep: a step waited longer than ``step_timeout`` [s] for commands (not counting a
        paced wait); the message names the silent robots and ``absent()``, the nodes waited
        for that are no longer in the graph.
        """
        if not self.timing.lockstep:
            waited = self.wall(now)
            if self.stepper.ticking or waited <= startup_timeout:
                return None
            silent = ', '.join(map(str, self.stepper.silent()))
            return f'no first command from robot(s) {silent} after {waited:.0f} s'
        waited = self.barrier.waited(now) * 1e-9
        if waited <= step_timeout or self.barrier.pace_due is not None:
            return None
        return (
            f'step {self.k} (t = {self.k * self.timing.period_ns * 1e-9:.3f} s): no command '
            f'from robot(s) {", ".join(map(str, self.barrier.missing()))} for {waited:.1f} s; '
            f'not in the graph: {", ".join(absent()) or "nobody (alive but silent)"}'
        )

    def malformed(self) -> bool:
        """Count a message that is no StepCommand (ignored); True the first time (log it)."""
        self.malformed_messages += 1
        return self.malformed_messages == 1

    def health(self, now: int) -> dict[str, Any]:
        """The window since the previous call (or the start, or the first call) to wall time
        ``now`` [ns] as the keyword arguments of
        :class:`formation_ctrl.ros.diagnostics.SimulatorHealth` (``target_rate`` 0 in lockstep
        flat out; ``waiting_for`` in lockstep only)."""
        misses, saturated = self.stepper.misses, self.saturation.counts.copy()
        start = self._window or (int(now), self.k, misses, saturated, self.strays)
        self._window = (int(now), self.k, misses, saturated, self.strays)
        at, k, missed, counted, strays = start
        tm = self.timing
        pace = tm.real_time_factor * 1e9 / (tm.period_ns if tm.lockstep else tm.step_ns)
        steps = self.k - k
        closest, pair = self.proximity.take_recent()
        cut = saturated - counted
        waiting: tuple[int, ...] = ()
        waited = 0.0
        if tm.lockstep and self.started and not self.complete and self.barrier.pace_due is None:
            waiting, waited = tuple(self.barrier.missing()), self.barrier.waited(now) * 1e-9
        return {
            'sim_time': self.t,
            'steps': steps,
            'window': (int(now) - at) * 1e-9,
            'target_rate': pace if self.started and not self.complete else 0.0,
            'robot_steps': steps * len(self.ids),
            'deadline_misses': misses - missed,
            'min_distance': closest,
            'closest_pair': pair,
            'contact_distance': self.proximity.limit,
            'stopped_robots': tuple(sorted(self.stepper.stopped)),
            'waiting_for': waiting,
            'waiting_time': waited,
            'saturated_steps': int(cut.sum()),
            'saturated_robots': tuple(i for i, n in zip(self.ids, cut, strict=True) if n),
            'stray_messages': self.strays - strays,
        }

    def summary(self, now: int, exit_code: int, reason: str) -> RunSummary:
        """The run so far (or to its end) as a :class:`RunSummary`."""
        real_time = not self.timing.lockstep
        return RunSummary.of(
            scenario=self.scenario.name,
            lockstep=self.timing.lockstep,
            exit_code=exit_code,
            reason=reason,
            robots=self.ids,
            steps=self.k,
            sim_time=self.t,
            wall_time=self.wall(now),
            deadline_misses=self.stepper.misses if real_time else 0,
            period_ms=self.stepper.period_stats() if real_time else None,
            stopped_robots=tuple(self.stepper.ever_stopped) if real_time else (),
            proximity=ProximitySummary.of(self.proximity),
            tick_lateness_ms=PeriodStats.of_ns(self.stepper.lateness) if real_time else None,
            step_delay_ms=PeriodStats.of_ns(self.stepper.lags) if real_time else None,
            hops=self.hops.stats(),
            saturation=self.saturation,
            stray_messages=self.strays,
            malformed_messages=self.malformed_messages,
        )

    def _boundary(self) -> Boundary:
        t_ns = self.k * self.timing.step_ns
        displaced = tuple(
            (d, self.fleet.displace(d.robot, d.dx, d.dy, d.dtheta))
            for d in self.perturbations.due(self.k)
        )
        poses = self.fleet.pose_rows()
        contacts = tuple(self.proximity.update(t_ns * 1e-9, poses))
        return Boundary(
            self.k,
            t_ns,
            poses,
            self.fleet.command_rows(),
            self.k % self.timing.clock_every == 0,
            displaced,
            contacts,
            bool(self.timing.tf_every) and self.k % self.timing.tf_every == 0,
        )
