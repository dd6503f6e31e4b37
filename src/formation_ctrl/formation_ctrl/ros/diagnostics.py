"""Health of the simulator and the controllers as ``diagnostic_msgs/DiagnosticArray`` (no rclpy).

A node keeps counts over a window (about a second of wall time), freezes them into a
:class:`SimulatorHealth` or :class:`ControllerHealth` record and publishes
``diagnostic_array([simulator_status(record)], t_ns)`` on /diagnostics at 1 Hz (sim time
stamp); rqt_robot_monitor, Foxglove's Diagnostics panels or a diagnostic_aggregator alarm on
the levels. Each status is one component:

* ``name``: ``formation/simulator``, ``formation/robot{i}/controller`` (a stack pushed into a
  namespace ``/a/b``: ``formation/a/b/...``, :func:`component_name`); ``hardware_id``:
  ``simulator``, ``robot{i}``;
* ``level``: the worst of its checks (OK 0, WARN 1, ERROR 2); ``message``: the non-OK checks'
  texts joined by ``'; '``, or ``'OK'``;
* ``values``: every field of the record as a key-value pair (units in the keys).

Levels (thresholds are :class:`Thresholds`' fields, defaults in brackets):

=================== ================================================ ==========================
check               WARN                                             ERROR
=================== ================================================ ==========================
step rate           below ``rate_warn`` [0.9] x the target rate      below ``rate_error`` [0.5]
deadline misses     any late command in the window                   ``miss_error`` [5 %] of
                                                                     the robot-steps late
proximity           two robots closer than ``proximity_warn`` [2] x  closer than the contact
                    the contact distance                             distance (a collision)
stopped robots      a robot stopped by cmd_timeout                   -
lockstep wait       a step waits ``wait_warn`` [1 s] for commands    -
neighbours          a neighbour's error missing or stale at a step   missing at every step of
                    of the window                                    the window
saturation          ``saturation_warn`` [50 %] of the window's       -
                    steps saturated
simulator limits    any command the simulator saturated (it came     -
                    outside the robot's limits)
stray messages      any StepCommand of another run id (ignored)      -
rejected messages   a neighbour message dropped in the window        -
                    (core.trust), or one of another run
safety fallback     the safety filter braked (no safe command within -
                    the limits) at a step of the window
=================== ================================================ ==========================

A window without steps (the run has not started, or it is over) is reported OK with the
message ``'idle'`` unless another check fails.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from .convert import time_msg

__all__ = [
    'ERROR',
    'OK',
    'WARN',
    'Check',
    'ControllerHealth',
    'SimulatorHealth',
    'Thresholds',
    'component_name',
    'controller_status',
    'diagnostic_array',
    'simulator_status',
    'status_of',
]

#: Levels as integers (DiagnosticStatus carries them as one byte).
OK, WARN, ERROR = 0, 1, 2


@dataclass(frozen=True)
class Thresholds:
    """Where a check turns WARN or ERROR (see the module docstring's table)."""

    rate_warn: float = 0.9
    rate_error: float = 0.5
    miss_error: float = 0.05
    proximity_warn: float = 2.0
    wait_warn: float = 1.0
    saturation_warn: float = 0.5


@dataclass(frozen=True)
class Check:
    """One check's outcome: a level and, unless OK, what is wrong."""

    level: int
    message: str = ''


@dataclass(frozen=True)
class SimulatorHealth:
    """The simulator over one window.

    ``sim_time`` [s] at the end of the window; ``steps`` taken in ``window`` [s of wall time];
    ``target_rate`` [steps per wall second] (0: as fast as possible, no rate check);
    ``robot_steps`` = steps x robots, of which ``deadline_misses`` applied a late command;
    ``min_distance`` [m] the closest approach of two robots in the window (inf: not
    measured) between ``closest_pair``; ``contact_distance`` [m] the collision distance;
    ``stopped_robots`` stopped by cmd_timeout; ``waiting_for`` (lockstep) the robots whose
    command of the current step is still missing after ``waiting_time`` [s of wall time].
    """

    sim_time: float
    steps: int
    window: float
    target_rate: float
    robot_steps: int = 0
    deadline_misses: int = 0
    min_distance: float = math.inf
    closest_pair: tuple[int, int] | None = None
    contact_distance: float = 0.0
    stopped_robots: tuple[int, ...] = ()
    waiting_for: tuple[int, ...] = ()
    waiting_time: float = 0.0
    #: Robot-steps whose command the simulator saturated into the robot's limits (it arrived
    #: outside them), by ``saturated_robots``; StepCommands of another run id ignored.
    saturated_steps: int = 0
    saturated_robots: tuple[int, ...] = ()
    stray_messages: int = 0

    @property
    def step_rate(self) -> float:
        """Steps per second of wall time over the window."""
        return self.steps / self.window if self.window > 0 else 0.0


@dataclass(frozen=True)
class ControllerHealth:
    """Robot ``robot_id``'s controller over one window.

    ``sim_time`` [s] at the end; ``steps`` computed in ``window`` [s of wall time];
    ``target_rate`` [steps per wall second] (0: no rate check); ``neighbours`` its graph
    neighbours; ``missing_now`` those whose error it could not use at its last step (missing or
    stale), ``missing_steps`` the steps of the window with any neighbour missing;
    ``saturated_steps`` the steps whose command a limit cut; ``deadline_misses`` commands it
    published after their step's deadline (real time); ``rejected_messages`` and
    ``stray_messages`` neighbour messages (and references) dropped in the window
    (:mod:`formation_ctrl.core.trust`: untrusted, of another run); ``filtered_steps`` and
    ``fallback_steps`` the steps whose command the safety filter changed, or replaced by its
    braking fallback.
    """

    robot_id: int
    sim_time: float
    steps: int
    window: float
    target_rate: float
    neighbours: tuple[int, ...] = ()
    missing_now: tuple[int, ...] = ()
    missing_steps: int = 0
    saturated_steps: int = 0
    deadline_misses: int = 0
    rejected_messages: int = 0
    stray_messages: int = 0
    filtered_steps: int = 0
    fallback_steps: int = 0

    @property
    def step_rate(self) -> float:
        """Steps per second of wall time over the window."""
        return self.steps / self.window if self.window > 0 else 0.0


def component_name(component: str, stack_ns: str = '/') -> str:
    """``formation/<stack namespace>/<component>``: ``component_name('robot3/controller')`` is
    ``formation/robot3/controller``; in stack ``/a`` it is ``formation/a/robot3/controller``."""
    parts = [p for p in stack_ns.split('/') if p]
    return '/'.join(['formation', *parts, component])


def _ids(ids: Iterable[int]) -> str:
    return ', '.join(str(i) for i in ids)


def rate_check(steps: int, rate: float, target: float, th: Thresholds) -> Check:
    """Step rate against the target (no check without a target or without steps)."""
    if target <= 0 or steps == 0:
        return Check(OK)
    share = rate / target
    text = f'step rate {rate:.1f}/s is {100 * share:.0f} % of the target {target:g}/s'
    if share < th.rate_error:
        return Check(ERROR, text)
    if share < th.rate_warn:
        return Check(WARN, text)
    return Check(OK)


def miss_check(misses: int, opportunities: int, th: Thresholds) -> Check:
    """Late commands in the window, of ``opportunities`` (robot-steps or steps)."""
    if misses <= 0:
        return Check(OK)
    share = misses / opportunities if opportunities > 0 else 1.0
    text = f'{misses} deadline misses ({100 * share:.1f} % of {opportunities})'
    return Check(ERROR if share >= th.miss_error else WARN, text)


def proximity_check(h: SimulatorHealth, th: Thresholds) -> Check:
    """The closest approach against the contact distance."""
    if not math.isfinite(h.min_distance) or h.contact_distance <= 0:
        return Check(OK)
    pair = '' if h.closest_pair is None else f' (robots {_ids(h.closest_pair)})'
    text = f'closest approach {h.min_distance:.3g} m{pair}'
    if h.min_distance < h.contact_distance:
        return Check(ERROR, f'{text} below the contact distance {h.contact_distance:g} m')
    if h.min_distance < th.proximity_warn * h.contact_distance:
        return Check(WARN, f'{text} within {th.proximity_warn:g} x the contact distance')
    return Check(OK)


def status_of(
    name: str,
    hardware_id: str,
    checks: Sequence[Check],
    values: Sequence[tuple[str, str]],
    idle: bool = False,
) -> DiagnosticStatus:
    """A DiagnosticStatus: the worst level of ``checks``, their texts, the key-values."""
    level = max((c.level for c in checks), default=OK)
    texts = [c.message for c in checks if c.level > OK and c.message]
    message = '; '.join(texts) if texts else ('idle' if idle else 'OK')
    return DiagnosticStatus(
        level=bytes([level]),
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=k, value=v) for k, v in values],
    )


def _number(value: float) -> str:
    return f'{value:.6g}'


def _record_values(record: object, units: dict[str, str]) -> list[tuple[str, str]]:
    """Every field of a health record as (key [unit], text)."""
    out = []
    for f in fields(record):  # type: ignore[arg-type]
        value = getattr(record, f.name)
        if isinstance(value, tuple) or value is None:
            text = _ids(value or ())
        elif isinstance(value, float):
            text = _number(value)
        else:
            text = str(value)
        unit = units.get(f.name)
        out.append((f'{f.name} [{unit}]' if unit else f.name, text))
    return out


_SIM_UNITS = {
    'sim_time': 's',
    'window': 's',
    'target_rate': '1/s',
    'min_distance': 'm',
    'contact_distance': 'm',
    'waiting_time': 's',
}
_CONTROLLER_UNITS = {'sim_time': 's', 'window': 's', 'target_rate': '1/s'}


def simulator_status(
    h: SimulatorHealth,
    th: Thresholds = Thresholds(),  # noqa: B008 (frozen)
    stack_ns: str = '/',
) -> DiagnosticStatus:
    """The simulator's status for one window (checks: the module docstring's table)."""
    checks = [
        rate_check(h.steps, h.step_rate, h.target_rate, th),
        miss_check(h.deadline_misses, h.robot_steps, th),
        proximity_check(h, th),
    ]
    if h.stopped_robots:
        checks.append(Check(WARN, f'robots {_ids(h.stopped_robots)} stopped (no command)'))
    if h.waiting_for and h.waiting_time >= th.wait_warn:
        checks.append(
            Check(
                WARN,
                f'waiting {h.waiting_time:.1f} s for the commands of robots {_ids(h.waiting_for)}',
            )
        )
    if h.saturated_steps:
        checks.append(
            Check(
                WARN,
                f'commands outside the limits of robots {_ids(h.saturated_robots)} saturated '
                f'by the simulator ({h.saturated_steps} of {h.robot_steps} robot-steps)',
            )
        )
    if h.stray_messages:
        checks.append(Check(WARN, f'{h.stray_messages} StepCommands of another run ignored'))
    values = [('step_rate [1/s]', _number(h.step_rate)), *_record_values(h, _SIM_UNITS)]
    return status_of(
        component_name('simulator', stack_ns), 'simulator', checks, values, h.steps == 0
    )


def controller_status(
    h: ControllerHealth,
    th: Thresholds = Thresholds(),  # noqa: B008 (frozen)
    stack_ns: str = '/',
) -> DiagnosticStatus:
    """Robot ``h.robot_id``'s controller status for one window (see the module docstring)."""
    checks = [
        rate_check(h.steps, h.step_rate, h.target_rate, th),
        miss_check(h.deadline_misses, h.steps, th),
    ]
    if h.neighbours and h.steps and h.missing_steps >= h.steps:
        checks.append(
            Check(ERROR, f'neighbours {_ids(h.missing_now) or "?"} missing at every step')
        )
    elif h.missing_now or h.missing_steps:
        now = f' (now: {_ids(h.missing_now)})' if h.missing_now else ''
        checks.append(
            Check(
                WARN, f'a neighbour missing or stale at {h.missing_steps} of {h.steps} steps{now}'
            )
        )
    if h.steps and h.saturated_steps / h.steps >= th.saturation_warn:
        checks.append(Check(WARN, f'saturated at {h.saturated_steps} of {h.steps} steps'))
    if h.rejected_messages or h.stray_messages:
        checks.append(
            Check(
                WARN,
                f'{h.rejected_messages} neighbour messages rejected, {h.stray_messages} of '
                'another run ignored',
            )
        )
    if h.fallback_steps:
        checks.append(
            Check(WARN, f'safety filter braked at {h.fallback_steps} of {h.steps} steps')
        )
    robot = f'robot{int(h.robot_id)}'
    values = [('step_rate [1/s]', _number(h.step_rate)), *_record_values(h, _CONTROLLER_UNITS)]
    return status_of(
        component_name(f'{robot}/controller', stack_ns), robot, checks, values, h.steps == 0
    )


def diagnostic_array(statuses: Iterable[DiagnosticStatus], t_ns: int) -> DiagnosticArray:
    """The /diagnostics message of ``statuses``, stamped ``t_ns`` (sim time) [ns]."""
    msg = DiagnosticArray(status=list(statuses))
    msg.header.stamp = time_msg(t_ns)
    return msg
