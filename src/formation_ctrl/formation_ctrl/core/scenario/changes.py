"""Formation changes while running: the ``changes`` entries of a scenario, and run-time requests.

An entry changes the formation offsets, gains and communication graph from one control step
on::

    changes:
      - time: 20                       # or step: 4000 (exactly one of the two)
        offsets: {3: {x: 0.0, y: -1}}  # robot id -> new l_i^d (x and/or y; expressions allowed)
        gains: {3: {c_xe: 2, c_ye: 2}} # robot id -> gains, key by key (c_xe, c_ye, c_theta; a
                                       #   for the bounded law)
        edges:
          cut: [[1, 2]]                # existing edges removed
          set: [{between: [2, 3], c_x: 1, c_y: 1}]   # existing edges given new gains
          add: [{between: [1, 3], c_x: 1, c_y: 1}]   # new edges

**When.** A change takes effect at the first control step k with t_k >= ``time`` (the rule of
perturbations), or at ``step``; from that step on every controller and the reference simulator
use the changed configuration (its gains, couplings, offsets, desired trajectories). Entries
apply in step order; entries of the same step in the order given (a run-time request after the
scheduled entries of its step). Within an entry: ``cut``, then ``set``, then ``add`` (cutting
and adding the same pair replaces the edge), then gains and offsets.

**What a change is checked against.** Here, the structure: known robots, an edge to cut or set
must exist at that step, an edge to add must not, gains >= 0 with c_theta > 0, the bounded law's
isotropic gains, something must change. The configuration it makes is then checked like a
whole scenario from its step to the end of the run (:mod:`formation_ctrl.core.scenario.schedule`).
Every error names the entry (``changes[2].edges.cut[0]`` or the request's key) and why.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

from formation_ctrl.core.control_law import RobotGains
from formation_ctrl.core.expressions import TimeFunction
from formation_ctrl.core.laws import ControlLaw
from formation_ctrl.core.scenario.bounds import MAX_CHANGES, MAX_LIMIT
from formation_ctrl.core.scenario.checker import Checker, join
from formation_ctrl.core.scenario.grid import step_at_or_after
from formation_ctrl.core.scenario.hypotheses import hypothesis_warnings
from formation_ctrl.core.scenario.model import Edge, RobotSpec
from formation_ctrl.core.timebase import step_time
from formation_ctrl.core.trajectory import Offset

__all__ = [
    'CHANGE_KEYS',
    'FormationChange',
    'GainUpdate',
    'OffsetUpdate',
    'Structure',
    'apply_changes',
    'check_structure_size',
    'parse_change',
    'parse_changes',
]

#: The keys of a change entry.
CHANGE_KEYS = ('time', 'step', 'offsets', 'gains', 'edges')
_EDGE_KEYS = ('cut', 'set', 'add')
_GAIN_KEYS = ('c_xe', 'c_ye', 'c_theta', 'a')


@dataclass(frozen=True)
class GainUpdate:
    """New gains of robot ``robot``, key by key: ``values`` pairs (key, value) of c_xe, c_ye,
    c_theta [1/s] and the bounded law's a [m/s]."""

    robot: int
    values: tuple[tuple[str, float], ...]


@dataclass(frozen=True, eq=False)
class OffsetUpdate:
    """A new formation offset of robot ``robot``: x(t) and/or y(t) [m; VC frame] (None: kept)."""

    robot: int
    x: TimeFunction | None
    y: TimeFunction | None


@dataclass(frozen=True, eq=False)
class FormationChange:
    """One change (see the module docstring).

    ``label`` names it in messages (``changes[2]``, or ``request``); ``path`` is the key path
    of its entry ('' for a request); ``step`` the control step it takes effect at and ``time``
    [s] that step's time; ``cut`` pairs (i, j) and ``set``/``add`` edges with their gains;
    ``entry`` its canonical JSON text, with the step explicit (what every node of a stack
    parses to apply the same change: :meth:`FormationSchedule.with_entry`).
    """

    label: str
    path: str
    step: int
    time: float
    offsets: tuple[OffsetUpdate, ...]
    gains: tuple[GainUpdate, ...]
    cut: tuple[tuple[int, int], ...]
    set: tuple[Edge, ...]
    add: tuple[Edge, ...]
    entry: str


@dataclass(frozen=True, eq=False)
class Structure:
    """A configuration as the changes make it: from ``step`` on, ``robots`` and ``edges``;
    ``labels`` the changes applied at that step; ``warnings`` its lost hypotheses."""

    step: int
    labels: tuple[str, ...]
    robots: tuple[RobotSpec, ...]
    edges: tuple[Edge, ...]
    warnings: tuple[str, ...]

    def where(self, period_ns: int) -> str:
        """``changes[1], changes[2] (from step 4000, t = 20 s)``."""
        t = step_time(self.step, period_ns)
        return f'{", ".join(self.labels)} (from step {self.step}, t = {t:g} s)'


def _robot_key(ck: Checker, key: object, path: str, known: frozenset[int]) -> int:
    """A robot id used as a mapping key (an integer, or its digits as text)."""
    value: object = key
    if isinstance(key, str) and key.strip().lstrip('+').isdigit():
        value = int(key)
    rid = ck.integer(value, path)
    if rid not in known:
        raise ck.fail(path, 'unknown robot id', key)
    return rid


def _by_robot(ck: Checker, value: object, path: str) -> Mapping[Any, Any]:
    """A mapping keyed by robot id (the keys are checked by :func:`_robot_key`)."""
    if not isinstance(value, Mapping):
        raise ck.fail(path, 'expected a mapping of robot ids', value)
    if not value:
        raise ck.fail(path, 'empty (leave the key out)', value)
    return value


def _jsonable(value: object) -> object:
    """A validated scalar (a number or an expression string) as JSON takes it."""
    if isinstance(value, int | float | str):
        return value
    return float(cast(float, value))


def parse_change(
    ck: Checker,
    value: object,
    path: str,
    label: str,
    *,
    ids: Sequence[int],
    period_ns: int,
    duration: float,
    last_step: int,
    default_step: int | None = None,
) -> FormationChange:
    """One change entry at key path ``path`` ('' for a request), named ``label`` in messages.

    Without ``time`` or ``step`` the change applies at ``default_step`` (a request's earliest
    step; a scenario entry needs one of them). Only the structure is checked here (see the
    module docstring).
    """
    entry = ck.mapping(value, path or '', CHANGE_KEYS)
    known = frozenset(ids)
    canonical: dict[str, Any] = {}
    if 'time' in entry and 'step' in entry:
        raise ck.fail(path, 'give the time or the step of a change, not both', show=False)
    if 'time' in entry:
        time = ck.number(entry['time'], join(path, 'time'))
        if not 0.0 <= time <= duration:
            raise ck.fail(
                join(path, 'time'), f'time must be within [0, duration = {duration:g}] s', time
            )
        step = step_at_or_after(time, period_ns)
    elif 'step' in entry:
        step = ck.integer(entry['step'], join(path, 'step'))
        if not 0 <= step <= last_step:
            raise ck.fail(
                join(path, 'step'), f'step must be within [0, {last_step}] (the run)', step
            )
    elif default_step is not None:
        step = default_step
    else:
        raise ck.fail(join(path, 'time'), 'missing: a change needs a time or a step', show=False)
    canonical['step'] = step

    offsets: list[OffsetUpdate] = []
    if 'offsets' in entry:
        opath = join(path, 'offsets')
        omap = _by_robot(ck, entry['offsets'], opath)
        shown: dict[str, Any] = {}
        for key, item in omap.items():
            rpath = f'{opath}.{key}'
            rid = _robot_key(ck, key, rpath, known)
            one = ck.mapping(item, rpath, ('x', 'y'))
            if not one:
                raise ck.fail(rpath, 'give x and/or y of the new offset', item)
            parts = {k: ck.expression(one[k], f'{rpath}.{k}') for k in ('x', 'y') if k in one}
            offsets.append(OffsetUpdate(rid, parts.get('x'), parts.get('y')))
            shown[str(rid)] = {k: _jsonable(one[k]) for k in ('x', 'y') if k in one}
        canonical['offsets'] = shown

    gains: list[GainUpdate] = []
    if 'gains' in entry:
        gpath = join(path, 'gains')
        gmap = _by_robot(ck, entry['gains'], gpath)
        shown = {}
        for key, item in gmap.items():
            rpath = f'{gpath}.{key}'
            rid = _robot_key(ck, key, rpath, known)
            one = ck.mapping(item, rpath, _GAIN_KEYS)
            if not one:
                raise ck.fail(rpath, f'give at least one of {", ".join(_GAIN_KEYS)}', item)
            values = []
            for k in _GAIN_KEYS:
                if k not in one:
                    continue
                kpath = f'{rpath}.{k}'
                if k == 'a':
                    values.append((k, ck.constant(one[k], kpath, MAX_LIMIT)))
                else:
                    values.append((k, ck.gain(one[k], kpath, positive=k == 'c_theta')))
            gains.append(GainUpdate(rid, tuple(values)))
            shown[str(rid)] = dict(values)
        canonical['gains'] = shown

    cut: list[tuple[int, int]] = []
    set_: list[Edge] = []
    add: list[Edge] = []
    if 'edges' in entry:
        epath = join(path, 'edges')
        emap = ck.mapping(entry['edges'], epath, _EDGE_KEYS)
        shown = {}
        for m, item in enumerate(ck.list(emap.get('cut', []), f'{epath}.cut')):
            cut.append(ck.pair(item, f'{epath}.cut[{m}]', known))
        for key, out in (('set', set_), ('add', add)):
            for m, item in enumerate(ck.list(emap.get(key, []), f'{epath}.{key}')):
                out.append(ck.edge(item, f'{epath}.{key}[{m}]', known))
        if cut:
            shown['cut'] = [list(p) for p in cut]
        for key, edges in (('set', set_), ('add', add)):
            if edges:
                shown[key] = [{'between': [e.i, e.j], 'c_x': e.c_x, 'c_y': e.c_y} for e in edges]
        canonical['edges'] = shown
    if not (offsets or gains or cut or set_ or add):
        raise ck.fail(path, 'the change changes nothing (give offsets, gains or edges)', value)
    return FormationChange(
        label,
        path,
        step,
        step_time(step, period_ns),
        tuple(offsets),
        tuple(gains),
        tuple(cut),
        tuple(set_),
        tuple(add),
        json.dumps(canonical, sort_keys=True, allow_nan=False),
    )


def parse_changes(
    ck: Checker,
    value: object,
    *,
    ids: Sequence[int],
    period_ns: int,
    duration: float,
    last_step: int,
) -> tuple[FormationChange, ...]:
    """The ``changes`` list of a scenario (at most :data:`MAX_CHANGES` entries)."""
    items = ck.list(value, 'changes')
    if len(items) > MAX_CHANGES:
        raise ck.fail('changes', f'more than {MAX_CHANGES} changes ({len(items)})', show=False)
    return tuple(
        parse_change(
            ck,
            item,
            f'changes[{k}]',
            f'changes[{k}]',
            ids=ids,
            period_ns=period_ns,
            duration=duration,
            last_step=last_step,
        )
        for k, item in enumerate(items)
    )


def _edge_text(edges: Sequence[Edge]) -> str:
    return ', '.join(f'{e.i}-{e.j}' for e in edges[:12]) or 'none'


def _apply_one(
    ck: Checker,
    robots: list[RobotSpec],
    edges: list[Edge],
    change: FormationChange,
    law_kind: str,
    period_ns: int,
) -> None:
    """Apply ``change`` to ``robots`` and ``edges`` in place (errors name the key)."""
    at = f'at step {change.step} (t = {step_time(change.step, period_ns):g} s)'
    epath = join(change.path, 'edges')

    def find(i: int, j: int) -> int | None:
        for n, e in enumerate(edges):
            if {e.i, e.j} == {i, j}:
                return n
        return None

    for m, (i, j) in enumerate(change.cut):
        n = find(i, j)
        if n is None:
            raise ck.fail(
                f'{epath}.cut[{m}]',
                f'{i}-{j} is not an edge {at} (edges then: {_edge_text(edges)})',
                show=False,
            )
        del edges[n]
    for m, e in enumerate(change.set):
        n = find(e.i, e.j)
        if n is None:
            raise ck.fail(
                f'{epath}.set[{m}]',
                f'{e.i}-{e.j} is not an edge {at} (add it instead; edges then: '
                f'{_edge_text(edges)})',
                show=False,
            )
        edges[n] = dataclasses.replace(edges[n], c_x=e.c_x, c_y=e.c_y)
    for m, e in enumerate(change.add):
        if find(e.i, e.j) is not None:
            raise ck.fail(
                f'{epath}.add[{m}]',
                f'{e.i}-{e.j} is already an edge {at} (change its gains with set, or cut it)',
                show=False,
            )
        edges.append(e)
    if law_kind == 'bounded':
        for key, group in (('set', change.set), ('add', change.add)):
            for m, e in enumerate(group):
                if e.c_x != e.c_y:
                    raise ck.fail(
                        f'{epath}.{key}[{m}]',
                        f'the bounded law needs isotropic coupling gains c_x = c_y (k_ij), '
                        f'got c_x = {e.c_x:g}, c_y = {e.c_y:g}',
                        show=False,
                    )
    columns = {r.id: n for n, r in enumerate(robots)}
    for update in change.gains:
        n = columns[update.robot]
        robot = robots[n]
        rpath = f'{join(change.path, "gains")}.{update.robot}'
        values = dict(update.values)
        gains = RobotGains(
            values.get('c_xe', robot.gains.c_xe),
            values.get('c_ye', robot.gains.c_ye),
            values.get('c_theta', robot.gains.c_theta),
        )
        law = robot.law
        if 'a' in values:
            if not law.bounded:
                raise ck.fail(
                    f'{rpath}.a', 'a speed margin is a parameter of the bounded law only'
                )
            law = ControlLaw('bounded', values['a'])
        if law.bounded and gains.c_xe != gains.c_ye:
            raise ck.fail(
                rpath,
                f'the bounded law needs isotropic tracking gains c_xe = c_ye (k_i), got '
                f'c_xe = {gains.c_xe:g}, c_ye = {gains.c_ye:g} {at}',
                show=False,
            )
        robots[n] = dataclasses.replace(robot, gains=gains, law=law)
    for moved in change.offsets:
        n = columns[moved.robot]
        robot = robots[n]
        offset = Offset(
            robot.offset.x if moved.x is None else moved.x,
            robot.offset.y if moved.y is None else moved.y,
        )
        robots[n] = dataclasses.replace(robot, offset=offset)


def apply_changes(
    source: str,
    robots: Sequence[RobotSpec],
    edges: Sequence[Edge],
    changes: Sequence[FormationChange],
    *,
    law_kind: str,
    period_ns: int,
) -> tuple[Structure, ...]:
    """The configurations ``changes`` make from the initial ``robots`` and ``edges``: one per
    distinct step, in step order (entries of a step in the order given).

    A robot a configuration does not change keeps its :class:`RobotSpec` object (and so its
    offset object: its desired heading track continues unchanged). Raises ScenarioError naming
    the entry and the key.
    """
    ck = Checker(source)
    ordered = sorted(changes, key=lambda c: c.step)  # stable: the given order within a step
    out: list[Structure] = []
    current_robots, current_edges = list(robots), list(edges)
    k = 0
    while k < len(ordered):
        step = ordered[k].step
        labels = []
        while k < len(ordered) and ordered[k].step == step:
            _apply_one(ck, current_robots, current_edges, ordered[k], law_kind, period_ns)
            labels.append(ordered[k].label)
            k += 1
        structure = Structure(step, tuple(labels), tuple(current_robots), tuple(current_edges), ())
        where = f'{source}: {structure.where(period_ns)}'
        warnings = hypothesis_warnings(where, structure.robots, structure.edges)
        out.append(dataclasses.replace(structure, warnings=warnings))
    return tuple(out)


def check_structure_size(
    ck: Checker, robots: int, changes: Sequence[FormationChange], last_step: int, limit: int
) -> None:
    """Refuse changes whose heading tracks would hold more than ``limit`` robot-steps."""
    tracks = robots + sum(len(c.offsets) for c in changes)
    if tracks * (last_step + 1) > limit:
        raise ck.fail(
            'changes',
            f'{tracks} heading tracks (the robots and each changed offset) x {last_step + 1} '
            f'steps exceed {limit:.3g} robot-steps',
            show=False,
        )
