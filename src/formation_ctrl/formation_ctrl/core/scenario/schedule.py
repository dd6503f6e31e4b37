"""The formation schedule: which configuration every robot runs at every control step.

A :class:`FormationSchedule` holds a scenario and its changes (the scheduled ``changes`` of
the file, plus any accepted at run time) and answers, for every node alike:

* :meth:`~FormationSchedule.configuration` (step k): the fleet's configuration in effect, a
  :class:`~formation_ctrl.core.scenario.model.Scenario` (the scenario itself before the first
  change);
* :meth:`~FormationSchedule.robot_configuration` (robot i, step k): what robot i's controller
  uses at step k (gains, couplings, offset, heading track, law);
* :meth:`~FormationSchedule.neighbours` (robot i, step k),
  :meth:`~FormationSchedule.all_neighbours` (i: every neighbour of any configuration: what to
  subscribe to) and
  :meth:`~FormationSchedule.next_change_step` (k: the first change step after k).

**Validation.** Each changed configuration is checked like a whole scenario over its steps to
the end of the run (first_step..K; so a later change may always shorten it): the hypotheses of
the theorems (warnings), the desired trajectories of every robot (speed away from zero, turn
per step, the desired inputs within the limits), the bounded law's a-priori bounds against the
limits, and the period bound with its own gains and edges. Errors name the change (its label
and its step) and the robot or key, e.g. ``x.yaml: changes[1] (from step 2000, t = 10 s):
robots[2] (id 3): desired speed v^d = 0.003 m/s at t = 31.2 s comes within ...``.

**Heading tracks.** A robot whose offset a change leaves alone keeps its heading track object;
a new offset gets a new track from the change's step, on the branch nearest the previous
configuration's desired heading at that step (the desired heading may jump there, as the desired
position does: the change acts on the errors like a perturbation of the desired trajectory).

**Run-time requests.** :func:`request_change` validates a requested change against the
current schedule and the earliest step it can apply at and returns the new schedule, or raises
ScenarioError with the reason (the schedule it was given is immutable: nothing changes).
The accepted change's ``entry`` (canonical JSON, step explicit) is what the other nodes apply
with :meth:`FormationSchedule.with_entry`, so that every node runs the same configurations.
"""

from __future__ import annotations

import bisect
import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from formation_ctrl.core.control_law import Coupling, RobotGains
from formation_ctrl.core.errors import FormationError, ScenarioError
from formation_ctrl.core.laws import ControlLaw
from formation_ctrl.core.scenario.bounds import MAX_CHANGES, MAX_ROBOT_STEPS
from formation_ctrl.core.scenario.changes import (
    FormationChange,
    Structure,
    apply_changes,
    check_structure_size,
    parse_change,
)
from formation_ctrl.core.scenario.checker import Checker
from formation_ctrl.core.scenario.checks import sample_robots
from formation_ctrl.core.scenario.model import Scenario
from formation_ctrl.core.scenario.period import _check_period, period_analysis
from formation_ctrl.core.timebase import step_time
from formation_ctrl.core.trajectory import HeadingTrack, Offset

__all__ = [
    'AcceptedChange',
    'FormationSchedule',
    'RobotConfiguration',
    'request_change',
    'schedule_of',
]


@dataclass(frozen=True, eq=False)
class RobotConfiguration:
    """What robot ``robot_id``'s controller uses from control step ``first_step`` on: its
    ``gains``, its ``couplings`` (the neighbours with a non-zero gain, in edge order), its
    ``offset`` l_i^d(t), its continued desired ``heading`` track and its control ``law``."""

    robot_id: int
    first_step: int
    gains: RobotGains
    couplings: tuple[Coupling, ...]
    offset: Offset
    heading: HeadingTrack
    law: ControlLaw

    @property
    def neighbours(self) -> tuple[int, ...]:
        return tuple(c.neighbour for c in self.couplings)


class AcceptedChange(NamedTuple):
    """A validated run-time change and the schedule that includes it."""

    change: FormationChange
    schedule: FormationSchedule


class FormationSchedule:
    """A scenario with its changes (see the module docstring); immutable.

    ``changes`` default to the scenario's scheduled ones. ``check`` (default: not
    ``scenario.trusted``) runs the full validation of every changed configuration;
    ``check_period=False`` leaves out only their period bound. ``reuse``: an earlier schedule
    of the same scenario whose configurations before the first new change are kept as they are
    (the same objects: a controller given the new schedule sees no change at the steps it has
    computed).
    """

    def __init__(
        self,
        scenario: Scenario,
        changes: Sequence[FormationChange] | None = None,
        *,
        check: bool | None = None,
        check_period: bool = True,
        reuse: FormationSchedule | None = None,
    ) -> None:
        self.scenario = scenario
        self.changes = tuple(scenario.changes if changes is None else changes)
        checking = (not scenario.trusted) if check is None else check
        if len(self.changes) > MAX_CHANGES:
            raise ScenarioError(
                f'{scenario.source}: more than {MAX_CHANGES} formation changes '
                f'({len(self.changes)})'
            )
        check_structure_size(
            Checker(scenario.source),
            len(scenario.robots),
            self.changes,
            scenario.step_count,
            MAX_ROBOT_STEPS,
        )
        kept = 0 if reuse is None else _kept(reuse, self.changes)
        old_structures = () if reuse is None else reuse.structures[:kept]
        old_configurations = () if reuse is None else reuse.configurations[1 : kept + 1]
        done = sum(len(st.labels) for st in old_structures)
        fresh = apply_changes(
            scenario.source,
            old_structures[-1].robots if old_structures else scenario.robots,
            old_structures[-1].edges if old_structures else scenario.edges,
            sorted(self.changes, key=lambda c: c.step)[done:],
            law_kind=scenario.control_law,
            period_ns=scenario.period_ns,
        )
        structures: tuple[Structure, ...] = (*old_structures, *fresh)
        configurations: list[Scenario] = [scenario, *old_configurations]
        for structure in fresh:
            cfg = _configuration(scenario, configurations[-1], structure)
            if checking:
                sample_robots(cfg, range(len(cfg.robots)))
                if check_period:
                    _check_period(cfg, cfg.period_ns, period_analysis(cfg), 'control_rate')
            configurations.append(cfg)
        self.structures: tuple[Structure, ...] = structures
        self.configurations: tuple[Scenario, ...] = tuple(configurations)
        self.steps: tuple[int, ...] = tuple(s.step for s in structures)
        self.warnings: tuple[str, ...] = tuple(w for s in structures for w in s.warnings)

    # -- queries -------------------------------------------------------------------------------

    @property
    def change_times(self) -> tuple[float, ...]:
        """t_k [s] of every change step (ascending)."""
        return tuple(step_time(k, self.scenario.period_ns) for k in self.steps)

    def index(self, step: int) -> int:
        """The index in :attr:`configurations` of the configuration in effect at ``step``."""
        return bisect.bisect_right(self.steps, step)

    def index_at_time(self, t: float) -> int:
        """The configuration in effect at time ``t`` [s] (changes at their step times)."""
        return bisect.bisect_right(self.change_times, t)

    def configuration(self, step: int) -> Scenario:
        """The fleet's configuration in effect at control step ``step``."""
        return self.configurations[self.index(step)]

    def robot_configuration(self, robot_id: int, step: int) -> RobotConfiguration:
        """What robot ``robot_id``'s controller uses at control step ``step``."""
        n = self.index(step)
        return _robot_configuration(
            self.configurations[n], robot_id, self.steps[n - 1] if n else 0
        )

    def robot_configurations(self, robot_id: int) -> tuple[RobotConfiguration, ...]:
        """Robot ``robot_id``'s configurations, one per fleet configuration, in step order
        (the first from step 0)."""
        starts = (0, *self.steps)
        return tuple(
            _robot_configuration(cfg, robot_id, first)
            for cfg, first in zip(self.configurations, starts, strict=True)
        )

    def neighbours(self, robot_id: int, step: int) -> tuple[int, ...]:
        """Robot ``robot_id``'s neighbours (non-zero coupling) at control step ``step``."""
        return _neighbours(self.configuration(step), robot_id)

    def all_neighbours(self, robot_id: int) -> tuple[int, ...]:
        """Every robot that is robot ``robot_id``'s neighbour in some configuration (sorted)."""
        found: set[int] = set()
        for cfg in self.configurations:
            found.update(_neighbours(cfg, robot_id))
        return tuple(sorted(found))

    def next_change_step(self, step: int) -> int | None:
        """The first change step after ``step`` (None: no change after it)."""
        n = bisect.bisect_right(self.steps, step)
        return self.steps[n] if n < len(self.steps) else None

    # -- new changes -----------------------------------------------------------------------------

    def with_change(
        self, change: FormationChange, *, check: bool = True, check_period: bool = True
    ) -> FormationSchedule:
        """A new schedule with ``change`` added after the changes of its step (this one is
        unchanged). ``check=True`` validates every configuration from its step on."""
        return FormationSchedule(
            self.scenario,
            (*self.changes, change),
            check=check,
            check_period=check_period,
            reuse=self,
        )

    def with_entry(
        self, entry: str | Mapping[str, Any], *, check: bool = False, label: str = 'request'
    ) -> FormationSchedule:
        """The schedule with an accepted change applied from its canonical ``entry`` (the JSON
        text of :attr:`FormationChange.entry`, or its mapping): what a node that did not
        validate the request itself does (``check=False``: the validating node did)."""
        data = json.loads(entry) if isinstance(entry, str) else entry
        return self.with_change(self.parse(data, label=label), check=check)

    def parse(
        self,
        request: object,
        *,
        label: str = 'request',
        source: str | None = None,
        default_step: int | None = None,
    ) -> FormationChange:
        """A change entry (a mapping as in ``changes``, key paths from the top) parsed against
        this schedule's scenario (structure only)."""
        sc = self.scenario
        return parse_change(
            Checker(source or f'{sc.source}: {label}'),
            request,
            '',
            label,
            ids=sc.robot_ids,
            period_ns=sc.period_ns,
            duration=sc.duration,
            last_step=sc.step_count,
            default_step=default_step,
        )


def _neighbours(cfg: Scenario, robot_id: int) -> tuple[int, ...]:
    return tuple(c.neighbour for c in cfg.couplings(robot_id) if c.c_x or c.c_y)


def _robot_configuration(cfg: Scenario, robot_id: int, first: int) -> RobotConfiguration:
    spec = cfg.robot(robot_id)
    return RobotConfiguration(
        robot_id,
        first,
        spec.gains,
        tuple(c for c in cfg.couplings(robot_id) if c.c_x or c.c_y),
        spec.offset,
        cfg.heading_track(robot_id),
        spec.law,
    )


def _kept(reuse: FormationSchedule, changes: Sequence[FormationChange]) -> int:
    """How many of ``reuse``'s configurations (after the initial one) ``changes`` leave as they
    are: those whose step's changes, and every earlier one, are the same change objects in the
    same order."""
    old = sorted(reuse.changes, key=lambda c: c.step)
    new = sorted(changes, key=lambda c: c.step)
    kept = 0
    count = 0
    for structure in reuse.structures:
        count += len(structure.labels)
        later = [c for c in new if c.step <= structure.step]
        if len(later) != count or any(a is not b for a, b in zip(old[:count], later, strict=True)):
            break
        kept += 1
    return kept


def _configuration(root: Scenario, before: Scenario, structure: Structure) -> Scenario:
    """The Scenario of a changed configuration (continuing ``before``)."""
    return dataclasses.replace(
        before,
        robots=structure.robots,
        edges=structure.edges,
        source=f'{root.source}: {structure.where(root.period_ns)}',
        warnings=structure.warnings,
        changes=(),
        first_step=structure.step,
        previous=before,
    )


def schedule_of(scenario: Scenario) -> FormationSchedule:
    """The schedule of a scenario's own ``changes`` (built once, then cached; validated in
    full unless the scenario was loaded trusted)."""
    cached = scenario._cache.get('schedule')
    if not isinstance(cached, FormationSchedule):
        cached = FormationSchedule(scenario)
        scenario._cache['schedule'] = cached
    return cached


def request_change(
    schedule: FormationSchedule,
    request: object,
    earliest_step: int,
    *,
    source: str = 'change request',
    check_period: bool = True,
) -> AcceptedChange:
    """Validate a change requested while running; nothing changes on refusal.

    ``request``: a mapping as a ``changes`` entry (``time`` or ``step`` optional: without
    them the change applies at ``earliest_step``, the first step at which every node can still
    apply it). Refused (ScenarioError naming ``source``, the key and the reason): a malformed
    entry; a time or step before ``earliest_step`` or after the run's last step; a change whose
    structure does not fit the configuration at its step (an edge to cut that is not there, an
    edge to add that is); any configuration from its step on (its own, and those the later
    scheduled changes make on top of it) that fails the checks of a scenario.
    """
    sc = schedule.scenario
    last = sc.step_count
    if not 0 <= earliest_step <= last:
        raise ScenarioError(
            f'{source}: too late: the earliest step the stack can apply a change at is '
            f'{earliest_step}, the run ends at step {last} (t = {sc.duration:g} s)'
        )
    change = schedule.parse(request, source=source, default_step=earliest_step)
    if change.step < earliest_step:
        raise ScenarioError(
            f'{source}: step {change.step} (t = {change.time:g} s) is before the earliest step '
            f'the stack can still apply a change at, {earliest_step} (t = '
            f'{step_time(earliest_step, sc.period_ns):g} s)'
        )
    try:
        accepted = schedule.with_change(change, check=True, check_period=check_period)
    except ScenarioError as exc:
        raise ScenarioError(f'{source}: refused: {exc}') from exc
    except FormationError as exc:
        raise ScenarioError(f'{source}: refused: {exc}') from exc
    return AcceptedChange(change, accepted)
