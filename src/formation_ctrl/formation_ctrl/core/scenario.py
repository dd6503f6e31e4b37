"""Scenario files (YAML, ``format_version: 1``): loading, validation and the sampled-data bound.

A scenario is validated once, when it is loaded; every problem is a
:class:`~formation_ctrl.core.errors.ScenarioError` whose message names the file, the key path (for
example ``robots[1].gains.c_theta``) and the offending value. Checked:

* structure: ``format_version`` (must be 1), unknown or missing keys, types;
* numbers: finite (no nan/inf), gains c_xe, c_ye, c_x, c_y >= 0 and c_theta > 0;
* robots: unique integer ids >= 1; edges: known robots, no self-loops, symmetric gains (a pair
  listed twice, e.g. [1, 2] and [2, 1], must carry the same gains; an identical repetition is
  merged); perturbations: known robots, times in [0, duration];
* expressions: whitelist only (see :mod:`formation_ctrl.core.expressions`), finite values and
  derivatives on a grid of [0, duration] with step :data:`VALIDATION_STEP`;
* desired trajectories on that grid: desired speed v^d >= :data:`MIN_DESIRED_SPEED` (the
  theorems need v^d bounded away from zero) and the heading-branch condition: the desired
  velocity has a positive component along the virtual-centre heading, so that theta^d (atan2 in
  the VC frame) stays continuous;
* the control period against the gains: ``period <= max_stable_period(scenario)``
  (see :func:`fastest_mode` and :func:`max_stable_period`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from numbers import Integral, Real
from pathlib import Path
from typing import Any, cast

import numpy as np
import yaml
from numpy.typing import NDArray

from formation_ctrl.core.control_law import Coupling, RobotGains, error_jacobian
from formation_ctrl.core.errors import ExpressionError, FormationError, ScenarioError
from formation_ctrl.core.expressions import TimeFunction, is_real_number
from formation_ctrl.core.timebase import step_time
from formation_ctrl.core.trajectory import (
    DesiredState,
    Offset,
    SampledDesired,
    VirtualCentre,
    desired_state,
)
from formation_ctrl.core.trajectory import sample_desired as _sample_desired

__all__ = [
    'FORMAT_VERSION',
    'MIN_DESIRED_SPEED',
    'VALIDATION_STEP',
    'ZERO_MODE_TOLERANCE',
    'Edge',
    'Perturbation',
    'RobotSpec',
    'Scenario',
    'check_period',
    'fastest_mode',
    'load_scenario',
    'max_stable_period',
    'parse_scenario',
]

FORMAT_VERSION = 1
#: Smallest accepted desired speed v_i^d over the run [m/s].
MIN_DESIRED_SPEED = 0.05
#: Time step of the grid on which trajectories are checked [s].
VALIDATION_STEP = 0.01
#: Eigenvalues with |lambda| below this fraction of the fastest mode count as zero modes.
ZERO_MODE_TOLERANCE = 1e-6

_TOP_KEYS = (
    'format_version',
    'name',
    'description',
    'duration',
    'control_rate',
    'heading_error',
    'virtual_centre',
    'robots',
    'edges',
    'perturbations',
)
_HEADING_POLICIES = ('unwrapped', 'wrapped')


@dataclass(frozen=True, eq=False)
class RobotSpec:
    """One robot: id (1..n), ``initial_pose (3,)`` [m, m, rad; world], gains, offset l_i^d."""

    id: int
    initial_pose: NDArray[np.float64]
    gains: RobotGains
    offset: Offset


@dataclass(frozen=True)
class Edge:
    """Undirected communication edge between robots i and j: C_ij = C_ji = diag(c_x, c_y)."""

    i: int
    j: int
    c_x: float
    c_y: float


@dataclass(frozen=True)
class Perturbation:
    """At ``time`` [s] robot ``robot`` is displaced by (dx, dy) [m] and turned by dtheta [rad].

    It acts on the state of the first control step k with t_k >= time, before the control of
    that step is computed (in continuous time: at ``time`` exactly).
    """

    time: float
    robot: int
    dx: float
    dy: float
    dtheta: float


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario. Arrays over robots follow the order of ``robots``."""

    name: str
    description: str
    variant: str
    robots: tuple[RobotSpec, ...]
    edges: tuple[Edge, ...]
    virtual_centre: VirtualCentre
    control_rate: float
    period_ns: int
    period: float
    duration: float
    perturbations: tuple[Perturbation, ...]
    wrap_heading_error: bool
    source: str
    text: str

    @property
    def robot_ids(self) -> tuple[int, ...]:
        """Robot ids in scenario order (column j of every array is ``robot_ids[j]``)."""
        return tuple(r.id for r in self.robots)

    @property
    def gains(self) -> tuple[RobotGains, ...]:
        """Gains of every robot, in scenario order."""
        return tuple(r.gains for r in self.robots)

    @property
    def is_coordination(self) -> bool:
        """True when every C_i^e = 0 (the coordination law (13)-(14))."""
        return all(r.gains.c_xe == 0.0 and r.gains.c_ye == 0.0 for r in self.robots)

    def index(self, robot_id: int) -> int:
        """Column of robot ``robot_id`` in arrays over robots."""
        for k, r in enumerate(self.robots):
            if r.id == robot_id:
                return k
        raise FormationError(f'{self.source}: no robot with id {robot_id!r}')

    def robot(self, robot_id: int) -> RobotSpec:
        """The :class:`RobotSpec` of robot ``robot_id``."""
        return self.robots[self.index(robot_id)]

    def couplings(self, robot_id: int) -> tuple[Coupling, ...]:
        """Couplings of robot ``robot_id`` to its neighbours (every edge that names it)."""
        self.index(robot_id)
        out = []
        for e in self.edges:
            if e.i == robot_id:
                out.append(Coupling(e.j, e.c_x, e.c_y))
            elif e.j == robot_id:
                out.append(Coupling(e.i, e.c_x, e.c_y))
        return tuple(out)

    def components(self) -> list[tuple[int, ...]]:
        """Connected components of the communication graph (edges with C_ij != 0), sorted ids."""
        parent = {r: r for r in self.robot_ids}

        def find(a: int) -> int:
            while parent[a] != a:
                a = parent[a]
            return a

        for e in self.edges:
            if e.c_x != 0.0 or e.c_y != 0.0:
                parent[find(e.i)] = find(e.j)
        groups: dict[int, list[int]] = {}
        for r in self.robot_ids:
            groups.setdefault(find(r), []).append(r)
        return sorted((tuple(sorted(g)) for g in groups.values()), key=lambda g: g[0])

    def desired_state(self, robot_id: int, t: float) -> DesiredState:
        """Desired state of robot ``robot_id`` at time t [s] (exactly the controller's calls)."""
        offset = self.robot(robot_id).offset
        return desired_state(self.virtual_centre.reference(t), *offset.evaluate(t))

    def sample_desired(self, robot_id: int, times: NDArray[np.float64]) -> SampledDesired:
        """Vectorised desired states of robot ``robot_id`` at ``times (K,)`` [s]."""
        return _sample_desired(self.virtual_centre, self.robot(robot_id).offset, times)

    def validation_times(self) -> NDArray[np.float64]:
        """The grid of [0, duration] used by the validation (step VALIDATION_STEP) [s]."""
        count = int(math.floor(self.duration / VALIDATION_STEP + 1e-9))
        times = np.arange(count + 1, dtype=np.float64) * VALIDATION_STEP
        if times[-1] < self.duration:
            times = np.append(times, self.duration)
        return np.asarray(times, dtype=np.float64)

    def perturbation_steps(self, period_ns: int | None = None) -> dict[int, list[Perturbation]]:
        """``{k: [Perturbation, ...]}``: each perturbation at the first step k with t_k >= time.

        ``period_ns`` defaults to the scenario's control period.
        """
        pns = self.period_ns if period_ns is None else int(period_ns)
        out: dict[int, list[Perturbation]] = {}
        for p in self.perturbations:
            k = max(0, math.ceil(p.time * 1e9 / pns) - 1)
            while step_time(k, pns) < p.time:
                k += 1
            out.setdefault(k, []).append(p)
        return out


class _Checker:
    """Builds ScenarioError messages that name the file, the key path and the value."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, why: str, value: object = None, show: bool = True) -> ScenarioError:
        got = f' (got {value!r})' if show else ''
        return ScenarioError(f'{self.source}: {path}: {why}{got}')

    def mapping(self, value: object, path: str, allowed: Sequence[str]) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(path, 'expected a mapping', value)
        for key in value:
            if key not in allowed:
                where = f'{path}.{key}' if path else str(key)
                raise self.fail(where, f'unknown key (allowed: {", ".join(allowed)})', key)
        return value

    def require(self, mapping: Mapping[str, Any], key: str, path: str) -> Any:
        if key not in mapping:
            raise self.fail(_join(path, key), 'missing required key', show=False)
        return mapping[key]

    def number(self, value: object, path: str) -> float:
        if not is_real_number(value):
            raise self.fail(path, 'expected a number', value)
        number = float(cast(Real, value))
        if not math.isfinite(number):
            raise self.fail(path, 'number must be finite', value)
        return number

    def integer(self, value: object, path: str) -> int:
        if is_real_number(value) and isinstance(value, Integral):
            return int(value)
        if is_real_number(value):
            number = float(cast(Real, value))
            if math.isfinite(number) and number == math.floor(number):
                return int(number)
        raise self.fail(path, 'expected an integer', value)

    def gain(self, value: object, path: str, positive: bool = False) -> float:
        number = self.number(value, path)
        if positive and number <= 0.0:
            raise self.fail(path, 'gain must be > 0', value)
        if number < 0.0:
            raise self.fail(path, 'gain must be >= 0', value)
        return number

    def string(self, value: object, path: str) -> str:
        if not isinstance(value, str):
            raise self.fail(path, 'expected a string', value)
        return value

    def list(self, value: object, path: str) -> list[Any]:
        if not isinstance(value, list | tuple):
            raise self.fail(path, 'expected a list', value)
        return list(value)

    def expression(self, value: object, path: str) -> TimeFunction:
        if not (is_real_number(value) or isinstance(value, str)):
            raise self.fail(path, 'expected a number or an expression string', value)
        try:
            return TimeFunction.parse(cast(str | float, value), path)
        except ExpressionError as exc:
            raise ExpressionError(f'{self.source}: {exc}') from exc


def _join(path: str, key: str) -> str:
    return f'{path}.{key}' if path else key


def load_scenario(path: str | Path, *, check_period: bool = True) -> Scenario:
    """Read, parse and validate a scenario YAML file (``yaml.safe_load``).

    ``check_period=False`` skips only the control-period check (for experiments that want to
    run with a too-long period on purpose).
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as exc:
        raise ScenarioError(f'{source}: cannot read scenario ({exc.strerror})') from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f'{source}: invalid YAML ({exc})') from exc
    return parse_scenario(data, source, text=text, check_period=check_period)


def parse_scenario(
    mapping: object, source: str, *, text: str = '', check_period: bool = True
) -> Scenario:
    """Validate a scenario given as a mapping (e.g. from ``yaml.safe_load``).

    ``source`` names the file in error messages; ``text`` is kept as :attr:`Scenario.text`.
    Raises :class:`ScenarioError` (see the module docstring for what is checked).
    """
    ck = _Checker(source)
    top = ck.mapping(mapping, '', _TOP_KEYS)
    version = ck.require(top, 'format_version', '')
    if isinstance(version, bool) or version != FORMAT_VERSION:
        raise ck.fail(
            'format_version', f'unsupported format version (expected {FORMAT_VERSION})', version
        )
    name = ck.string(ck.require(top, 'name', ''), 'name')
    description = ck.string(top.get('description', ''), 'description')
    duration = ck.number(ck.require(top, 'duration', ''), 'duration')
    if duration <= 0.0:
        raise ck.fail('duration', 'duration must be > 0 s', top['duration'])
    rate = ck.number(ck.require(top, 'control_rate', ''), 'control_rate')
    if rate <= 0.0 or round(1e9 / rate) < 1:
        raise ck.fail('control_rate', 'control rate must be > 0 Hz and <= 1e9 Hz', rate)
    period_ns = round(1e9 / rate)
    policy = top.get('heading_error', 'unwrapped')
    if policy not in _HEADING_POLICIES:
        raise ck.fail('heading_error', f'expected one of {", ".join(_HEADING_POLICIES)}', policy)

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

    robots = _parse_robots(ck, ck.require(top, 'robots', ''))
    ids = [r.id for r in robots]
    edges = _parse_edges(ck, top.get('edges', []), ids)
    perturbations = _parse_perturbations(ck, top.get('perturbations', []), ids, duration)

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
    )
    samples = _check_trajectories(scenario)
    if check_period:
        bounds = _bounds(_spectra(scenario, samples))
        _check_period(scenario, scenario.period_ns, bounds, 'control_rate')
    return scenario


def _parse_robots(ck: _Checker, value: object) -> list[RobotSpec]:
    items = ck.list(value, 'robots')
    if not items:
        raise ck.fail('robots', 'at least one robot is needed', value)
    robots: list[RobotSpec] = []
    seen: dict[int, int] = {}
    for k, item in enumerate(items):
        path = f'robots[{k}]'
        entry = ck.mapping(item, path, ('id', 'initial_pose', 'gains', 'offset'))
        rid = ck.integer(ck.require(entry, 'id', path), f'{path}.id')
        if rid < 1:
            raise ck.fail(f'{path}.id', 'robot ids must be integers >= 1', rid)
        if rid in seen:
            raise ck.fail(f'{path}.id', f'duplicate robot id (also robots[{seen[rid]}].id)', rid)
        seen[rid] = k
        pose_value = ck.require(entry, 'initial_pose', path)
        pose_items = ck.list(pose_value, f'{path}.initial_pose')
        if len(pose_items) != 3:
            raise ck.fail(f'{path}.initial_pose', 'expected [x, y, theta]', pose_value)
        pose = np.array(
            [ck.number(v, f'{path}.initial_pose[{m}]') for m, v in enumerate(pose_items)]
        )
        pose.setflags(write=False)
        gpath = f'{path}.gains'
        gmap = ck.mapping(ck.require(entry, 'gains', path), gpath, ('c_xe', 'c_ye', 'c_theta'))
        gains = RobotGains(
            ck.gain(ck.require(gmap, 'c_xe', gpath), f'{gpath}.c_xe'),
            ck.gain(ck.require(gmap, 'c_ye', gpath), f'{gpath}.c_ye'),
            ck.gain(ck.require(gmap, 'c_theta', gpath), f'{gpath}.c_theta', positive=True),
        )
        opath = f'{path}.offset'
        omap = ck.mapping(ck.require(entry, 'offset', path), opath, ('x', 'y'))
        offset = Offset(
            ck.expression(ck.require(omap, 'x', opath), f'{opath}.x'),
            ck.expression(ck.require(omap, 'y', opath), f'{opath}.y'),
        )
        robots.append(RobotSpec(rid, pose, gains, offset))
    return robots


def _parse_edges(ck: _Checker, value: object, ids: list[int]) -> list[Edge]:
    edges: list[Edge] = []
    first: dict[frozenset[int], tuple[int, Edge]] = {}
    for k, item in enumerate(ck.list(value, 'edges')):
        path = f'edges[{k}]'
        entry = ck.mapping(item, path, ('between', 'c_x', 'c_y'))
        pair_value = ck.require(entry, 'between', path)
        pair = ck.list(pair_value, f'{path}.between')
        if len(pair) != 2:
            raise ck.fail(f'{path}.between', 'expected two robot ids [i, j]', pair_value)
        i, j = (ck.integer(v, f'{path}.between[{m}]') for m, v in enumerate(pair))
        for m, rid in enumerate((i, j)):
            if rid not in ids:
                raise ck.fail(f'{path}.between[{m}]', 'unknown robot id', rid)
        if i == j:
            raise ck.fail(
                f'{path}.between', 'self-loop (a robot cannot couple to itself)', pair_value
            )
        edge = Edge(
            i,
            j,
            ck.gain(ck.require(entry, 'c_x', path), f'{path}.c_x'),
            ck.gain(ck.require(entry, 'c_y', path), f'{path}.c_y'),
        )
        key = frozenset((i, j))
        if key in first:
            m, old = first[key]
            if (old.c_x, old.c_y) != (edge.c_x, edge.c_y):
                raise ck.fail(
                    path,
                    f'asymmetric gains: C_{i}{j} = diag({edge.c_x}, {edge.c_y}) but edges[{m}] '
                    f'gives C_{old.i}{old.j} = diag({old.c_x}, {old.c_y}); the law needs '
                    'C_ij = C_ji',
                    pair_value,
                )
            continue
        first[key] = (k, edge)
        edges.append(edge)
    return edges


def _parse_perturbations(
    ck: _Checker, value: object, ids: list[int], duration: float
) -> list[Perturbation]:
    out: list[Perturbation] = []
    for k, item in enumerate(ck.list(value, 'perturbations')):
        path = f'perturbations[{k}]'
        entry = ck.mapping(item, path, ('time', 'robot', 'dx', 'dy', 'dtheta'))
        time = ck.number(ck.require(entry, 'time', path), f'{path}.time')
        if not 0.0 <= time <= duration:
            raise ck.fail(
                f'{path}.time', f'time must be within [0, duration = {duration}] s', time
            )
        robot = ck.integer(ck.require(entry, 'robot', path), f'{path}.robot')
        if robot not in ids:
            raise ck.fail(f'{path}.robot', 'unknown robot id', robot)
        dx, dy, dtheta = (
            ck.number(entry.get(key, 0.0), f'{path}.{key}') for key in ('dx', 'dy', 'dtheta')
        )
        out.append(Perturbation(time, robot, dx, dy, dtheta))
    return sorted(out, key=lambda p: p.time)


def _check_trajectories(scenario: Scenario) -> dict[int, SampledDesired]:
    """Sample every desired trajectory on the validation grid; return the samples by robot."""
    times = scenario.validation_times()
    out: dict[int, SampledDesired] = {}
    for k, robot in enumerate(scenario.robots):
        try:
            samples = scenario.sample_desired(robot.id, times)
        except ExpressionError as exc:
            raise ExpressionError(f'{scenario.source}: {exc}') from exc
        where = f'{scenario.source}: robots[{k}] (id {robot.id})'
        low = int(np.argmin(samples.v))
        if samples.v[low] < MIN_DESIRED_SPEED:
            raise ScenarioError(
                f'{where}: desired speed v^d = {samples.v[low]:.4g} m/s at t = {times[low]:.3f} s '
                f'is below {MIN_DESIRED_SPEED} m/s (the law needs v^d bounded away from zero)'
            )
        back = samples.forward <= 0.0
        if np.any(back):
            m = int(np.argmax(back))
            raise ScenarioError(
                f'{where}: desired velocity points backwards in the virtual-centre frame at '
                f't = {times[m]:.3f} s (angle {samples.relative_heading[m]:.4g} rad from the VC '
                'heading, must stay within (-pi/2, pi/2)); theta^d would jump by 2 pi'
            )
        if not np.all(np.isfinite(samples.omega)):
            m = int(np.argmax(~np.isfinite(samples.omega)))
            raise ScenarioError(f'{where}: desired omega is not finite at t = {times[m]:.3f} s')
        out[robot.id] = samples
    return out


def _spectra(scenario: Scenario, samples: Mapping[int, SampledDesired]) -> NDArray[np.complex128]:
    """Eigenvalues ``(K, 3N)`` of the error Jacobian on the validation grid [1/s]."""
    headings = np.stack([samples[r].theta for r in scenario.robot_ids], axis=-1)  # (K, N)
    speeds = np.stack([samples[r].v for r in scenario.robot_ids], axis=-1)
    worst = np.broadcast_to(speeds.max(axis=0), speeds.shape)
    jac = error_jacobian(
        headings, worst, scenario.gains, scenario.edges, robot_ids=scenario.robot_ids
    )
    return np.asarray(np.linalg.eigvals(jac), dtype=np.complex128)


def _bounds(eigenvalues: NDArray[np.complex128]) -> tuple[float, float]:
    """``(fastest mode [1/s], max stable period [s])`` from eigenvalues of the Jacobian."""
    size = np.abs(eigenvalues)
    rho = float(np.max(size)) if size.size else 0.0
    # Exactly-zero modes (consensus directions of C_i^e = 0, lost tracking axes) are neutral
    # for any period; drop them with a relative tolerance.
    keep = size > ZERO_MODE_TOLERANCE * max(rho, 1.0)
    if not np.any(keep):
        return rho, math.inf
    lam = eigenvalues[keep]
    periods = 2.0 * np.maximum(-lam.real, 0.0) / np.abs(lam) ** 2
    return rho, float(np.min(periods))


def fastest_mode(scenario: Scenario) -> float:
    """Fastest closed-loop mode rho [1/s]: the largest |eigenvalue| of the error Jacobian.

    The closed-loop error dynamics (4), (7), (8) are linearised about zero error along the
    desired trajectory (:func:`~formation_ctrl.core.control_law.error_jacobian`: desired
    headings at each time, each robot's worst-case (largest) v^d over the run) on the validation
    grid of [0, duration]; rho is the largest |eigenvalue| over the grid.
    """
    return _bounds(_spectra(scenario, _check_trajectories(scenario)))[0]


def max_stable_period(scenario: Scenario) -> float:
    """Longest control period [s] for which the sampled linearised loop stays stable.

    Under a zero-order hold, a mode lambda of the continuous loop becomes (to first order in
    the period T) the discrete mode 1 + T lambda, which is stable iff |1 + T lambda| < 1, i.e.
    T < 2 |Re lambda| / |lambda|^2 (= 2 / |lambda| for a real mode). The bound is the smallest
    of these over all modes of the Jacobian (as in :func:`fastest_mode`) on the validation
    grid; zero modes are ignored. A period T is accepted iff T * rho_s <= 1 with
    rho_s = 1 / max_stable_period (the sampled-data rate; rho_s = rho / 2 for a real mode).
    """
    return _bounds(_spectra(scenario, _check_trajectories(scenario)))[1]


def _check_period(
    scenario: Scenario, period_ns: int, bounds: tuple[float, float], where: str
) -> None:
    rho, limit = bounds
    period = period_ns * 1e-9
    if period > limit:
        raise ScenarioError(
            f'{scenario.source}: {where}: control period {period * 1e3:.4g} ms is too long for '
            f'the gains: max stable period {limit * 1e3:.4g} ms (period * rho_s = '
            f'{period / limit:.3g} > 1; fastest closed-loop mode rho = {rho:.4g} 1/s)'
        )


def check_period(scenario: Scenario, period_ns: int | None = None) -> None:
    """Raise ScenarioError if ``period_ns`` (default: the scenario's) exceeds the bound.

    The bound is :func:`max_stable_period`.
    """
    pns = scenario.period_ns if period_ns is None else int(period_ns)
    bounds = _bounds(_spectra(scenario, _check_trajectories(scenario)))
    _check_period(scenario, pns, bounds, 'period')
