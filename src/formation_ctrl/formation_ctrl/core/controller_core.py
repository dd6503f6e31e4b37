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

The calls, and their order, are exactly those of the sampled-data reference simulator
(:func:`formation_ctrl.core.reference.simulate_sampled`), so a lockstep run equals it to rounding.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.core.control_law import Coupling, RobotGains, tracking_error, wrap_angle
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.laws import ControlLaw, law_control, law_mu, law_share
from formation_ctrl.core.limits import Limits, saturate
from formation_ctrl.core.scenario import Scenario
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

    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        robot_id: int,
        stale_after: float = 0.25,
        limits: Limits | None = None,
        links: LinkImpairment | None = None,
    ) -> ControllerConfig:
        """Extract what robot ``robot_id`` may know from a whole scenario (a FormationError
        names an unknown robot).

        The law and the limits are the robot's own from the scenario; ``limits`` (an
        operator's, e.g. ``--v-max``) tighten them bound by bound
        (:meth:`~formation_ctrl.core.limits.Limits.combined`; given alone, it is used as is).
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
        )

    @property
    def neighbours(self) -> tuple[int, ...]:
        return tuple(c.neighbour for c in self.couplings)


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
    ``missing`` the neighbours whose error was not used, ``saturated`` whether a limit acted.
    """

    v: float
    omega: float
    v_law: float
    omega_law: float
    mu: Vector
    lyapunov_share: float
    missing: tuple[int, ...]
    saturated: bool


class RobotController:
    """The per-step computation of one robot's controller (see the module docstring)."""

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self._unwrap = HeadingUnwrapper(config.initial_heading)
        self._last_t: float | None = None
        self._last_omega = 0.0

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
        desired = desired_from_reference(reference, self.config.offset, t, self.config.heading)
        e, theta_e = tracking_error(pose, desired, self.config.wrap_heading_error)
        return ErrorSample(step, t, pose, desired, e, theta_e)

    def command(self, own: ErrorSample, neighbour_errors: Mapping[int, Vector]) -> Command:
        """The command of the scenario's law (eq. (7)-(8), or the bounded law) from the robot's
        own sample and its neighbours' errors ``(2,)`` [m], saturated into the robot's limits.

        Neighbours absent from ``neighbour_errors`` (missing or stale) are left out of mu_i,
        as if their link were cut (a documented policy, see docs/nodes.md).
        """
        cfg = self.config
        present = tuple(c for c in cfg.couplings if c.neighbour in neighbour_errors)
        missing = tuple(c.neighbour for c in cfg.couplings if c.neighbour not in neighbour_errors)
        mu_i = law_mu(cfg.law, own.e, neighbour_errors, cfg.gains, present)
        v_law, omega_law = law_control(
            cfg.law, own.pose, own.desired, own.theta_e, mu_i, cfg.gains
        )
        v, omega, acted = saturate(v_law, omega_law, cfg.limits)
        self._last_omega = omega
        share = law_share(cfg.law, own.e, own.theta_e, cfg.gains, present, neighbour_errors)
        return Command(v, omega, v_law, omega_law, mu_i, share, missing, acted)
