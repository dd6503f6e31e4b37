"""Actuator limits of a robot and the one saturation that every part of the stack applies.

Feasible set of one robot's command ``(v [m/s], omega [rad/s])``, every part optional:

* the box ``|v| <= v_max``, ``|omega| <= omega_max``;
* for a differential drive with wheel radius r [m], track width b [m] (distance between the
  wheels) and wheel-speed limit w_max [rad/s]: the wheel speeds (v +- (b/2) omega) / r stay
  within +-w_max iff ``|v| + (b/2) |omega| <= r w_max``, a diamond in the (v, omega) plane.

The feasible set is the box intersected with the diamond. :func:`saturate` maps any command
into it in two documented steps:

1. clip each component into the box (v and omega independently, as ``--v-max/--omega-max``
   always did);
2. if the clipped command is still outside the diamond, scale it towards zero by
   s = r w_max / (|v| + (b/2) |omega|) < 1: along the ray through the clipped command, so the
   arc's curvature omega / v is kept and the faster wheel turns at exactly its limit (s is
   rounded down, one ulp at a time, until the result is inside in floating point).

A command that is already feasible is returned unchanged, bit for bit, so saturating twice
(the controller, then the simulator) equals saturating once; ``acted`` says whether anything
changed. The controllers (:meth:`~formation_ctrl.core.controller_core.RobotController.command`),
the simulator and the reference simulators all call these functions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_ctrl.core.errors import FormationError

__all__ = ['FleetLimits', 'Limits', 'SaturationCounter', 'Wheels', 'saturate']


def _positive(owner: str, name: str, value: float) -> None:
    if not (value > 0.0):
        raise FormationError(f'{owner}.{name} must be > 0, got {value!r}')


@dataclass(frozen=True)
class Wheels:
    """Differential-drive wheels: ``radius`` r [m], ``track_width`` b [m] (wheel to wheel),
    ``max_speed`` w_max [rad/s] of each wheel; all finite and > 0."""

    radius: float
    track_width: float
    max_speed: float

    def __post_init__(self) -> None:
        for name in ('radius', 'track_width', 'max_speed'):
            value = getattr(self, name)
            _positive('Wheels', name, value)
            if not math.isfinite(value):
                raise FormationError(f'Wheels.{name} must be finite, got {value!r}')

    @property
    def bound(self) -> float:
        """r w_max [m/s]: the largest |v| + (b/2) |omega|."""
        return self.radius * self.max_speed

    @property
    def half_track(self) -> float:
        """b / 2 [m]."""
        return 0.5 * self.track_width


@dataclass(frozen=True)
class Limits:
    """Actuator limits of one robot: |v| <= v_max [m/s], |omega| <= omega_max [rad/s]
    (inf = no limit) and optionally the wheel diamond of :class:`Wheels`."""

    v_max: float = math.inf
    omega_max: float = math.inf
    wheels: Wheels | None = None

    def __post_init__(self) -> None:
        for name in ('v_max', 'omega_max'):
            _positive('Limits', name, getattr(self, name))

    @property
    def active(self) -> bool:
        """Whether any limit is finite."""
        return math.isfinite(self.v_max) or math.isfinite(self.omega_max) or bool(self.wheels)

    @property
    def speed_bound(self) -> float:
        """The largest |v| [m/s] of the feasible set: min(v_max, r w_max)."""
        return min(self.v_max, self.wheels.bound if self.wheels else math.inf)

    @property
    def turn_bound(self) -> float:
        """The largest |omega| [rad/s] of the feasible set: min(omega_max, r w_max / (b/2))."""
        w = self.wheels
        return min(self.omega_max, w.bound / w.half_track if w else math.inf)

    def contains(self, v: float, omega: float) -> bool:
        """Whether ``(v, omega)`` is feasible (the test :func:`saturate` uses)."""
        if not (abs(v) <= self.v_max and abs(omega) <= self.omega_max):
            return False
        w = self.wheels
        return w is None or abs(v) + w.half_track * abs(omega) <= w.bound

    def combined(self, other: Limits) -> Limits:
        """The tighter of two limits, bound by bound (the robot's and an operator's).

        Both with wheels is allowed only when they are equal (a robot has one drive).
        """
        if self.wheels and other.wheels and self.wheels != other.wheels:
            raise FormationError(
                f'two different wheel limits for one robot: {self.wheels} and {other.wheels}'
            )
        return Limits(
            min(self.v_max, other.v_max),
            min(self.omega_max, other.omega_max),
            self.wheels or other.wheels,
        )

    def describe(self) -> str:
        """The limits in words, e.g. ``|v| <= 0.7 m/s, |omega| <= 3.14 rad/s``."""
        parts = []
        if math.isfinite(self.v_max):
            parts.append(f'|v| <= {self.v_max:g} m/s')
        if math.isfinite(self.omega_max):
            parts.append(f'|omega| <= {self.omega_max:g} rad/s')
        if self.wheels:
            w = self.wheels
            parts.append(
                f'|v| + {w.half_track:g} m |omega| <= {w.bound:g} m/s (wheels r = '
                f'{w.radius:g} m, b = {w.track_width:g} m, {w.max_speed:g} rad/s)'
            )
        return ', '.join(parts) or 'no limits'


def _into_diamond(v: float, omega: float, half_track: float, bound: float) -> tuple[float, float]:
    """Scale ``(v, omega)`` towards zero onto the diamond |v| + h |omega| <= bound."""
    scale = bound / (abs(v) + half_track * abs(omega))
    while True:
        sv, sw = v * scale, omega * scale
        if abs(sv) + half_track * abs(sw) <= bound:
            return sv, sw
        scale = math.nextafter(scale, 0.0)


def saturate(v: float, omega: float, limits: Limits) -> tuple[float, float, bool]:
    """``(v, omega, acted)``: the command mapped into the feasible set of ``limits`` (see the
    module docstring for how); ``acted`` is True iff the result differs from the input."""
    sv = min(max(v, -limits.v_max), limits.v_max)
    sw = min(max(omega, -limits.omega_max), limits.omega_max)
    w = limits.wheels
    if w is not None and not abs(sv) + w.half_track * abs(sw) <= w.bound:
        sv, sw = _into_diamond(sv, sw, w.half_track, w.bound)
    return sv, sw, not (_same(sv, v) and _same(sw, omega))


def _same(a: float, b: float) -> bool:
    """a == b, NaN counting as equal to NaN (a NaN command is passed through, not 'acted')."""
    return a == b or (a != a and b != b)


class FleetLimits:
    """The limits of N robots (columns in a fixed order), applied to ``(2, N)`` commands.

    :meth:`apply` is :func:`saturate` column by column (vectorised where it can be, bit for
    bit the same): what the simulator does to the commands it holds over a step.
    """

    def __init__(self, limits: Sequence[Limits]) -> None:
        self.limits = tuple(limits)
        self.v_max = np.array([lim.v_max for lim in self.limits], dtype=np.float64)
        self.omega_max = np.array([lim.omega_max for lim in self.limits], dtype=np.float64)
        self.wheeled = np.array([lim.wheels is not None for lim in self.limits], dtype=bool)
        self.half_track = np.array(
            [lim.wheels.half_track if lim.wheels else 0.0 for lim in self.limits]
        )
        self.bound = np.array([lim.wheels.bound if lim.wheels else math.inf for lim in limits])
        self.active = any(lim.active for lim in self.limits)

    def apply(self, commands: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """``(saturated commands (2, N), acted (N,))`` for ``commands (2, N)`` [m/s, rad/s].

        The input is not modified; without any limit the commands come back as a copy.
        """
        u = np.array(commands, dtype=np.float64)
        if u.shape != (2, len(self.limits)):
            raise FormationError(f'commands of shape {u.shape}, need (2, {len(self.limits)})')
        if not self.active:
            return u, np.zeros(u.shape[1], dtype=bool)
        original = u.copy()
        u[0] = np.minimum(np.maximum(u[0], -self.v_max), self.v_max)
        u[1] = np.minimum(np.maximum(u[1], -self.omega_max), self.omega_max)
        if np.any(self.wheeled):
            with np.errstate(invalid='ignore'):
                outside = self.wheeled & ~(
                    np.abs(u[0]) + self.half_track * np.abs(u[1]) <= self.bound
                )
            for col in np.flatnonzero(outside):
                u[0, col], u[1, col] = _into_diamond(
                    float(u[0, col]),
                    float(u[1, col]),
                    float(self.half_track[col]),
                    float(self.bound[col]),
                )
        same = (u == original) | (np.isnan(u) & np.isnan(original))
        return u, np.asarray(~np.all(same, axis=0), dtype=np.bool_)


class SaturationCounter:
    """Counts, per robot, the steps in which a saturation acted.

    The simulator's tally of the commands it had to saturate itself (they arrived outside the
    robot's limits: a controller without the scenario's limits, or another command source);
    the stack's controllers saturate first, so theirs count in their status messages.
    """

    def __init__(self, robot_ids: Sequence[int]) -> None:
        self.robot_ids = tuple(int(i) for i in robot_ids)
        self.steps = 0
        self.counts = np.zeros(len(self.robot_ids), dtype=np.int64)

    def add(self, acted: ArrayLike) -> None:
        """Record one step: ``acted (N,)`` whether each robot's command was saturated."""
        self.steps += 1
        self.counts += np.asarray(acted, dtype=bool)

    def shares(self) -> dict[int, float]:
        """Saturated steps / steps per robot (0 before the first step)."""
        return {
            rid: (int(n) / self.steps if self.steps else 0.0)
            for rid, n in zip(self.robot_ids, self.counts, strict=True)
        }

    def to_dict(self) -> dict[str, object]:
        """``{'steps': K, 'robots': {'1': n_1, ...}}``: the summary's ``saturation`` entry."""
        return {
            'steps': self.steps,
            'robots': {str(r): int(n) for r, n in zip(self.robot_ids, self.counts, strict=True)},
        }
