"""What one robot's controller computes, without ROS: the node converts messages and calls this.

A controller knows only what its robot may know (:class:`ControllerConfig`): its own gains,
its neighbours' ids with their coupling gains, its own formation offset l_i^d(t), the heading
policy and the control period. Each step it

1. turns its odometry pose into a continuous heading (:class:`HeadingUnwrapper`), evaluates its
   desired state from the virtual-centre reference (:func:`desired_from_reference`) and its
   tracking error (:meth:`RobotController.observe`), which it publishes to its neighbours;
2. combines that with the tracking errors its neighbours published for the same step into
   mu_i and the command (v_i, omega_i) of the scenario's control law, saturated into its
   robot's limits (:meth:`RobotController.command`; :mod:`formation_ctrl.core.laws`,
   :mod:`formation_ctrl.core.limits`).

3. with a safety filter (``ControllerConfig.safety``), filters that command against the
   robots it senses at this step (``sensed``: their poses; sensing, not formation
   communication: :mod:`formation_ctrl.core.safety`).

Formation changes (``ControllerConfig.segments``, from the scenario's schedule): from each
change's step on, the robot's gains, couplings, offset, desired heading track and law are those
of the changed configuration (:meth:`RobotController.configuration`); the step of a sample
decides, in ``observe`` as in ``command``. A change accepted while running reaches a controller
as a new schedule (:meth:`RobotController.reschedule`).

The calls, and their order, are exactly those of the sampled-data reference simulator
(:func:`formation_ctrl.core.reference.simulate_sampled`), so a lockstep run equals it to rounding.
"""

from __future__ import annotations

import bisect
import dataclasses
import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.core.control_law import Coupling, RobotGains, tracking_error, wrap_angle
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.laws import ControlLaw, law_control, law_mu, law_share
from formation_ctrl.core.limits import Limits, saturate
from formation_ctrl.core.safety import Pose, SafetySettings, safety_filter
from formation_ctrl.core.scenario import (
    FormationSchedule,
    RobotConfiguration,
    Scenario,
    schedule_of,
)
from formation_ctrl.core.trajectory import (
    DesiredState,
    HeadingTrack,
    Offset,
    Reference,
    desired_state,
)

__all__ = [
    'Command',
    'ControllerConfig',
    'ErrorSample',
    'HeadingUnwrapper',
    'Limits',
    'LinkImpairment',
    'RobotController',
    'desired_from_reference',
    'extrapolate_reference',
    'yaw_from_quaternion',
]

Vector = NDArray[np.float64]


@dataclass(frozen=True)
class LinkImpairment:
    """Injected delay and loss on the links from neighbours to this robot (experiments).

    A neighbour's tracking error of step s is used ``delay_steps`` steps late, and each
    message is lost with probability ``loss``; a lost message is replaced by the newest
    earlier one that was not lost. Loss is a deterministic function of ``(seed, sender,
    receiver, step)``, so lockstep runs with impairment stay reproducible.
    """

    delay_steps: int = 0
    loss: float = 0.0
    seed: int = 0

    #: Longest delay plus run of losses a controller buffers for [steps].
    MAX_LAG = 50

    def __post_init__(self) -> None:
        if isinstance(self.delay_steps, bool) or not isinstance(
            self.delay_steps, int | np.integer
        ):
            raise FormationError(
                f'LinkImpairment.delay_steps must be an integer, got {self.delay_steps!r}'
            )
        if not 0 <= self.delay_steps < self.MAX_LAG:
            raise FormationError(
                f'LinkImpairment.delay_steps must be in [0, {self.MAX_LAG}), '
                f'got {self.delay_steps}'
            )
        if not (0.0 <= self.loss < 1.0):
            raise FormationError(f'LinkImpairment.loss must be in [0, 1), got {self.loss!r}')

    @property
    def active(self) -> bool:
        return self.delay_steps > 0 or self.loss > 0.0

    def lost(self, sender: int, receiver: int, step: int) -> bool:
        """Whether the error of ``step`` from ``sender`` to ``receiver`` is lost."""
        if self.loss <= 0.0:
            return False
        key = f'{self.seed}:{sender}:{receiver}:{step}'.encode()
        draw = int.from_bytes(hashlib.blake2b(key, digest_size=8).digest(), 'big') / 2.0**64
        return draw < self.loss

    def source_step(self, sender: int, receiver: int, step: int) -> int | None:
        """The step whose error from ``sender`` the receiver uses at ``step`` (None: none yet).

        Runs of losses longer than MAX_LAG - delay_steps count as a cut link (None).
        """
        s = step - self.delay_steps
        while s >= 0 and self.lost(sender, receiver, s):
            s -= 1
            if step - s >= self.MAX_LAG:
                return None
        return s if s >= 0 else None


@dataclass(frozen=True)
class ControllerConfig:
    """Everything robot ``robot_id``'s controller may know.

    ``gains`` and ``couplings`` [1/s]; ``offset`` l_i^d(t) [m; VC frame]; ``period_ns`` the
    control period [ns]; ``initial_heading`` [rad] the branch the first odometry heading is
    unwrapped to; ``stale_after`` [s]: a neighbour whose latest tracking error is older than
    this (relative to the robot's own state) is treated as absent (its coupling term drops out
    of mu_i); ``limits`` the robot's actuator limits, applied after the law
    (:func:`~formation_ctrl.core.limits.saturate`); ``law`` the control law; ``links`` optional
    injected delay and loss on the incoming neighbour links; ``heading`` the robot's desired
    heading continued along time (:class:`~formation_ctrl.core.trajectory.HeadingTrack`, built
    from the scenario exactly as the reference simulator's); without it the desired heading is
    the VC-relative branch (only correct while the robot moves forwards in the VC frame).
    ``safety`` the fleet's safety filter (None: none); ``segments`` the robot's configurations
    after formation changes, in step order (each from its ``first_step``; the fields above are
    the configuration before the first change).
    """

    robot_id: int
    gains: RobotGains
    couplings: tuple[Coupling, ...]
    offset: Offset
    wrap_heading_error: bool
    period_ns: int
    initial_heading: float
    stale_after: float = 0.25
    limits: Limits = Limits()
    links: LinkImpairment = LinkImpairment()
    heading: HeadingTrack | None = None
    law: ControlLaw = ControlLaw()
    safety: SafetySettings | None = None
    segments: tuple[RobotConfiguration, ...] = ()

    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        robot_id: int,
        stale_after: float = 0.25,
        limits: Limits | None = None,
        links: LinkImpairment | None = None,
        schedule: FormationSchedule | None = None,
    ) -> ControllerConfig:
        """Extract what robot ``robot_id`` may know from a whole scenario (a FormationError
        names an unknown robot).

        The law and the limits are the robot's own from the scenario; ``limits`` (an
        operator's, e.g. ``--v-max``) tighten them bound by bound
        (:meth:`~formation_ctrl.core.limits.Limits.combined`; given alone, it is used as is).
        The safety filter is the scenario's; ``segments`` come from ``schedule`` (default: the
        scenario's own changes, :func:`~formation_ctrl.core.scenario.schedule_of`).
        """
        if robot_id not in scenario.robot_ids:
            raise FormationError(
                f'robot {robot_id} is not in scenario {scenario.name!r} '
                f'(robots: {", ".join(map(str, scenario.robot_ids))})'
            )
        spec = scenario.robot(robot_id)
        own = spec.limits
        if limits is not None and own.active:
            own = own.combined(limits)
        elif limits is not None:
            own = limits
        return cls(
            robot_id=robot_id,
            gains=spec.gains,
            couplings=tuple(c for c in scenario.couplings(robot_id) if c.c_x or c.c_y),
            offset=spec.offset,
            wrap_heading_error=scenario.wrap_heading_error,
            period_ns=scenario.period_ns,
            initial_heading=float(spec.initial_pose[2]),
            stale_after=stale_after,
            limits=own,
            links=links if links is not None else LinkImpairment(),
            heading=scenario.heading_track(robot_id),
            law=spec.law,
            safety=scenario.safety,
            segments=_segments(scenario, robot_id, schedule),
        )

    @property
    def neighbours(self) -> tuple[int, ...]:
        """The neighbours before the first change (see :meth:`neighbours_at`)."""
        return tuple(c.neighbour for c in self.couplings)

    def configuration_at(self, step: int) -> RobotConfiguration | None:
        """The changed configuration in effect at ``step`` (None: the initial fields apply)."""
        n = bisect.bisect_right([c.first_step for c in self.segments], step)
        return self.segments[n - 1] if n else None

    def neighbours_at(self, step: int) -> tuple[int, ...]:
        """The neighbours whose errors mu_i uses at control step ``step``."""
        segment = self.configuration_at(step)
        return self.neighbours if segment is None else segment.neighbours

    @property
    def all_neighbours(self) -> tuple[int, ...]:
        """Every neighbour of any configuration, sorted (the topics to subscribe to)."""
        found = set(self.neighbours)
        for segment in self.segments:
            found.update(segment.neighbours)
        return tuple(sorted(found))

    def next_change_step(self, step: int) -> int | None:
        """The first step after ``step`` at which this robot's configuration changes."""
        for segment in self.segments:
            if segment.first_step > step:
                return segment.first_step
        return None

    def with_schedule(self, schedule: FormationSchedule) -> ControllerConfig:
        """This configuration with the segments of ``schedule`` (e.g. after a change accepted
        while running)."""
        return dataclasses.replace(
            self, segments=_segments(schedule.scenario, self.robot_id, schedule)
        )


def _segments(
    scenario: Scenario, robot_id: int, schedule: FormationSchedule | None
) -> tuple[RobotConfiguration, ...]:
    """Robot ``robot_id``'s configurations after the first change of ``schedule``."""
    chosen = schedule_of(scenario) if schedule is None else schedule
    return chosen.robot_configurations(robot_id)[1:]


class HeadingUnwrapper:
    """Turns headings known modulo 2 pi (from an odometry quaternion) into a continuous one.

    The first heading is placed on the branch nearest ``initial`` [rad] (the scenario's initial
    heading, so that e.g. a start at heading pi is not read as -pi); every later one on the
    branch nearest ``predicted`` if given (the previous heading advanced by the commanded
    turn rate, which stays right when odometry samples are skipped during a fast turn), else
    nearest the previous heading. Correct while the prediction is off by less than pi.
    """

    def __init__(self, initial: float) -> None:
        self._last = float(initial)

    @property
    def last(self) -> float:
        """The last continuous heading [rad]."""
        return self._last

    def __call__(self, wrapped: float, predicted: float | None = None) -> float:
        near = self._last if predicted is None else float(predicted)
        self._last = near + wrap_angle(float(wrapped) - near)
        return self._last


def yaw_from_quaternion(z: float, w: float) -> float:
    """Heading [rad, in (-pi, pi]] of a planar orientation quaternion (0, 0, z, w)."""
    return wrap_angle(2.0 * math.atan2(z, w))


def extrapolate_reference(ref: Reference, dt: float) -> Reference:
    """The virtual-centre reference ``dt`` [s] later, by its second-order Taylor expansion.

    Used in real-time mode, where a robot state is stamped between two reference grid times;
    ``dt == 0`` returns ``ref`` itself (lockstep runs never extrapolate).
    """
    if dt == 0.0:
        return ref
    half = 0.5 * dt * dt
    return Reference(
        ref.position + ref.velocity * dt + ref.acceleration * half,
        ref.velocity + ref.acceleration * dt,
        ref.acceleration,
        ref.theta + ref.dtheta * dt + ref.ddtheta * half,
        ref.dtheta + ref.ddtheta * dt,
        ref.ddtheta,
    )


def desired_from_reference(
    ref: Reference, offset: Offset, t: float, heading: HeadingTrack | None = None
) -> DesiredState:
    """Robot i's desired state at time t [s] from the VC reference at t and its own offset.

    ``heading`` (the robot's :class:`HeadingTrack`) continues the desired heading along time,
    as in the reference simulator.
    """
    return desired_state(ref, *offset.evaluate(t), heading=heading, t=t)


class ErrorSample(NamedTuple):
    """A robot's own state and tracking error at one step.

    ``pose (3,)`` [m, m, rad; world frame, continuous heading], ``desired`` its desired state,
    ``e (2,)`` = p^d - p [m; world frame], ``theta_e`` [rad].
    """

    step: int
    t: float
    pose: Vector
    desired: DesiredState
    e: Vector
    theta_e: float


class Command(NamedTuple):
    """A robot's command at one step and the quantities behind it.

    ``v`` [m/s], ``omega`` [rad/s] (after limits), ``v_law``/``omega_law`` before limits,
    ``mu (2,)`` [m/s; world frame], ``lyapunov_share`` the robot's share of V (eq. (9)),
    ``missing`` the neighbours whose error was not used, ``saturated`` whether a limit acted;
    ``filtered`` whether the safety filter changed the command, ``fallback`` whether its QP was
    infeasible and the robot stops.
    """

    v: float
    omega: float
    v_law: float
    omega_law: float
    mu: Vector
    lyapunov_share: float
    missing: tuple[int, ...]
    saturated: bool
    filtered: bool = False
    fallback: bool = False


class RobotController:
    """The per-step computation of one robot's controller (see the module docstring)."""

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self._unwrap = HeadingUnwrapper(config.initial_heading)
        self._last_t: float | None = None
        self._last_omega = 0.0
        self._last_step = -1
        self._use(config)

    def _use(self, config: ControllerConfig) -> None:
        self.config = config
        self._starts = [c.first_step for c in config.segments]
        self._initial = (config.gains, config.couplings, config.offset, config.heading, config.law)

    def configuration(
        self, step: int
    ) -> tuple[RobotGains, tuple[Coupling, ...], Offset, HeadingTrack | None, ControlLaw]:
        """``(gains, couplings, offset, heading track, law)`` in effect at control step
        ``step`` (after the formation changes up to it)."""
        n = bisect.bisect_right(self._starts, step) if self._starts else 0
        if n == 0:
            return self._initial
        c = self.config.segments[n - 1]
        return c.gains, c.couplings, c.offset, c.heading, c.law

    def reschedule(self, schedule: FormationSchedule) -> None:
        """Use the configurations of ``schedule`` from now on (a change accepted while
        running). A FormationError if it changes a step this controller already computed."""
        new = self.config.with_schedule(schedule)
        step = self._last_step
        if step >= 0 and not _same_configuration(
            _configuration_of(self.config, step), _configuration_of(new, step)
        ):
            raise FormationError(
                f'robot {self.config.robot_id}: the new schedule changes the configuration of '
                f'step {step}, which was already computed'
            )
        self._use(new)

    def observe(
        self, step: int, t: float, x: float, y: float, yaw: float, ref: Reference, ref_t: float
    ) -> ErrorSample:
        """The robot's tracking error from its odometry pose at time ``t`` [s].

        ``x, y`` [m; world], ``yaw`` [rad, wrapped or not]; ``ref`` is the VC reference at
        ``ref_t`` [s] (extrapolated to ``t`` when they differ). Call once per odometry
        message, in time order (the heading unwrapping depends on it).
        """
        predicted = None
        if self._last_t is not None:
            predicted = self._unwrap.last + self._last_omega * (t - self._last_t)
        pose = np.array((float(x), float(y), self._unwrap(yaw, predicted)))
        self._last_t = t
        reference = extrapolate_reference(ref, t - ref_t)
        _, _, offset, heading, _ = self.configuration(step)
        desired = desired_from_reference(reference, offset, t, heading)
        e, theta_e = tracking_error(pose, desired, self.config.wrap_heading_error)
        return ErrorSample(step, t, pose, desired, e, theta_e)

    def command(
        self,
        own: ErrorSample,
        neighbour_errors: Mapping[int, Vector],
        sensed: Sequence[tuple[int, Pose]] = (),
    ) -> Command:
        """The command of the scenario's law (eq. (7)-(8), or the bounded law) from the robot's
        own sample and its neighbours' errors ``(2,)`` [m], saturated into the robot's limits,
        then filtered by the safety filter against ``sensed``: ``(robot id, pose (3,))`` of the
        robots sensed at this step (within the sensing radius, see
        :func:`~formation_ctrl.core.safety.sensed_within`; ignored without a filter).

        Neighbours absent from ``neighbour_errors`` (missing or stale) are left out of mu_i,
        as if their link were cut (a documented policy, see docs/nodes.md). The gains,
        couplings and law are those in effect at the sample's step.
        """
        cfg = self.config
        gains, couplings, _, _, law = self.configuration(own.step)
        present = tuple(c for c in couplings if c.neighbour in neighbour_errors)
        missing = tuple(c.neighbour for c in couplings if c.neighbour not in neighbour_errors)
        mu_i = law_mu(law, own.e, neighbour_errors, gains, present)
        v_law, omega_law = law_control(law, own.pose, own.desired, own.theta_e, mu_i, gains)
        v, omega, acted = saturate(v_law, omega_law, cfg.limits)
        filtered = fallback = False
        if cfg.safety is not None and sensed:
            out = safety_filter(own.pose, v, omega, sensed, cfg.safety, cfg.limits)
            v, omega, filtered, fallback = out.v, out.omega, out.filtered, out.fallback
        self._last_omega = omega
        self._last_step = max(self._last_step, own.step)
        share = law_share(law, own.e, own.theta_e, gains, present, neighbour_errors)
        return Command(v, omega, v_law, omega_law, mu_i, share, missing, acted, filtered, fallback)


def _configuration_of(config: ControllerConfig, step: int) -> tuple[object, ...]:
    segment = config.configuration_at(step)
    if segment is None:
        return (config.gains, config.couplings, config.offset, config.heading, config.law)
    return (segment.gains, segment.couplings, segment.offset, segment.heading, segment.law)


def _same_configuration(a: tuple[object, ...], b: tuple[object, ...]) -> bool:
    """The same gains, couplings and law, and the same offset and heading objects."""
    return a[0] == b[0] and a[1] == b[1] and a[4] == b[4] and a[2] is b[2] and a[3] is b[3]
