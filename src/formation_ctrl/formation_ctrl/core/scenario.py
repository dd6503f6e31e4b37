"""Scenario files (YAML, ``format_version: 1``): loading, validation and the sampled-data bound.

A scenario is validated when it is loaded; every problem is a
:class:`~formation_ctrl.core.errors.ScenarioError` whose message names the file, the key path
(for example ``robots[1].gains.c_theta``) and the offending value, shortened by
:func:`~formation_ctrl.core.errors.shorten` (never the whole value). Nothing else escapes: no
traceback, no hang, bounded memory. Checked:

* the file: a regular file (not a device or a pipe) of at most :data:`MAX_FILE_BYTES`, UTF-8;
* the YAML, before anything is built: at most :data:`MAX_YAML_DEPTH` levels of nesting and
  :data:`MAX_YAML_NODES` nodes counted with every alias expanded (an alias bomb is refused in
  time linear in the text), no alias of a node that contains it;
* structure: ``format_version`` (must be 1), unknown or missing keys, types (a bool is not a
  number);
* numbers: finite and within the limits below; gains c_xe, c_ye, c_x, c_y >= 0, c_theta > 0,
  all <= :data:`MAX_GAIN`;
* robots: at most :data:`MAX_ROBOTS`, unique integer ids in [1, :data:`MAX_ROBOT_ID`]; edges:
  known robots, no self-loops, symmetric gains (a pair listed twice, e.g. [1, 2] and [2, 1],
  must carry the same gains; an identical repetition is merged); perturbations: known robots,
  times in [0, duration];
* expressions: whitelist, size, depth and smoothness (see :mod:`formation_ctrl.core.expressions`);
* desired trajectories at every control step t_k of [0, duration] (the times a lockstep
  controller and the sampled reference evaluate): finite values within the limits, the desired
  speed v_i^d away from zero (see :func:`_speed_floor` for the check between steps), and a
  desired heading that turns by less than :data:`MAX_TURN_PER_STEP` per control step (so that
  the :class:`~formation_ctrl.core.trajectory.HeadingTrack` continues it without jumps);
* the control period against the gains: ``period <= max_stable_period(scenario)``
  (see :func:`fastest_mode`, :func:`max_stable_period` and :data:`HEADING_STEP`);
* robot limits (``limits``, fleet-wide, and ``robots[k].limits``, key by key over it; see
  :mod:`formation_ctrl.core.limits`): positive numbers or constant expressions; at every
  control step the desired inputs alone must be feasible (|v^d| <= v_max, |omega^d| <=
  omega_max, |v^d| + (b/2)|omega^d| <= r w_max), whatever the law; the error names the robot,
  the time and the value;
* the control law (``control_law: paper`` or ``{type: bounded, a: ...}``, per-robot
  ``robots[k].gains.a``; :mod:`formation_ctrl.core.laws`): the bounded law needs isotropic gains
  (c_xe = c_ye, c_x = c_y) and a > 0, and its a-priori bounds
  (:func:`~formation_ctrl.core.bounded_law.a_priori_bounds`) must fit inside the robot's
  limits; the error says which bound exceeds which limit by how much.

Gains outside the hypotheses of Theorems 3.1 and 3.2 load, with a warning in
:attr:`Scenario.warnings` that says which hypothesis is lost and what the paper's proof still
guarantees (:func:`hypothesis_warnings`); the loader never prints.

Validated once: :func:`scenario_digest` hashes a file's text; ``load_scenario(path,
trusted_digest=d)`` with the digest of the same text (computed by whoever validated it in full,
e.g. the launcher) still parses and type-checks everything (so a changed file is never
trusted) but skips the per-step trajectory checks and the period bound. Heading tracks are then
built on first use, for the robots that use them.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import hmac
import math
import os
import re
import stat
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from numbers import Integral, Real
from pathlib import Path
from typing import Any, cast

import numpy as np
import yaml
from numpy.typing import NDArray

from formation_ctrl.core.bounded_law import APrioriBounds, a_priori_bounds, gradient_bound
from formation_ctrl.core.control_law import Coupling, RobotGains, error_jacobian
from formation_ctrl.core.errors import ExpressionError, FormationError, ScenarioError, shorten
from formation_ctrl.core.expressions import TimeFunction, is_real_number
from formation_ctrl.core.laws import LAWS, ControlLaw
from formation_ctrl.core.limits import FleetLimits, Limits, Wheels
from formation_ctrl.core.timebase import step_time
from formation_ctrl.core.trajectory import (
    DesiredState,
    HeadingTrack,
    Offset,
    SampledDesired,
    VirtualCentre,
    desired_state,
    sample_centre,
    unwrap_from,
)
from formation_ctrl.core.trajectory import sample_desired as _sample_desired

__all__ = [
    'FORMAT_VERSION',
    'HEADING_STEP',
    'MAX_ANGLE',
    'MAX_CONTROL_RATE',
    'MAX_COORDINATE',
    'MAX_DERIVATIVE',
    'MAX_FILE_BYTES',
    'MAX_GAIN',
    'MAX_ROBOTS',
    'MAX_ROBOT_ID',
    'MAX_ROBOT_STEPS',
    'MAX_TURN_PER_STEP',
    'MAX_YAML_DEPTH',
    'MAX_YAML_NODES',
    'MIN_CONTROL_RATE',
    'MIN_DESIRED_SPEED',
    'VALIDATOR_VERSION',
    'ZERO_MODE_TOLERANCE',
    'Edge',
    'PeriodAnalysis',
    'Perturbation',
    'RobotSpec',
    'Scenario',
    'check_period',
    'fastest_mode',
    'hypothesis_warnings',
    'load_scenario',
    'max_stable_period',
    'parse_scenario',
    'period_analysis',
    'read_scenario_text',
    'scenario_digest',
]

FORMAT_VERSION = 1
#: Changes whenever the checks change, so a digest from an older validator is not trusted.
VALIDATOR_VERSION = 'formation_ctrl-scenario-3'
#: Default of the scenario key ``min_desired_speed`` [m/s]: the smallest desired speed v_i^d
#: accepted anywhere in the run. The theorems need v^d bounded away from zero; any positive
#: floor satisfies them, so the default only refuses trajectories that (nearly) stop, where
#: the heading is undefined and omega^d = |p' x p''| / |p'|^2 grows without bound. 1 cm/s
#: accepts the slow cases (a 3 cm/s line, a formation spinning in place) and is well below
#: every paper case (0.35-0.44 m/s).
MIN_DESIRED_SPEED = 0.01
#: Eigenvalues with |lambda| below this fraction of the fastest mode count as zero modes.
ZERO_MODE_TOLERANCE = 1e-6
#: Largest turn of the desired heading within one control step [rad] (pi/4, half of what the
#: heading track tolerates).
MAX_TURN_PER_STEP = math.pi / 4
#: Spacing of the heading configurations at which the period bound is evaluated [rad]
#: (see :func:`period_analysis`).
HEADING_STEP = 0.05
#: Around the worst of those configurations the spacing is HEADING_STEP / REFINE.
REFINE = 10
#: Budget of the period bound: at most about MAX_SPECTRUM_WORK / (3N)^3 spectra (at least 64)
#: per pass (about 2 s); a scenario whose headings need more gets a coarser spacing.
MAX_SPECTRUM_WORK = 3e9

#: Largest scenario file [bytes] (a 100-robot file is about 25 kB).
MAX_FILE_BYTES = 2 * 1024 * 1024
#: Deepest YAML nesting [levels] (a scenario needs 4).
MAX_YAML_DEPTH = 32
#: Most YAML nodes, every alias expanded (a 100-robot file has about 3000).
MAX_YAML_NODES = 200_000
#: Most robots (the period bound costs one (3N)^3 eigenvalue problem per heading checkpoint).
MAX_ROBOTS = 250
#: Largest robot id.
MAX_ROBOT_ID = 1_000_000
#: Control rates accepted [Hz] (periods from 1 us to 1000 s).
MIN_CONTROL_RATE = 1e-3
MAX_CONTROL_RATE = 1e6
#: Most robots x control steps (the validation samples each robot at each step, and every
#: robot's heading track keeps one float per step).
MAX_ROBOT_STEPS = 20_000_000
#: Largest gain [1/s].
MAX_GAIN = 1e6
#: Largest actuator limit and bounded-law speed margin [m/s, rad/s, m].
MAX_LIMIT = 1e6
#: Largest |position| and |offset| [m] (initial poses, the VC, offsets, perturbations).
MAX_COORDINATE = 1e6
#: Largest |angle| [rad] (initial headings, theta_vc^d, perturbation turns).
MAX_ANGLE = 1e6
#: Largest |first derivative| [m/s, rad/s] and |second derivative| [m/s^2, rad/s^2] of any
#: trajectory expression.
MAX_DERIVATIVE = 1e6
#: Longest text value (name, description, variant) [characters].
MAX_STRING = 10_000
#: Time steps sampled at once by the validation (bounds its memory).
CHUNK_STEPS = 65_536

_TOP_KEYS = (
    'format_version',
    'name',
    'description',
    'duration',
    'control_rate',
    'heading_error',
    'min_desired_speed',
    'control_law',
    'limits',
    'virtual_centre',
    'robots',
    'edges',
    'perturbations',
)
_HEADING_POLICIES = ('unwrapped', 'wrapped')


@dataclass(frozen=True, eq=False)
class RobotSpec:
    """One robot: id (1..n), ``initial_pose (3,)`` [m, m, rad; world], gains, offset l_i^d,
    its actuator ``limits`` and the control ``law`` it runs."""

    id: int
    initial_pose: NDArray[np.float64]
    gains: RobotGains
    offset: Offset
    limits: Limits = Limits()
    law: ControlLaw = ControlLaw()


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


@dataclass(frozen=True)
class PeriodAnalysis:
    """The sampled-data bound: fastest mode ``rho`` [1/s], ``limit`` = max stable period [s],
    the number of heading configurations at which the spectrum was evaluated and their
    spacing ``step`` [rad] (HEADING_STEP unless the budget MAX_SPECTRUM_WORK forced more)."""

    rho: float
    limit: float
    checkpoints: int
    step: float = 0.0


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario. Arrays over robots follow the order of ``robots``.

    ``min_desired_speed`` [m/s] is the refusal threshold of v_i^d; ``warnings`` the hypotheses
    lost (see :func:`hypothesis_warnings`); ``digest`` the :func:`scenario_digest` of ``text``
    ('' without text); ``trusted`` is True when the per-step checks were skipped because the
    caller vouched for the digest.
    """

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
    min_desired_speed: float = MIN_DESIRED_SPEED
    warnings: tuple[str, ...] = ()
    digest: str = ''
    trusted: bool = False
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def robot_ids(self) -> tuple[int, ...]:
        """Robot ids in scenario order (column j of every array is ``robot_ids[j]``)."""
        return tuple(r.id for r in self.robots)

    @property
    def gains(self) -> tuple[RobotGains, ...]:
        """Gains of every robot, in scenario order."""
        return tuple(r.gains for r in self.robots)

    @property
    def control_law(self) -> str:
        """The law every robot runs: 'paper' or 'bounded'."""
        return self.robots[0].law.kind if self.robots else 'paper'

    @property
    def limits(self) -> tuple[Limits, ...]:
        """Every robot's actuator limits, in scenario order."""
        return tuple(r.limits for r in self.robots)

    def fleet_limits(self) -> FleetLimits:
        """The limits of every robot as one :class:`FleetLimits` (what the simulator applies)."""
        cached = self._cache.get('fleet_limits')
        if not isinstance(cached, FleetLimits):
            cached = FleetLimits(self.limits)
            self._cache['fleet_limits'] = cached
        return cached

    def a_priori_bounds(self, robot_id: int) -> APrioriBounds | None:
        """The bounded law's a-priori bounds of robot ``robot_id`` over the run (None for the
        paper's law; computed by the validation, or on first use after a trusted load)."""
        robot = self.robot(robot_id)
        if not robot.law.bounded:
            return None
        bounds: dict[int, APrioriBounds] = self._cache.setdefault('a_priori', {})
        if robot_id not in bounds:
            _sample_robots(self, [self.index(robot_id)])
        return bounds[robot_id]

    @property
    def is_coordination(self) -> bool:
        """True when every C_i^e = 0 (the coordination law (13)-(14))."""
        return all(r.gains.c_xe == 0.0 and r.gains.c_ye == 0.0 for r in self.robots)

    @property
    def step_count(self) -> int:
        """K: the last control step, the first with t_K >= duration (the grid is 0..K)."""
        return _grid_count(self.duration, self.period_ns)

    def index(self, robot_id: int) -> int:
        """Column of robot ``robot_id`` in arrays over robots."""
        columns = self._cache.get('columns')
        if columns is None:
            columns = {r.id: k for k, r in enumerate(self.robots)}
            self._cache['columns'] = columns
        try:
            return int(columns[robot_id])
        except (KeyError, TypeError):
            raise FormationError(f'{self.source}: no robot with id {shorten(robot_id)}') from None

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
        return _components(self.robot_ids, [(e.i, e.j) for e in self.edges if e.c_x or e.c_y])

    def heading_track(self, robot_id: int) -> HeadingTrack:
        """The continued desired heading of robot ``robot_id`` (built once, then cached)."""
        k = self.index(robot_id)
        tracks: dict[int, HeadingTrack] = self._cache.setdefault('tracks', {})
        if robot_id not in tracks:
            _sample_robots(self, [k])
        return tracks[robot_id]

    def desired_state(self, robot_id: int, t: float) -> DesiredState:
        """Desired state of robot ``robot_id`` at time t [s] (exactly the controller's calls)."""
        offset = self.robot(robot_id).offset
        return desired_state(
            self.virtual_centre.reference(t),
            *offset.evaluate(t),
            heading=self.heading_track(robot_id),
            t=t,
        )

    def sample_desired(self, robot_id: int, times: NDArray[np.float64]) -> SampledDesired:
        """Vectorised desired states of robot ``robot_id`` at ``times (K,)`` [s].

        ``theta`` is the VC-relative branch; :meth:`heading_track` gives the continued one.
        """
        return _sample_desired(self.virtual_centre, self.robot(robot_id).offset, times)

    def validation_times(self) -> NDArray[np.float64]:
        """The control-step times t_0..t_K [s] at which the trajectories are checked."""
        return _grid(0, self.step_count, self.period_ns)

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


def _components(ids: Sequence[int], pairs: Sequence[tuple[int, int]]) -> list[tuple[int, ...]]:
    """Connected components (sorted tuples of ids, sorted by first id) of a graph."""
    parent = {r: r for r in ids}

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, j in pairs:
        parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for r in ids:
        groups.setdefault(find(r), []).append(r)
    return sorted((tuple(sorted(g)) for g in groups.values()), key=lambda g: g[0])


def _grid_count(duration: float, period_ns: int) -> int:
    """The first step K with step_time(K) >= duration."""
    k = max(0, math.ceil(duration * 1e9 / period_ns - 1e-6))
    while step_time(k, period_ns) < duration:
        k += 1
    while k > 0 and step_time(k - 1, period_ns) >= duration:
        k -= 1
    return max(k, 1)


def _grid(first: int, last: int, period_ns: int) -> NDArray[np.float64]:
    """step_time(k, period_ns) for k = first..last, exactly as the scalar function."""
    steps = np.arange(first, last + 1, dtype=np.int64) * np.int64(period_ns)
    return np.asarray(steps * 1e-9, dtype=np.float64)


# --- reading -----------------------------------------------------------------------------------


def read_scenario_text(path: str | Path) -> str:
    """The text of a scenario file: a regular file of at most MAX_FILE_BYTES, UTF-8.

    Raises ScenarioError naming the file (missing, not a regular file, too large, not UTF-8).
    """
    source = str(path)
    try:
        info = os.stat(path)
        if not stat.S_ISREG(info.st_mode):
            raise ScenarioError(f'{source}: not a regular file (scenarios must be plain files)')
        with open(path, 'rb') as handle:
            if not stat.S_ISREG(os.fstat(handle.fileno()).st_mode):
                raise ScenarioError(f'{source}: not a regular file')
            data = handle.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f'{source}: cannot read scenario ({exc.strerror})') from exc
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(f'{source}: file larger than {MAX_FILE_BYTES} bytes')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f'{source}: not UTF-8 text (byte {data[exc.start]:#04x} at offset {exc.start})'
        ) from exc


def scenario_digest(text: str) -> str:
    """SHA-256 (hex) of a scenario's text and :data:`VALIDATOR_VERSION`.

    Whoever validated the text in full may hand this to :func:`load_scenario` as
    ``trusted_digest`` so that later loads of the same text skip the expensive checks.
    """
    digest = hashlib.sha256(VALIDATOR_VERSION.encode())
    digest.update(b'\0')
    digest.update(text.encode('utf-8', 'surrogatepass'))
    return digest.hexdigest()


def _yaml_error(source: str, exc: Exception) -> ScenarioError:
    """A ScenarioError for a YAML error: its context and problem, where, at most 200 chars."""
    parts = [getattr(exc, name, None) for name in ('context', 'problem')]
    words = ' '.join(p for p in parts if isinstance(p, str)) or str(exc)
    text = ' '.join(words.split())
    if len(text) > 200:
        text = text[:197] + '...'
    mark = getattr(exc, 'problem_mark', None)
    if mark is not None and isinstance(parts[1], str):
        text += f' at line {mark.line + 1}, column {mark.column + 1}'
    return ScenarioError(f'{source}: invalid YAML ({text})')


def _check_yaml_shape(text: str, source: str) -> None:
    """Refuse too deep or too large YAML before building it (alias expansions counted).

    Walks the parser's events (no recursion): every node counts once, an alias counts the
    size of the node it names, and its depth adds to where it is used.
    """
    nodes = 0
    depth = 0
    sizes: dict[str, tuple[int, int]] = {}  # anchor -> (nodes, depth) of the anchored node
    open_nodes: list[list[Any]] = []  # [anchor, nodes at start, depth at start, deepest]
    try:
        for event in yaml.parse(text, Loader=yaml.CSafeLoader):
            if isinstance(event, yaml.AliasEvent):
                anchor = cast(str, event.anchor)
                if anchor not in sizes:
                    if any(entry[0] == anchor for entry in open_nodes):
                        raise ScenarioError(
                            f'{source}: YAML alias *{_key_text(anchor)} refers to a node that '
                            'contains it (recursive structures are not allowed)'
                        )
                    continue  # an undefined alias: the loader names it below
                count, below = sizes[anchor]
                nodes += count
                deepest = depth + below
            elif isinstance(event, yaml.ScalarEvent):
                nodes += 1
                deepest = depth
                if event.anchor is not None:
                    sizes[event.anchor] = (1, 0)
            elif isinstance(event, yaml.SequenceStartEvent | yaml.MappingStartEvent):
                nodes += 1
                depth += 1
                deepest = depth
                open_nodes.append([event.anchor, nodes - 1, depth, depth])
            elif isinstance(event, yaml.SequenceEndEvent | yaml.MappingEndEvent):
                anchor, start, level, reached = open_nodes.pop()
                if anchor is not None:
                    sizes[anchor] = (nodes - start, reached - level + 1)
                depth -= 1
                deepest = reached
            else:
                continue
            if open_nodes:
                open_nodes[-1][3] = max(open_nodes[-1][3], deepest)
            if deepest > MAX_YAML_DEPTH:
                raise ScenarioError(
                    f'{source}: YAML nested deeper than {MAX_YAML_DEPTH} levels (aliases expanded)'
                )
            if nodes > MAX_YAML_NODES:
                raise ScenarioError(
                    f'{source}: YAML has more than {MAX_YAML_NODES} nodes with its aliases '
                    'expanded (an alias bomb?)'
                )
    except yaml.YAMLError as exc:
        raise _yaml_error(source, exc) from exc


def _load_yaml(text: str, source: str) -> object:
    _check_yaml_shape(text, source)
    try:
        return yaml.load(text, Loader=yaml.CSafeLoader)  # noqa: S506 (the safe loader)
    except yaml.YAMLError as exc:
        raise _yaml_error(source, exc) from exc
    except (RecursionError, MemoryError, ValueError, OverflowError) as exc:
        raise ScenarioError(f'{source}: YAML cannot be loaded ({type(exc).__name__})') from exc


def load_scenario(
    path: str | Path, *, check_period: bool = True, trusted_digest: str | None = None
) -> Scenario:
    """Read, parse and validate a scenario YAML file (the safe YAML loader).

    ``check_period=False`` skips only the control-period check (for experiments that want to
    run with a too-long period on purpose). ``trusted_digest``: if it equals
    :func:`scenario_digest` of the file's text, the per-step trajectory checks and the period
    check are skipped (everything is still parsed and type-checked); any other value means a
    full validation.
    """
    source = str(path)
    text = read_scenario_text(path)
    data = _load_yaml(text, source)
    digest = scenario_digest(text)
    trusted = trusted_digest is not None and hmac.compare_digest(str(trusted_digest), digest)
    return parse_scenario(
        data, source, text=text, check_period=check_period, trusted=trusted, digest=digest
    )


# --- parsing -----------------------------------------------------------------------------------


_PLAIN_KEY = re.compile(r'[A-Za-z_][A-Za-z0-9_-]{0,39}')


def _key_text(key: object) -> str:
    """A key as it appears in a key path: plain names as they are, anything else quoted."""
    if isinstance(key, str) and _PLAIN_KEY.fullmatch(key):
        return key
    text = str(key) if not isinstance(key, str) else key
    return repr(text if len(text) <= 30 else text[:27] + '...')


def _join(path: str, key: str) -> str:
    return f'{path}.{key}' if path else key


class _Checker:
    """Builds ScenarioError messages that name the file, the key path and the value."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, why: str, value: object = None, show: bool = True) -> ScenarioError:
        got = f' (got {shorten(value)})' if show else ''
        return ScenarioError(f'{self.source}: {path or "(top level)"}: {why}{got}')

    def mapping(self, value: object, path: str, allowed: Sequence[str]) -> Mapping[Any, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(path, 'expected a mapping', value)
        for key in value:
            if key not in allowed:
                where = _join(path, _key_text(key))
                raise self.fail(where, f'unknown key (allowed: {", ".join(allowed)})', key)
        return value

    def require(self, mapping: Mapping[Any, Any], key: str, path: str) -> Any:
        if key not in mapping:
            raise self.fail(_join(path, key), 'missing required key', show=False)
        return mapping[key]

    def number(self, value: object, path: str, limit: float = math.inf) -> float:
        if not is_real_number(value):
            raise self.fail(path, 'expected a number', value)
        try:
            number = float(cast(Real, value))
        except OverflowError:
            raise self.fail(path, 'number too large', value) from None
        if not math.isfinite(number):
            raise self.fail(path, 'number must be finite', value)
        if abs(number) > limit:
            raise self.fail(path, f'|value| must be <= {limit:g}', value)
        return number

    def integer(self, value: object, path: str) -> int:
        if is_real_number(value) and isinstance(value, Integral):
            return int(value)
        if is_real_number(value):
            try:
                number = float(cast(Real, value))
            except OverflowError:
                number = math.nan
            if math.isfinite(number) and number == math.floor(number):
                return int(number)
        raise self.fail(path, 'expected an integer', value)

    def gain(self, value: object, path: str, positive: bool = False) -> float:
        number = self.number(value, path)
        if positive and number <= 0.0:
            raise self.fail(path, 'gain must be > 0', value)
        if number < 0.0:
            raise self.fail(path, 'gain must be >= 0', value)
        if number > MAX_GAIN:
            raise self.fail(path, f'gain must be <= {MAX_GAIN:g} 1/s', value)
        return number

    def string(self, value: object, path: str) -> str:
        if not isinstance(value, str):
            raise self.fail(path, 'expected a string', value)
        if len(value) > MAX_STRING:
            raise self.fail(path, f'text longer than {MAX_STRING} characters', value)
        return value

    def list(self, value: object, path: str) -> list[Any]:
        if not isinstance(value, list | tuple):
            raise self.fail(path, 'expected a list', value)
        return list(value)

    def constant(self, value: object, path: str, limit: float) -> float:
        """A number > 0 given as a number or a constant expression (e.g. ``pi``), <= limit."""
        if isinstance(value, str):
            function = self.expression(value, path)
            if function.constant is None:
                raise self.fail(path, 'expected a number or a constant expression', value)
            number = function.constant
        else:
            number = self.number(value, path)
        if not number > 0.0:
            raise self.fail(path, 'must be > 0', value)
        if number > limit:
            raise self.fail(path, f'must be <= {limit:g}', value)
        return number

    def expression(self, value: object, path: str) -> TimeFunction:
        if not (is_real_number(value) or isinstance(value, str)):
            raise self.fail(path, 'expected a number or an expression string', value)
        try:
            return TimeFunction.parse(cast(str | float, value), path)
        except ExpressionError as exc:
            raise ExpressionError(f'{self.source}: {exc}') from exc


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
    ck = _Checker(source)
    top = ck.mapping(mapping, '', _TOP_KEYS)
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
        warnings=hypothesis_warnings(source, robots, edges),
        digest=(scenario_digest(text) if text else '') if digest is None else digest,
        trusted=trusted,
    )
    if not trusted:
        _sample_robots(scenario, range(len(robots)))
        if check_period:
            _check_period(scenario, scenario.period_ns, period_analysis(scenario), 'control_rate')
    return scenario


_LAW_KEYS = ('type', 'a')
_LIMIT_KEYS = ('v_max', 'omega_max', 'wheels')
_WHEEL_KEYS = ('radius', 'track_width', 'max_speed')


def _parse_law(ck: _Checker, value: object) -> tuple[str, float | None]:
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


def _parse_limits(ck: _Checker, value: object, path: str, base: Limits) -> Limits:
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
    ck: _Checker, value: object, law_kind: str, margin: float | None, fleet_limits: Limits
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
    ck: _Checker,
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


def _parse_edges(ck: _Checker, value: object, ids: list[int]) -> list[Edge]:
    edges: list[Edge] = []
    known = set(ids)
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
            if rid not in known:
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
                ('dtheta', MAX_ANGLE),
            )
        )
        out.append(Perturbation(time, robot, dx, dy, dtheta))
    return sorted(out, key=lambda p: p.time)


# --- hypotheses --------------------------------------------------------------------------------


def _ids_text(ids: Sequence[int]) -> str:
    shown = ', '.join(map(str, ids[:8]))
    return shown + (f', ... ({len(ids)} robots)' if len(ids) > 8 else '')


def _guarantees(robots: Sequence[RobotSpec], edges: Sequence[Edge]) -> str:
    """What the paper's proof still gives, axis by axis (see :func:`hypothesis_warnings`)."""
    ids = [r.id for r in robots]
    parts = []
    for axis in ('x', 'y'):
        tracking = {r.id for r in robots if getattr(r.gains, f'c_{axis}e') > 0.0}
        pairs = [(e.i, e.j) for e in edges if getattr(e, f'c_{axis}') > 0.0]
        track: list[int] = []
        groups: list[str] = []
        alone: list[int] = []
        for group in _components(ids, pairs):
            if tracking.intersection(group):
                track.extend(group)
            elif len(group) > 1:
                groups.append('{' + _ids_text(group) + '}')
            else:
                alone.append(group[0])
        said = []
        if track:
            every = len(track) == len(ids)
            said.append('e -> 0 for ' + ('every robot' if every else 'robots ' + _ids_text(track)))
        if groups:
            said.append('equal e (coordination) within ' + ', '.join(groups[:4]))
        if alone:
            said.append('no convergence of e for robots ' + _ids_text(alone))
        parts.append(f'along {axis}: ' + '; '.join(said))
    return '; '.join(parts)


def hypothesis_warnings(
    source: str, robots: Sequence[RobotSpec], edges: Sequence[Edge]
) -> tuple[str, ...]:
    """Warnings for gains outside the hypotheses of Theorem 3.1 and Theorem 3.2.

    Theorem 3.1 (tracking) needs c_xe > 0 and c_ye > 0 for every robot (any c_ij >= 0, any
    graph). Theorem 3.2 (coordination) needs C_i^e = 0 for every robot and c_ij^x > 0,
    c_ij^y > 0 on every communicating pair (Remark 3.3: per connected component). Outside both,
    the scenario loads with one warning per lost hypothesis (a robot with one tracking axis
    zero, robots without tracking gains among tracking ones, an edge with one axis zero under
    the coordination law), each ending with what the paper's proof still gives: its steps up to
    eq. (12) use only C >= 0, C_ij = C_ji, c_theta > 0 and the v^d, omega^d conditions, so V
    never increases, every theta_e -> 0 and A^nu e^nu -> 0 per axis nu; hence along nu the
    errors tend to 0 in every connected component (of the edges with c_ij^nu > 0) that holds a
    robot with c^{nu e} > 0 (its block of A^nu is non-singular), to a common value in a
    component without one (a Laplacian), and nothing more for a robot alone without one.
    """
    tracking = [r for r in robots if r.gains.c_xe > 0.0 and r.gains.c_ye > 0.0]
    if len(tracking) == len(robots):
        return ()  # Theorem 3.1
    coordination = all(r.gains.c_xe == 0.0 and r.gains.c_ye == 0.0 for r in robots)
    lost: list[str] = []
    if coordination:
        theorem = 'Theorem 3.2 (needs c_ij^x > 0 and c_ij^y > 0 on every communicating pair)'
        for k, e in enumerate(edges):
            if (e.c_x == 0.0) != (e.c_y == 0.0):
                zero, other = ('c_x', 'c_y') if e.c_x == 0.0 else ('c_y', 'c_x')
                lost.append(
                    f'edges[{k}] ({e.i}-{e.j}): {zero} = 0 but {other} = '
                    f'{getattr(e, other):g}: outside {theorem}'
                )
    else:
        theorem = (
            'Theorem 3.1 (needs c_xe > 0 and c_ye > 0 for every robot) and Theorem 3.2 '
            '(needs C_i^e = 0 for every robot)'
        )
        for k, r in enumerate(robots):
            g = r.gains
            if (g.c_xe == 0.0) != (g.c_ye == 0.0):
                zero, other = ('c_xe', 'c_ye') if g.c_xe == 0.0 else ('c_ye', 'c_xe')
                lost.append(
                    f'robots[{k}].gains (id {r.id}): {zero} = 0 but {other} = '
                    f'{getattr(g, other):g}: outside {theorem}'
                )
        without = [
            (k, r) for k, r in enumerate(robots) if r.gains.c_xe == 0.0 and r.gains.c_ye == 0.0
        ]
        if without:
            k, r = without[0]
            lost.append(
                f'robots[{k}].gains (id {r.id}): C^e = 0 for robots '
                f'{_ids_text([w.id for _, w in without])} while others track: outside {theorem}'
            )
    if not lost:
        return ()
    still = (
        'still guaranteed (the proof up to eq. (12)): V never increases, every theta_e -> 0, '
        + _guarantees(robots, edges)
    )
    return tuple(f'{source}: {what}; {still}' for what in lost)


# --- trajectory checks -------------------------------------------------------------------------


def _speed_floor(
    v: NDArray[np.float64], accel: NDArray[np.float64], period: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lower bounds of v^d at the steps and within each step interval ``(K,), (K-1,)``.

    Between two steps v^d is 1-Lipschitz in |a^d| (|dv/dt| <= |p''|), so with A the larger
    |a^d| at the two ends (the sup over the interval up to a term of order T^2 |jerk|),
    v(t) >= max(v_k - A (t - t_k), v_{k+1} - A (t_{k+1} - t)) >= (v_k + v_{k+1} - A T) / 2.
    """
    a = np.hypot(accel[0], accel[1])
    between = 0.5 * (v[:-1] + v[1:] - period * np.maximum(a[:-1], a[1:]))
    return v, np.minimum(between, np.minimum(v[:-1], v[1:]))


class _RobotState:
    """What the validation accumulates for one robot over the chunks of the grid."""

    def __init__(self, k: int, robot: RobotSpec) -> None:
        self.k = k
        self.robot = robot
        self.headings: list[NDArray[np.float64]] = []
        self.v_max = 0.0
        self.bounds: APrioriBounds | None = None


def _check_range(
    source: str,
    path: str,
    samples: NDArray[np.float64],
    times: NDArray[np.float64],
    limit: float,
) -> None:
    """Values ``samples (3, L)`` and derivatives within the limits (names the first breach)."""
    for row, (what, bound) in enumerate(
        (
            ('value', limit),
            ('first derivative', MAX_DERIVATIVE),
            ('second derivative', MAX_DERIVATIVE),
        )
    ):
        over = np.abs(samples[row]) > bound
        if np.any(over):
            m = int(np.argmax(over))
            raise ScenarioError(
                f'{source}: {path}: {what} {samples[row, m]:.4g} at t = {times[m]:.6g} s exceeds '
                f'the limit {bound:g}'
            )


def _chunks(last: int) -> Iterator[tuple[int, int]]:
    """Grid steps [a, b] (inclusive) covering 0..last, consecutive chunks sharing one step."""
    start = 0
    while True:
        stop = min(start + CHUNK_STEPS, last)
        yield start, stop
        if stop >= last:
            return
        start = stop


def _sample_robots(scenario: Scenario, indices: Sequence[int] | range) -> None:
    """Check the desired trajectories of robots ``indices`` at every control step of
    [0, duration] and cache their heading tracks and largest desired speeds."""
    source = scenario.source
    states = [_RobotState(k, scenario.robots[k]) for k in indices]
    centre = scenario.virtual_centre
    for first, last in _chunks(scenario.step_count):
        times = _grid(first, last, scenario.period_ns)
        try:
            vc = sample_centre(centre, times)
        except ExpressionError as exc:
            raise ExpressionError(f'{source}: {exc}') from exc
        for row, key in enumerate(('x', 'y', 'theta')):
            limit = MAX_ANGLE if key == 'theta' else MAX_COORDINATE
            _check_range(source, f'virtual_centre.{key}', vc[row], times, limit)
        for state in states:
            _check_robot_chunk(scenario, state, times, vc, first == 0)
    tracks: dict[int, HeadingTrack] = scenario._cache.setdefault('tracks', {})
    speeds: dict[int, float] = scenario._cache.setdefault('v_max', {})
    for state in states:
        headings = np.concatenate(
            [state.headings[0]] + [chunk[1:] for chunk in state.headings[1:]]
        )
        tracks[state.robot.id] = HeadingTrack(
            scenario.period_ns, headings, _Extension(scenario, state.robot)
        )
        speeds[state.robot.id] = state.v_max
    bounds: dict[int, APrioriBounds] = scenario._cache.setdefault('a_priori', {})
    for state in states:
        if state.bounds is not None:
            _check_a_priori(scenario, state)
            bounds[state.robot.id] = state.bounds


def _check_robot_chunk(
    scenario: Scenario,
    state: _RobotState,
    times: NDArray[np.float64],
    vc: NDArray[np.float64],
    starts: bool,
) -> None:
    source = scenario.source
    robot = state.robot
    where = f'{source}: robots[{state.k}] (id {robot.id})'
    opath = f'robots[{state.k}].offset'
    try:
        for key in ('x', 'y'):
            f = getattr(robot.offset, key)
            if f.constant is None:
                _check_range(source, f'{opath}.{key}', f.sample(times), times, MAX_COORDINATE)
            elif abs(f.constant) > MAX_COORDINATE:
                raise ScenarioError(
                    f'{source}: {opath}.{key}: |value| {f.constant:.4g} exceeds {MAX_COORDINATE:g}'
                )
        samples = _sample_desired(scenario.virtual_centre, robot.offset, times, centre_samples=vc)
    except ExpressionError as exc:
        raise ExpressionError(f'{source}: {exc}') from exc
    v, between = _speed_floor(samples.v, samples.acceleration, scenario.period)
    floor = scenario.min_desired_speed
    low = int(np.argmin(v))
    if not v[low] >= floor:
        raise ScenarioError(
            f'{where}: desired speed v^d = {v[low]:.4g} m/s at t = {times[low]:.6g} s comes '
            f'within min_desired_speed = {floor:g} m/s of zero (the law needs v^d bounded '
            'away from zero)'
        )
    if between.size:
        low = int(np.argmin(between))
        if not between[low] >= floor:
            raise ScenarioError(
                f'{where}: desired speed v^d may dip to {between[low]:.4g} m/s between '
                f't = {times[low]:.6g} and {times[low + 1]:.6g} s (from v^d and |a^d| at the '
                f'steps), within min_desired_speed = {floor:g} m/s of zero'
            )
    omega = samples.omega
    turn = scenario.period * np.abs(omega)
    angles = np.arctan2(samples.velocity[1], samples.velocity[0])
    if starts:
        initial = float(samples.theta[0])  # theta_vc + atan2 in the VC frame at t = 0
    else:
        initial = float(state.headings[-1][-1])
    headings = unwrap_from(angles, initial)
    steps = np.abs(np.diff(headings))
    worst = np.maximum(turn[:-1], turn[1:]) if turn.size > 1 else turn
    bad = np.flatnonzero((worst > MAX_TURN_PER_STEP) | (steps > MAX_TURN_PER_STEP))
    if bad.size:
        m = int(bad[0])
        raise ScenarioError(
            f'{where}: the desired heading turns too fast for the control period between '
            f't = {times[m]:.6g} and {times[m + 1]:.6g} s (omega^d = {omega[m]:.4g} rad/s, '
            f'{max(worst[m], steps[m]):.3g} rad per step > {MAX_TURN_PER_STEP:.3g} rad): raise '
            'control_rate or slow the turn'
        )
    state.headings.append(headings)
    state.v_max = max(state.v_max, float(np.max(v)))
    _check_feasible(scenario, state, times, v, omega)


def _check_feasible(
    scenario: Scenario,
    state: _RobotState,
    times: NDArray[np.float64],
    v: NDArray[np.float64],
    omega: NDArray[np.float64],
) -> None:
    """The desired inputs alone within the robot's limits at every step of the chunk; the
    bounded law's a-priori bounds accumulated over the chunks."""
    robot = state.robot
    limits = robot.limits
    where = f'{scenario.source}: robots[{state.k}] (id {robot.id})'
    turn = np.abs(omega)
    rows = [
        ('desired speed v^d', v, limits.v_max, 'm/s', 'v_max'),
        ('desired turn rate |omega^d|', turn, limits.omega_max, 'rad/s', 'omega_max'),
    ]
    wheels = limits.wheels
    if wheels is not None:
        rows.append(
            (
                f'|v^d| + (b/2)|omega^d| (b/2 = {wheels.half_track:g} m)',
                v + wheels.half_track * turn,
                wheels.bound,
                'm/s',
                'wheel limit r w_max',
            )
        )
    for what, values, bound, unit, key in rows:
        over = np.flatnonzero(values > bound)
        if over.size:
            m = int(over[0])
            raise ScenarioError(
                f'{where}: {what} = {values[m]:.4g} {unit} at t = {times[m]:.6g} s exceeds the '
                f"robot's {key} = {bound:g} {unit} by {values[m] - bound:.3g} {unit}: no law "
                'can follow this trajectory (slow the virtual centre, shrink the formation or '
                'raise the limit)'
            )
    if robot.law.bounded:
        bounds = a_priori_bounds(
            v,
            omega,
            robot.gains,
            robot.law.a,
            gradient_bound(robot.gains, scenario.couplings(robot.id)),
            None if wheels is None else wheels.half_track,
        )
        if state.bounds is not None:
            bounds = APrioriBounds(*(max(a, b) for a, b in zip(bounds, state.bounds, strict=True)))
        state.bounds = bounds


def _check_a_priori(scenario: Scenario, state: _RobotState) -> None:
    """The bounded law's a-priori bounds of one robot inside its limits (names the bound, the
    limit and the excess)."""
    robot = state.robot
    bounds = state.bounds
    assert bounds is not None
    limits = robot.limits
    a, c_theta = robot.law.a, robot.gains.c_theta
    gradient = gradient_bound(robot.gains, scenario.couplings(robot.id))
    where = f'{scenario.source}: robots[{state.k}] (id {robot.id}): bounded law'
    gains_hint = f'M = k_i + sum_j k_ij = {gradient:g} m/s'
    rows = [
        (
            f'|v| <= max_t |v^d| + a = {bounds.v - a:.4g} + {a:g} = {bounds.v:.4g} m/s',
            bounds.v,
            limits.v_max,
            f'v_max = {limits.v_max:g} m/s',
            'lower a (control_law.a or gains.a)',
        ),
        (
            f'|omega| <= max_t (|omega^d| + M |v^d|) + c_theta = {bounds.omega - c_theta:.4g} + '
            f'{c_theta:g} = {bounds.omega:.4g} rad/s ({gains_hint})',
            bounds.omega,
            limits.omega_max,
            f'omega_max = {limits.omega_max:g} rad/s',
            'lower the gains k_i, k_ij or c_theta',
        ),
    ]
    if limits.wheels is not None:
        w = limits.wheels
        rows.append(
            (
                f'|v| + (b/2)|omega| <= {bounds.wheel:.4g} m/s ({gains_hint}, b/2 = '
                f'{w.half_track:g} m)',
                bounds.wheel,
                w.bound,
                f'the wheel limit r w_max = {w.bound:g} m/s',
                'lower a, the gains or c_theta',
            )
        )
    for bound_text, bound, limit, limit_text, hint in rows:
        if not bound <= limit:
            raise ScenarioError(
                f'{where}: the a-priori bound {bound_text} exceeds {limit_text} by '
                f'{bound - limit:.3g} ({hint})'
            )


class _Extension:
    """Desired velocities of one robot at further grid steps (grows a HeadingTrack)."""

    def __init__(self, scenario: Scenario, robot: RobotSpec) -> None:
        self.centre = scenario.virtual_centre
        self.offset = robot.offset
        self.period_ns = scenario.period_ns

    def __call__(self, first: int, last: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        times = _grid(first, last, self.period_ns)
        velocity = _sample_desired(self.centre, self.offset, times).velocity
        return velocity[0], velocity[1]


# --- the sampled-data bound ---------------------------------------------------------------------


def _isotropic(scenario: Scenario) -> bool:
    """True when every gain matrix is a multiple of the identity (rotation-invariant loop)."""
    return all(r.gains.c_xe == r.gains.c_ye for r in scenario.robots) and all(
        e.c_x == e.c_y for e in scenario.edges
    )


def _heading_distance(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """max over robots of the distance modulo pi between heading configurations [rad]."""
    d = np.remainder(a - b + 0.5 * math.pi, math.pi) - 0.5 * math.pi
    return np.asarray(np.max(np.abs(d), axis=-1), dtype=np.float64)


def _checkpoints(
    scenario: Scenario,
    step: float,
    limit: int,
    near: NDArray[np.float64] | None = None,
) -> NDArray[np.float64] | None:
    """Heading configurations ``(M, N)`` that cover, within ``step`` [rad], the configuration of
    every control step (only of those within 2 ``step`` of ``near``, if given); None if more
    than ``limit`` would be needed."""
    known = scenario._cache.get('tracks', {})
    missing = [k for k, r in enumerate(scenario.robots) if r.id not in known]
    if missing:
        _sample_robots(scenario, missing)
    tracks = [scenario.heading_track(i) for i in scenario.robot_ids]
    relative = _isotropic(scenario)
    chosen = np.empty((min(limit, 64), len(tracks)))
    count = 0
    current: NDArray[np.float64] | None = None
    for first, last in _chunks(scenario.step_count):
        block = np.stack([t.headings[first : last + 1] for t in tracks], axis=1)
        if relative:
            block = block - block[:, :1]
        if near is not None:
            block = block[_heading_distance(block, near) <= 2.0 * step * REFINE]
        row = 0
        while row < block.shape[0]:
            if current is not None:
                window = block[row : row + 512]
                far = np.flatnonzero(_heading_distance(window, current) >= step)
                if far.size == 0:
                    row += window.shape[0]
                    continue
                row += int(far[0])
                distances = _heading_distance(chosen[:count], block[row])
                best = int(np.argmin(distances))
                if distances[best] < step:
                    current = chosen[best]
                    row += 1
                    continue
            if count == limit:
                return None
            if count == chosen.shape[0]:
                chosen = np.concatenate([chosen, np.empty_like(chosen)])
            chosen[count] = block[row]
            current = chosen[count]
            count += 1
            row += 1
    return chosen[:count].copy()


def _blas_thread_setter() -> Callable[[int], int] | None:
    """OpenBLAS's ``openblas_set_num_threads_local`` (per calling thread, returns the previous
    count) from the library numpy loaded, or None where there is none (not Linux, another
    BLAS, an older OpenBLAS)."""
    if 'blas_setter' in _BLAS:
        return _BLAS['blas_setter']
    setter: Callable[[int], int] | None = None
    try:
        with open('/proc/self/maps', encoding='utf-8') as maps:
            paths = {line.split()[-1] for line in maps if 'openblas' in line and '.so' in line}
        for path in sorted(paths):
            function = getattr(ctypes.CDLL(path), 'openblas_set_num_threads_local', None)
            if function is not None:
                function.argtypes = [ctypes.c_int]
                function.restype = ctypes.c_int
                setter = function
                break
    except OSError:
        setter = None
    _BLAS['blas_setter'] = setter
    return setter


_BLAS: dict[str, Callable[[int], int] | None] = {}


@contextlib.contextmanager
def _one_blas_thread() -> Iterator[None]:
    """Run the block with one OpenBLAS thread in this thread (if the library allows it).

    The spectra of the period bound are many small dense eigenvalue problems; OpenBLAS's
    threads gain nothing there and, on a busy machine, make them up to ten times slower
    (100 robots: 2-26 s with two threads, 2.4-2.9 s with one, benchmarks/validation_bench.py).
    """
    setter = _blas_thread_setter()
    previous = setter(1) if setter is not None else 0
    try:
        yield
    finally:
        if setter is not None and previous > 0:
            setter(previous)


def _spectrum_bounds(
    scenario: Scenario, configs: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(rho (M,), limit (M,))`` of the error Jacobian at heading configurations ``(M, N)``."""
    speeds = scenario._cache['v_max']
    worst = np.array([speeds[i] for i in scenario.robot_ids])
    rho = np.zeros(configs.shape[0])
    limit = np.full(configs.shape[0], math.inf)
    batch = max(1, 2_000_000 // (9 * len(scenario.robots) ** 2))
    with _one_blas_thread():
        _spectra_into(scenario, configs, worst, batch, rho, limit)
    return rho, limit


def _spectra_into(
    scenario: Scenario,
    configs: NDArray[np.float64],
    worst: NDArray[np.float64],
    batch: int,
    rho: NDArray[np.float64],
    limit: NDArray[np.float64],
) -> None:
    """Fill ``rho`` and ``limit`` (M,) with the bounds at ``configs`` (M, N), batch by batch."""
    for start in range(0, configs.shape[0], batch):
        headings = configs[start : start + batch]
        jac = error_jacobian(
            headings,
            np.broadcast_to(worst, headings.shape),
            scenario.gains,
            scenario.edges,
            robot_ids=scenario.robot_ids,
        )
        with np.errstate(all='ignore'):
            finite = bool(np.all(np.isfinite(jac)))
            eigenvalues = np.linalg.eigvals(jac) if finite else jac[..., 0]
        if not (finite and np.all(np.isfinite(eigenvalues))):
            raise ScenarioError(
                f'{scenario.source}: gains: the linearised closed loop is not finite '
                '(gains or speeds too large)'
            )
        for m, values in enumerate(np.asarray(eigenvalues, dtype=np.complex128)):
            rho[start + m], limit[start + m] = _bounds(values)


def period_analysis(scenario: Scenario) -> PeriodAnalysis:
    """The sampled-data bound of a scenario (computed once, then cached).

    The closed-loop error dynamics (4), (7), (8) are linearised about zero error along the
    desired trajectory (:func:`~formation_ctrl.core.control_law.error_jacobian`, with each
    robot's worst-case (largest) v^d over the run). Under a zero-order hold a mode lambda
    becomes, to first order in the period T, the discrete mode 1 + T lambda, stable iff
    T < 2 |Re lambda| / |lambda|^2 (= 2 / |lambda| for a real mode); zero modes are neutral for
    any T and ignored (:data:`ZERO_MODE_TOLERANCE`).

    Where it is evaluated (instead of at each of the K control steps, which for 100 robots
    would be K eigenvalue problems of size 300): the Jacobian depends on time only through the
    desired headings, and on each heading only modulo pi (turning one robot's heading by pi is
    a similarity: the signs of its heading-error row and column); with isotropic gains
    (c_xe = c_ye, c_x = c_y) only on the headings relative to one robot. The spectrum is
    evaluated at heading configurations chosen so that the configuration of *every* control
    step lies within :data:`HEADING_STEP` (max over robots, modulo pi) of an evaluated one, then
    again with the spacing HEADING_STEP / :data:`REFINE` around the worst of them. Why that is
    enough: the bound varies slowly with the headings. The fast, along-heading modes are the
    eigenvalues a of A = U^T L U (U the unit heading vectors, L the gain Laplacian); moving
    every heading by at most d moves a by at most 2 d sqrt(a ||L||) to first order, i.e. the
    bound 2/a by a relative 2 d at most; A is a trigonometric polynomial of degree 2 in the
    headings, so at a smooth worst case (where the first-order change vanishes) the miss is at
    most about 4 d^2. Hence the computed bound exceeds the true one by at most about 1e-4 at a
    smooth worst case (d = HEADING_STEP / REFINE), and by at most 2 HEADING_STEP = 10% if the
    worst case were a narrow crossing of two modes away from every evaluated configuration.
    Measured on the paper cases: equal to evaluating every control step within 1e-4
    (tests/unit/test_scenario.py). The work is capped at about :data:`MAX_SPECTRUM_WORK` /
    (3N)^3 spectra per pass; a scenario whose headings visit more distinct configurations gets
    a coarser spacing (reported as :attr:`PeriodAnalysis.step`).
    """
    cached = scenario._cache.get('period')
    if isinstance(cached, PeriodAnalysis):
        return cached
    limit = max(64, int(MAX_SPECTRUM_WORK / (3 * len(scenario.robots)) ** 3))
    step = HEADING_STEP
    configs = _checkpoints(scenario, step, limit)
    while configs is None:  # too many distinct configurations: coarser, within the budget
        step *= 2.0
        configs = _checkpoints(scenario, step, limit)
    rho, bound = _spectrum_bounds(scenario, configs)
    count = configs.shape[0]
    worst = int(np.argmin(bound))
    fine = step / REFINE
    finer = _checkpoints(scenario, fine, limit, near=configs[worst])
    while finer is None:
        fine *= 2.0
        finer = _checkpoints(scenario, fine, limit, near=configs[worst])
    fine_rho, fine_bound = _spectrum_bounds(scenario, finer)
    rho = np.append(rho, fine_rho)
    bound = np.append(bound, fine_bound)
    count += finer.shape[0]
    result = PeriodAnalysis(float(np.max(rho)), float(np.min(bound)), count, step)
    if not (math.isfinite(result.rho) and result.limit > 0.0):
        raise ScenarioError(
            f'{scenario.source}: gains: the period bound is not a positive number '
            f'(rho = {result.rho!r} 1/s, max stable period = {result.limit!r} s)'
        )
    scenario._cache['period'] = result
    return result


def _bounds(eigenvalues: NDArray[np.complex128]) -> tuple[float, float]:
    """``(fastest mode [1/s], max stable period [s])`` from eigenvalues of the Jacobian."""
    with np.errstate(all='ignore'):
        size = np.abs(eigenvalues)
        rho = float(np.max(size)) if size.size else 0.0
        # Exactly-zero modes (consensus directions of C_i^e = 0, lost tracking axes) are
        # neutral for any period; drop them with a relative tolerance.
        keep = size > ZERO_MODE_TOLERANCE * max(rho, 1.0)
        if not np.any(keep):
            return rho, math.inf
        lam = eigenvalues[keep]
        periods = 2.0 * np.maximum(-lam.real, 0.0) / np.abs(lam) ** 2
    return rho, float(np.min(periods))


def fastest_mode(scenario: Scenario) -> float:
    """Fastest closed-loop mode rho [1/s]: the largest |eigenvalue| of the error Jacobian over
    the run (see :func:`period_analysis`)."""
    return period_analysis(scenario).rho


def max_stable_period(scenario: Scenario) -> float:
    """Longest control period [s] for which the sampled linearised loop stays stable.

    The smallest 2 |Re lambda| / |lambda|^2 over the modes of the error Jacobian and the run
    (see :func:`period_analysis`). A period T is accepted iff T * rho_s <= 1 with
    rho_s = 1 / max_stable_period (the sampled-data rate; rho_s = rho / 2 for a real mode).
    """
    return period_analysis(scenario).limit


def _check_period(
    scenario: Scenario, period_ns: int, analysis: PeriodAnalysis, where: str
) -> None:
    period = period_ns * 1e-9
    if not period <= analysis.limit:
        raise ScenarioError(
            f'{scenario.source}: {where}: control period {period * 1e3:.4g} ms is too long for '
            f'the gains: max stable period {analysis.limit * 1e3:.4g} ms (period * rho_s = '
            f'{period / analysis.limit:.3g} > 1; fastest closed-loop mode rho = '
            f'{analysis.rho:.4g} 1/s)'
        )


def check_period(scenario: Scenario, period_ns: int | None = None) -> None:
    """Raise ScenarioError if ``period_ns`` (default: the scenario's) exceeds the bound.

    The bound is :func:`max_stable_period` (computed once per scenario).
    """
    pns = scenario.period_ns if period_ns is None else int(period_ns)
    _check_period(scenario, pns, period_analysis(scenario), 'period')
