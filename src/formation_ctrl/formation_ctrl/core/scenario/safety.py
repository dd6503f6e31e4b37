"""The ``safety`` key of a scenario: the fleet's collision-avoidance filter.

::

    safety:
      min_distance: 0.3      # d_min [m] kept between robot positions
      sensing_radius: 3.0    # R [m]: a robot senses the robots within R of it
      look_ahead: 0.1        # l [m] (default 0.1)
      gamma: 1.0             # the barrier's rate [1/s] (default 1)

Every robot runs the filter of :mod:`formation_ctrl.core.safety` on its own command.
Refused: a non-positive value; ``sensing_radius < min_distance + 4 look_ahead`` (a robot
would not sense every robot whose barrier is at or below zero); ``gamma * period > 1`` (the
sampled constraint could cross the barrier's boundary in one step). Warned (in
:attr:`Scenario.warnings`): two robots starting with their barrier below zero (closer than the
filter keeps them); a sensing radius below a robot's
:meth:`~formation_ctrl.core.safety.SafetySettings.binding_radius` (an unsensed robot's
constraint could bind: the filter is then weaker than one that senses everybody).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from formation_ctrl.core.safety import SafetySettings, barrier
from formation_ctrl.core.scenario.bounds import MAX_COORDINATE, MAX_GAIN
from formation_ctrl.core.scenario.checker import Checker
from formation_ctrl.core.scenario.model import RobotSpec

__all__ = ['SAFETY_KEYS', 'parse_safety', 'safety_warnings']

#: The keys of ``safety``.
SAFETY_KEYS = ('min_distance', 'sensing_radius', 'look_ahead', 'gamma')


def parse_safety(ck: Checker, value: object, period: float) -> SafetySettings:
    """The ``safety`` mapping (``period`` [s] the control period)."""
    entry = ck.mapping(value, 'safety', SAFETY_KEYS)
    min_distance = ck.constant(
        ck.require(entry, 'min_distance', 'safety'), 'safety.min_distance', MAX_COORDINATE
    )
    radius = ck.constant(
        ck.require(entry, 'sensing_radius', 'safety'), 'safety.sensing_radius', MAX_COORDINATE
    )
    look_ahead = ck.constant(entry.get('look_ahead', 0.1), 'safety.look_ahead', MAX_COORDINATE)
    gamma = ck.constant(entry.get('gamma', 1.0), 'safety.gamma', MAX_GAIN)
    settings = SafetySettings(min_distance, radius, look_ahead, gamma)
    needed = min_distance + 4.0 * look_ahead
    if radius < needed:
        raise ck.fail(
            'safety.sensing_radius',
            f'must be >= min_distance + 4 look_ahead = {needed:g} m (a robot must sense every '
            'robot whose look-ahead point is within min_distance + 2 look_ahead of its own)',
            radius,
        )
    if gamma * period > 1.0:
        raise ck.fail(
            'safety.gamma',
            f'gamma * control period = {gamma * period:.3g} > 1: the sampled barrier '
            'condition could cross the boundary within one step (lower gamma or raise '
            'control_rate)',
            gamma,
        )
    return settings


def safety_warnings(
    source: str, settings: SafetySettings, robots: Sequence[RobotSpec]
) -> tuple[str, ...]:
    """What the filter cannot guarantee for these robots (see the module docstring)."""
    out = []
    for a, ra in enumerate(robots):
        for rb in robots[a + 1 :]:
            h = barrier(ra.initial_pose, rb.initial_pose, settings)
            if h < 0.0:
                d = math.hypot(*(ra.initial_pose[:2] - rb.initial_pose[:2]))
                out.append(
                    f'{source}: safety: robots {ra.id} and {rb.id} start {d:.3g} m apart, '
                    f'their look-ahead points closer than min_distance + 2 look_ahead = '
                    f'{settings.barrier_distance:g} m: the filter starts outside its safe set '
                    '(it pushes them apart, or stops them)'
                )
    short = [
        (r.id, settings.binding_radius(r.limits))
        for r in robots
        if settings.sensing_radius < settings.binding_radius(r.limits)
    ]
    if short:
        rid, needed = max(short, key=lambda item: item[1])
        ids = ', '.join(str(i) for i, _ in short[:8])
        need = f'{needed:.3g} m' if math.isfinite(needed) else 'a bound (they have no limits)'
        out.append(
            f'{source}: safety.sensing_radius = {settings.sensing_radius:g} m is below the radius '
            f'within which a robot constraint can bind for robots {ids} (robot {rid} needs '
            f'{need}): a robot beyond the radius may approach faster than the filter reacts'
        )
    return tuple(out)
