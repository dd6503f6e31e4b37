"""The schema of a scenario: the top-level keys, the robots, edges, perturbations, the law and
the limits (the ``safety`` and ``changes`` keys have modules of their own)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from formation_ctrl.core.control_law import RobotGains
from formation_ctrl.core.expressions import is_real_number
from formation_ctrl.core.laws import LAWS, ControlLaw
from formation_ctrl.core.limits import Limits, Wheels
from formation_ctrl.core.perturbation import MAX_TURN
from formation_ctrl.core.scenario.bounds import (
    FORMAT_VERSION,
    MAX_ANGLE,
    MAX_CONTROL_RATE,
    MAX_COORDINATE,
    MAX_LIMIT,
    MAX_ROBOT_ID,
    MAX_ROBOT_STEPS,
    MAX_ROBOTS,
    MIN_CONTROL_RATE,
    MIN_DESIRED_SPEED,
)
from formation_ctrl.core.scenario.changes import apply_changes, check_structure_size, parse_changes
from formation_ctrl.core.scenario.checker import Checker
from formation_ctrl.core.scenario.checks import sample_robots
from formation_ctrl.core.scenario.files import scenario_digest
from formation_ctrl.core.scenario.grid import grid_count
from formation_ctrl.core.scenario.hypotheses import hypothesis_warnings
from formation_ctrl.core.scenario.model import Edge, Perturbation, RobotSpec, Scenario
from formation_ctrl.core.scenario.period import _check_period, period_analysis
from formation_ctrl.core.scenario.safety import parse_safety, safety_warnings
from formation_ctrl.core.scenario.schedule import FormationSchedule
from formation_ctrl.core.trajectory import Offset, VirtualCentre

__all__ = ['TOP_KEYS', 'parse_scenario']

#: The top-level keys of a scenario.
TOP_KEYS = (
    'format_version',
    'name',
    'description',
    'duration',
    'control_rate',
    'heading_error',
    'min_desired_speed',
    'control_law',
    'limits',
    'safety',
    'virtual_centre',
    'robots',
    'edges',
    'perturbations',
    'changes',
)
_HEADING_POLICIES = ('unwrapped', 'wrapped')


def parse_scenario(
    mapping: object,
    source: str,
    *,
    text: str = '',
    check_period: bool = True,
    trusted: bool = False,
    digest: str | None = None,
) -> Scenario:
    """Validate a scenario given as a mapping (e.g. from the safe YAML loader).

    ``source`` names the file in error messages; ``text`` is kept as :attr:`Scenario.text`.
    ``trusted=True`` skips the per-step trajectory checks and the period check (the caller
    vouches that this mapping was validated in full before). Raises :class:`ScenarioError`
    (see the module docstring for what is checked).
    """
    ck = Checker(source)
    top = ck.mapping(mapping, '', TOP_KEYS)
    version = ck.require(top, 'format_version', '')
    if isinstance(version, bool) or not is_real_number(version) or version != FORMAT_VERSION:
        raise ck.fail(
            'format_version', f'unsupported format version (expected {FORMAT_VERSION})', version
        )
    name = ck.string(ck.require(top, 'name', ''), 'name')
    description = ck.string(top.get('description', ''), 'description')
    duration = ck.number(ck.require(top, 'duration', ''), 'duration')
    if duration <= 0.0:
        raise ck.fail('duration', 'duration must be > 0 s', top['duration'])
    rate = ck.number(ck.require(top, 'control_rate', ''), 'control_rate')
    if rate <= 0.0:
        raise ck.fail('control_rate', 'control rate must be > 0 Hz', rate)
    if not MIN_CONTROL_RATE <= rate <= MAX_CONTROL_RATE:
        raise ck.fail(
            'control_rate',
            f'control rate must be within [{MIN_CONTROL_RATE:g}, {MAX_CONTROL_RATE:g}] Hz',
            rate,
        )
    period_ns = round(1e9 / rate)
    policy = top.get('heading_error', 'unwrapped')
    if not isinstance(policy, str) or policy not in _HEADING_POLICIES:
        raise ck.fail('heading_error', f'expected one of {", ".join(_HEADING_POLICIES)}', policy)
    min_speed = ck.number(top.get('min_desired_speed', MIN_DESIRED_SPEED), 'min_desired_speed')
    if not 0.0 < min_speed <= 1e3:
        raise ck.fail('min_desired_speed', 'must be within (0, 1000] m/s', min_speed)

    law_kind, margin = _parse_law(ck, top.get('control_law', 'paper'))
    fleet_limits = _parse_limits(ck, top.get('limits', {}), 'limits', Limits())

    vc_map = ck.mapping(
        ck.require(top, 'virtual_centre', ''), 'virtual_centre', ('variant', 'x', 'y', 'theta')
    )
    variant = ck.string(vc_map.get('variant', ''), 'virtual_centre.variant')
    centre = VirtualCentre(
        *(
            ck.expression(ck.require(vc_map, key, 'virtual_centre'), f'virtual_centre.{key}')
            for key in ('x', 'y', 'theta')
        )
    )

    robots = _parse_robots(ck, ck.require(top, 'robots', ''), law_kind, margin, fleet_limits)
    if duration * rate > MAX_ROBOT_STEPS / len(robots):
        raise ck.fail(
            'duration',
            f'{duration:g} s x {rate:g} Hz x {len(robots)} robots exceeds {MAX_ROBOT_STEPS:.3g} '
            'robot-steps (every robot is checked at every control step)',
            show=False,
        )
    ids = [r.id for r in robots]
    edges = _parse_edges(ck, top.get('edges', []), ids)
    if law_kind == 'bounded':
        for k, e in enumerate(edges):
            if e.c_x != e.c_y:
                raise ck.fail(
                    f'edges[{k}]',
                    f'the bounded law needs isotropic coupling gains c_x = c_y (k_ij), got '
                    f'c_x = {e.c_x:g}, c_y = {e.c_y:g}',
                    show=False,
                )
    perturbations = _parse_perturbations(ck, top.get('perturbations', []), ids, duration)
    period = period_ns * 1e-9
    safety = parse_safety(ck, top['safety'], period) if 'safety' in top else None
    last_step = grid_count(duration, period_ns)
    changes = parse_changes(
        ck,
        top.get('changes', []),
        ids=ids,
        period_ns=period_ns,
        duration=duration,
        last_step=last_step,
    )
    check_structure_size(ck, len(robots), changes, last_step, MAX_ROBOT_STEPS)
    structures = apply_changes(
        source, robots, edges, changes, law_kind=law_kind, period_ns=period_ns
    )
    warnings = hypothesis_warnings(source, robots, edges)
    warnings += tuple(w for s in structures for w in s.warnings)
    if safety is not None:
        warnings += safety_warnings(source, safety, robots)

    scenario = Scenario(
        name=name,
        description=description,
        variant=variant,
        robots=tuple(robots),
        edges=tuple(edges),
        virtual_centre=centre,
        control_rate=rate,
        period_ns=period_ns,
        period=period_ns * 1e-9,
        duration=duration,
        perturbations=tuple(perturbations),
        wrap_heading_error=policy == 'wrapped',
        source=source,
        text=text,
        min_desired_speed=min_speed,
        warnings=warnings,
        digest=(scenario_digest(text) if text else '') if digest is None else digest,
        trusted=trusted,
        safety=safety,
        changes=changes,
    )
    if not trusted:
        sample_robots(scenario, range(len(robots)))
        if check_period:
            _check_period(scenario, scenario.period_ns, period_analysis(scenario), 'control_rate')
        if changes:
            scenario._cache['schedule'] = FormationSchedule(
                scenario, check=True, check_period=check_period
            )
    return scenario


_LAW_KEYS = ('type', 'a')
_LIMIT_KEYS = ('v_max', 'omega_max', 'wheels')
_WHEEL_KEYS = ('radius', 'track_width', 'max_speed')


def _parse_law(ck: Checker, value: object) -> tuple[str, float | None]:
    """``control_law``: a name (``paper``, ``bounded``) or ``{type: NAME, a: MARGIN}``."""
    if isinstance(value, str):
        kind, margin_value = value, None
        path = 'control_law'
    else:
        entry = ck.mapping(value, 'control_law', _LAW_KEYS)
        kind = ck.require(entry, 'type', 'control_law')
        margin_value = entry.get('a')
        path = 'control_law.type'
    if not isinstance(kind, str) or kind not in LAWS:
        raise ck.fail(path, f'expected one of {", ".join(LAWS)}', kind)
    if margin_value is None:
        return kind, None
    if kind != 'bounded':
        raise ck.fail('control_law.a', 'a speed margin is a parameter of the bounded law only')
    return kind, ck.constant(margin_value, 'control_law.a', MAX_LIMIT)


def _parse_limits(ck: Checker, value: object, path: str, base: Limits) -> Limits:
    """A ``limits`` mapping over ``base`` (keys given replace base's, ``wheels`` as a whole)."""
    entry = ck.mapping(value, path, _LIMIT_KEYS)
    v_max, omega_max, wheels = base.v_max, base.omega_max, base.wheels
    if 'v_max' in entry:
        v_max = ck.constant(entry['v_max'], f'{path}.v_max', MAX_LIMIT)
    if 'omega_max' in entry:
        omega_max = ck.constant(entry['omega_max'], f'{path}.omega_max', MAX_LIMIT)
    if 'wheels' in entry:
        wpath = f'{path}.wheels'
        wmap = ck.mapping(entry['wheels'], wpath, _WHEEL_KEYS)
        wheels = Wheels(
            *(
                ck.constant(ck.require(wmap, k, wpath), f'{wpath}.{k}', MAX_LIMIT)
                for k in _WHEEL_KEYS
            )
        )
    return Limits(v_max, omega_max, wheels)


def _parse_robots(
    ck: Checker, value: object, law_kind: str, margin: float | None, fleet_limits: Limits
) -> list[RobotSpec]:
    items = ck.list(value, 'robots')
    if not items:
        raise ck.fail('robots', 'at least one robot is needed', value)
    if len(items) > MAX_ROBOTS:
        raise ck.fail('robots', f'more than {MAX_ROBOTS} robots ({len(items)})', show=False)
    robots: list[RobotSpec] = []
    seen: dict[int, int] = {}
    for k, item in enumerate(items):
        path = f'robots[{k}]'
        entry = ck.mapping(item, path, ('id', 'initial_pose', 'gains', 'offset', 'limits'))
        rid = ck.integer(ck.require(entry, 'id', path), f'{path}.id')
        if not 1 <= rid <= MAX_ROBOT_ID:
            raise ck.fail(
                f'{path}.id', f'robot ids must be integers >= 1 (and <= {MAX_ROBOT_ID})', rid
            )
        if rid in seen:
            raise ck.fail(f'{path}.id', f'duplicate robot id (also robots[{seen[rid]}].id)', rid)
        seen[rid] = k
        pose_value = ck.require(entry, 'initial_pose', path)
        pose_items = ck.list(pose_value, f'{path}.initial_pose')
        if len(pose_items) != 3:
            raise ck.fail(f'{path}.initial_pose', 'expected [x, y, theta]', pose_value)
        extents = (MAX_COORDINATE, MAX_COORDINATE, MAX_ANGLE)
        pose = np.array(
            [
                ck.number(v, f'{path}.initial_pose[{m}]', extents[m])
                for m, v in enumerate(pose_items)
            ]
        )
        pose.setflags(write=False)
        gpath = f'{path}.gains'
        gmap = ck.mapping(
            ck.require(entry, 'gains', path), gpath, ('c_xe', 'c_ye', 'c_theta', 'a')
        )
        gains = RobotGains(
            ck.gain(ck.require(gmap, 'c_xe', gpath), f'{gpath}.c_xe'),
            ck.gain(ck.require(gmap, 'c_ye', gpath), f'{gpath}.c_ye'),
            ck.gain(ck.require(gmap, 'c_theta', gpath), f'{gpath}.c_theta', positive=True),
        )
        law = _robot_law(ck, gmap, gpath, gains, law_kind, margin)
        limits = fleet_limits
        if 'limits' in entry:
            limits = _parse_limits(ck, entry['limits'], f'{path}.limits', fleet_limits)
        opath = f'{path}.offset'
        omap = ck.mapping(ck.require(entry, 'offset', path), opath, ('x', 'y'))
        offset = Offset(
            ck.expression(ck.require(omap, 'x', opath), f'{opath}.x'),
            ck.expression(ck.require(omap, 'y', opath), f'{opath}.y'),
        )
        robots.append(RobotSpec(rid, pose, gains, offset, limits, law))
    return robots


def _robot_law(
    ck: Checker,
    gmap: Mapping[Any, Any],
    gpath: str,
    gains: RobotGains,
    law_kind: str,
    margin: float | None,
) -> ControlLaw:
    """The robot's :class:`ControlLaw` (its ``gains.a`` over ``control_law.a``)."""
    if law_kind != 'bounded':
        if 'a' in gmap:
            raise ck.fail(
                f'{gpath}.a',
                'a speed margin is a parameter of the bounded law only (set '
                'control_law: {type: bounded, a: ...})',
            )
        return ControlLaw()
    if gains.c_xe != gains.c_ye:
        raise ck.fail(
            gpath,
            f'the bounded law needs isotropic tracking gains c_xe = c_ye (k_i), got c_xe = '
            f'{gains.c_xe:g}, c_ye = {gains.c_ye:g}',
            show=False,
        )
    if 'a' in gmap:
        margin = ck.constant(gmap['a'], f'{gpath}.a', MAX_LIMIT)
    if margin is None:
        raise ck.fail(
            f'{gpath}.a',
            'the bounded law needs a speed margin a [m/s]: control_law: {type: bounded, a: ...} '
            'or gains.a per robot',
            show=False,
        )
    return ControlLaw('bounded', margin)


def _parse_edges(ck: Checker, value: object, ids: list[int]) -> list[Edge]:
    edges: list[Edge] = []
    known = set(ids)
    first: dict[frozenset[int], tuple[int, Edge]] = {}
    for k, item in enumerate(ck.list(value, 'edges')):
        path = f'edges[{k}]'
        edge = ck.edge(item, path, known)
        i, j = edge.i, edge.j
        key = frozenset((i, j))
        if key in first:
            m, old = first[key]
            if (old.c_x, old.c_y) != (edge.c_x, edge.c_y):
                raise ck.fail(
                    path,
                    f'asymmetric gains: C_{i}{j} = diag({edge.c_x}, {edge.c_y}) but edges[{m}] '
                    f'gives C_{old.i}{old.j} = diag({old.c_x}, {old.c_y}); the law needs '
                    'C_ij = C_ji',
                    item['between'],
                )
            continue
        first[key] = (k, edge)
        edges.append(edge)
    return edges


def _parse_perturbations(
    ck: Checker, value: object, ids: list[int], duration: float
) -> list[Perturbation]:
    out: list[Perturbation] = []
    known = set(ids)
    for k, item in enumerate(ck.list(value, 'perturbations')):
        path = f'perturbations[{k}]'
        entry = ck.mapping(item, path, ('time', 'robot', 'dx', 'dy', 'dtheta'))
        time = ck.number(ck.require(entry, 'time', path), f'{path}.time')
        if not 0.0 <= time <= duration:
            raise ck.fail(
                f'{path}.time', f'time must be within [0, duration = {duration}] s', time
            )
        robot = ck.integer(ck.require(entry, 'robot', path), f'{path}.robot')
        if robot not in known:
            raise ck.fail(f'{path}.robot', 'unknown robot id', robot)
        dx, dy, dtheta = (
            ck.number(entry.get(key, 0.0), f'{path}.{key}', limit)
            for key, limit in (
                ('dx', MAX_COORDINATE),
                ('dy', MAX_COORDINATE),
                ('dtheta', MAX_TURN),  # below half a turn: core.perturbation
            )
        )
        out.append(Perturbation(time, robot, dx, dy, dtheta))
    return sorted(out, key=lambda p: p.time)
