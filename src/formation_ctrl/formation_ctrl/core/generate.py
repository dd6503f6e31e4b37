"""Scenario generation: a valid ``format_version: 1`` scenario for N robots, as YAML text.

Pure (no file is read or written here): :func:`generate` turns a :class:`GenerateSpec` into a
:class:`Generated` (the YAML text with unit comments, and the :class:`Scenario` it validates
to). The pieces, each a pure function with its own tests:

* the communication graph (:func:`graph_edges`): ``path`` 1-2-...-N, ``ring`` (path plus N-1),
  ``grid`` (4-neighbour lattice of ``columns`` columns, row-major ids), ``random`` (a random
  spanning tree plus ``extra_edges`` further edges, connected by construction, from a seed);
* the formation (:func:`formation_offsets`, offsets l_i^d in the virtual-centre frame with
  centroid 0): ``polygon`` (regular N-gon, neighbours ``spacing`` apart), ``grid`` (rows of
  ``columns``, ``spacing`` apart, the first row ahead), ``line`` (abreast: along the VC's y
  axis), or ``offsets`` given (e.g. read from a file by the CLI);
* the virtual-centre trajectory (:func:`centre_expressions`): ``circle`` (counter-clockwise,
  starting at the origin heading +x), ``line`` (straight at a heading), ``figure8`` (a
  lemniscate of Gerono of half-width ``size``); its heading theta_vc is the tangent direction
  (``tangent``: the formation turns with its path) or constant (``fixed``: it translates);
* initial poses: each robot's desired pose at t = 0 displaced by Gaussian noise of standard
  deviation ``position_noise`` [m] per axis and ``heading_noise`` [rad], from a seed;
* gains: the base gains (per robot C_i^e, c_theta, per edge C_ij), scaled by one common factor
  so that the control period is at most ``period_margin`` times the sampled-data bound of
  :func:`formation_ctrl.core.scenario.period_analysis` (the validator's own analysis, not a
  guess): the bound is computed for the base gains and the factor refined until the rendered
  file passes (the modes are nearly linear in the gains, so one or two refinements do).
  The base gains are kept when they already pass (the factor is never above 1).

The text is validated by :func:`formation_ctrl.core.scenario.parse_scenario` (the loader's
checks, the period bound included) before :func:`generate` returns it; a spec that cannot
give a valid scenario (a trajectory too tight for the formation, a figure-eight turning too
fast for the rate, ...) is a :class:`ScenarioError` that says what to change.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import yaml
from numpy.typing import NDArray

from formation_ctrl.core.errors import ScenarioError
from formation_ctrl.core.scenario import (
    MAX_ROBOTS,
    PeriodAnalysis,
    Scenario,
    parse_scenario,
    period_analysis,
)

__all__ = [
    'GRAPHS',
    'HEADINGS',
    'SHAPES',
    'TRAJECTORIES',
    'BaseGains',
    'GenerateSpec',
    'Generated',
    'GraphSpec',
    'InitialSpec',
    'ShapeSpec',
    'TrajectorySpec',
    'centre_expressions',
    'formation_offsets',
    'generate',
    'graph_edges',
    'initial_poses',
]

GRAPHS = ('path', 'ring', 'grid', 'random')
SHAPES = ('polygon', 'grid', 'line', 'offsets')
TRAJECTORIES = ('circle', 'line', 'figure8')
HEADINGS = ('tangent', 'fixed')
#: Most refinements of the gain factor before giving up.
MAX_REFINEMENTS = 8
#: Significant digits of the written gains (rounded down, so the bound still holds).
GAIN_DIGITS = 4


@dataclass(frozen=True)
class GraphSpec:
    """The communication graph: ``kind`` in :data:`GRAPHS`; ``columns`` of a grid (None: the
    smallest c with c * c >= N); ``extra_edges`` beyond the spanning tree of a random graph
    (None: N // 2) and its ``seed``."""

    kind: str = 'ring'
    columns: int | None = None
    extra_edges: int | None = None
    seed: int = 0


@dataclass(frozen=True)
class ShapeSpec:
    """The formation: ``kind`` in :data:`SHAPES`, neighbour ``spacing`` [m], ``columns`` of a
    grid (None: as for the graph), the ``offsets ((N, 2) [m; VC frame])`` of kind 'offsets'."""

    kind: str = 'polygon'
    spacing: float = 0.5
    columns: int | None = None
    offsets: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class TrajectorySpec:
    """The virtual centre's path: ``kind`` in :data:`TRAJECTORIES`, ``speed`` [m/s] (of the
    circle and the line; the figure-eight's speed at its lobe tips), ``size`` [m] (circle
    radius, figure-eight half-width; None: three times the formation's radius plus 3 m),
    ``heading`` [rad] of the line, ``theta`` in :data:`HEADINGS`."""

    kind: str = 'circle'
    speed: float = 0.5
    size: float | None = None
    heading: float = 0.0
    theta: str = 'tangent'


@dataclass(frozen=True)
class InitialSpec:
    """Initial poses: the desired pose at t = 0 plus Gaussian noise [m per axis, rad]."""

    position_noise: float = 0.1
    heading_noise: float = 0.2
    seed: int = 0


@dataclass(frozen=True)
class BaseGains:
    """Gains before scaling: C_i^e = diag(c_xe, c_ye), c_theta [1/s] of every robot and
    C_ij = diag(c_x, c_y) [1/s] of every edge."""

    c_xe: float = 2.0
    c_ye: float = 8.0
    c_theta: float = 1.0
    c_x: float = 4.0
    c_y: float = 10.0

    def scaled(self, factor: float) -> BaseGains:
        return BaseGains(*(_round_down(factor * g) for g in self.values))

    @property
    def values(self) -> tuple[float, float, float, float, float]:
        return (self.c_xe, self.c_ye, self.c_theta, self.c_x, self.c_y)


@dataclass(frozen=True)
class GenerateSpec:
    """Everything :func:`generate` needs: ``robots`` (N), ``control_rate`` [Hz], ``duration``
    [s], the graph, shape, trajectory, initial poses and base gains, ``period_margin`` (the
    control period is at most this fraction of the sampled-data bound, in (0, 1]),
    ``perturbations`` ((time [s], robot, dx [m], dy [m], dtheta [rad]), ...), ``name`` (None:
    ``<graph>_<N>``) and ``command`` (the command line, written into the header comment)."""

    robots: int
    control_rate: float = 50.0
    duration: float = 60.0
    graph: GraphSpec = field(default_factory=GraphSpec)
    shape: ShapeSpec = field(default_factory=ShapeSpec)
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)
    initial: InitialSpec = field(default_factory=InitialSpec)
    gains: BaseGains = field(default_factory=BaseGains)
    period_margin: float = 0.8
    perturbations: tuple[tuple[float, int, float, float, float], ...] = ()
    name: str | None = None
    command: str = ''

    @property
    def scenario_name(self) -> str:
        return self.name or f'{self.graph.kind}_{self.robots}'


@dataclass(frozen=True, eq=False)
class Generated:
    """The generated scenario: its YAML ``text``, the validated ``scenario``, the ``gains``
    written (after scaling by ``factor``) and the sampled-data ``analysis`` of those gains."""

    text: str
    scenario: Scenario
    gains: BaseGains
    factor: float
    analysis: PeriodAnalysis


# --- the pieces --------------------------------------------------------------------------------


def _columns(n: int, columns: int | None, what: str) -> int:
    if columns is None:
        return max(1, math.ceil(math.sqrt(n)))
    if columns < 1:
        raise ScenarioError(f'{what}: columns must be >= 1 (got {columns})')
    return columns


def graph_edges(n: int, graph: GraphSpec) -> tuple[tuple[int, int], ...]:
    """Undirected edges (i, j), i < j, of robots 1..n, sorted; the graph is connected."""
    if n < 1:
        raise ScenarioError(f'robots: at least one robot is needed (got {n})')
    kind = graph.kind
    edges: set[tuple[int, int]] = set()
    if kind in ('path', 'ring'):
        edges.update((i, i + 1) for i in range(1, n))
        if kind == 'ring' and n > 2:
            edges.add((1, n))
    elif kind == 'grid':
        cols = _columns(n, graph.columns, 'graph')
        for k in range(n):
            if (k + 1) % cols and k + 1 < n:
                edges.add((k + 1, k + 2))
            if k + cols < n:
                edges.add((k + 1, k + cols + 1))
    elif kind == 'random':
        rng = np.random.default_rng(graph.seed)
        order = [int(i) + 1 for i in rng.permutation(n)]
        for position in range(1, n):
            parent = order[int(rng.integers(position))]
            edges.add(_pair(order[position], parent))
        extra = n // 2 if graph.extra_edges is None else graph.extra_edges
        if extra < 0:
            raise ScenarioError(f'graph: extra_edges must be >= 0 (got {extra})')
        free = [
            (i, j) for i in range(1, n + 1) for j in range(i + 1, n + 1) if (i, j) not in edges
        ]
        if extra > len(free):
            raise ScenarioError(
                f'graph: {extra} extra edges asked for, only {len(free)} pairs are not edges yet'
            )
        for index in rng.choice(len(free), size=extra, replace=False) if extra else ():
            edges.add(free[int(index)])
    else:
        raise ScenarioError(f'graph: unknown kind {kind!r} (choose {", ".join(GRAPHS)})')
    return tuple(sorted(edges))


def _pair(i: int, j: int) -> tuple[int, int]:
    return (i, j) if i < j else (j, i)


def formation_offsets(n: int, shape: ShapeSpec) -> NDArray[np.float64]:
    """Offsets l_i^d ``(n, 2)`` [m; VC frame], row i-1 for robot i, centroid at the origin."""
    if not (math.isfinite(shape.spacing) and shape.spacing > 0.0):
        raise ScenarioError(f'shape: spacing must be a finite number > 0 m (got {shape.spacing})')
    kind, spacing = shape.kind, shape.spacing
    if kind == 'polygon':
        if n <= 2:
            points = np.array([[0.0, spacing * (k - (n - 1) / 2)] for k in range(n)])
        else:
            radius = spacing / (2.0 * math.sin(math.pi / n))
            angles = 2.0 * math.pi * np.arange(n) / n
            points = radius * np.column_stack((np.cos(angles), np.sin(angles)))
    elif kind == 'line':
        points = np.column_stack((np.zeros(n), spacing * (np.arange(n) - (n - 1) / 2.0)))
    elif kind == 'grid':
        cols = _columns(n, shape.columns, 'shape')
        k = np.arange(n)
        points = np.column_stack((-spacing * (k // cols), spacing * (k % cols)))
    elif kind == 'offsets':
        points = np.array(shape.offsets, dtype=float).reshape(-1, 2)
        if points.shape[0] != n:
            raise ScenarioError(f'shape: {points.shape[0]} offsets given for {n} robots')
        if not np.all(np.isfinite(points)):
            raise ScenarioError('shape: every offset must be finite')
    else:
        raise ScenarioError(f'shape: unknown kind {kind!r} (choose {", ".join(SHAPES)})')
    points = points - points.mean(axis=0)
    gaps = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    gaps[np.diag_indices(n)] = np.inf
    if n > 1 and float(np.min(gaps)) < 1e-6:
        first = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
        raise ScenarioError(
            f'shape: robots {first[0] + 1} and {first[1] + 1} have the same offset'
        )
    return np.asarray(points, dtype=np.float64)


def _number(value: float) -> str:
    """A float as a short, exact-enough literal for an expression (12 significant digits)."""
    text = f'{value:.12g}'
    return text if ('.' in text or 'e' in text) else text + '.0'


def _fixed(value: float) -> str:
    """``value`` with 6 decimals, without a negative zero."""
    text = f'{float(value):.6f}'
    return '0.000000' if text == '-0.000000' else text


def default_size(offsets: NDArray[np.float64]) -> float:
    """The trajectory size used when none is given [m]: 3 x the formation radius + 3 m."""
    radius = float(np.max(np.linalg.norm(offsets, axis=1))) if offsets.size else 0.0
    return 3.0 * radius + 3.0


def centre_expressions(trajectory: TrajectorySpec, size: float) -> tuple[str, str, str, str]:
    """``(variant, x(t), y(t), theta(t))``: the VC trajectory as expression texts [m, m, rad].

    ``size`` [m] is the circle's radius or the figure-eight's half-width.
    """
    speed, kind = trajectory.speed, trajectory.kind
    if not (math.isfinite(speed) and speed > 0.0):
        raise ScenarioError(f'trajectory: speed must be a finite number > 0 m/s (got {speed})')
    if not (math.isfinite(size) and size > 0.0):
        raise ScenarioError(f'trajectory: size must be a finite number > 0 m (got {size})')
    if trajectory.theta not in HEADINGS:
        raise ScenarioError(
            f'trajectory: unknown heading {trajectory.theta!r} (choose {", ".join(HEADINGS)})'
        )
    tangent = trajectory.theta == 'tangent'
    if kind == 'circle':
        w = _number(speed / size)
        r = _number(size)
        x, y = f'{r}*sin({w}*t)', f'{r} - {r}*cos({w}*t)'
        theta = f'{w}*t' if tangent else '0.0'
        variant = f'counter-clockwise circle of radius {size:g} m at {speed:g} m/s from the origin'
    elif kind == 'line':
        h = trajectory.heading
        x = f'{_number(speed * math.cos(h))}*t'
        y = f'{_number(speed * math.sin(h))}*t'
        theta = _number(h)
        variant = f'straight line at {speed:g} m/s, heading {h:g} rad'
    elif kind == 'figure8':
        # Lemniscate of Gerono: (A sin s, A/2 sin 2s), s = w t; speed A w at the lobe tips.
        w = _number(speed / size)
        a = _number(size)
        x, y = f'{a}*sin({w}*t)', f'{_number(size / 2)}*sin(2*{w}*t)'
        if tangent:
            # Tangent (cos s, cos 2s) turned by +pi/2 is (-cos 2s, cos s), whose angle stays in
            # (-3pi/4, 3pi/4): the half-angle form 2 atan(b / (|v| + a)) is smooth there.
            theta = (
                f'-pi/2 + 2*atan(cos({w}*t)/(sqrt(cos({w}*t)**2 + cos(2*{w}*t)**2) - '
                f'cos(2*{w}*t)))'
            )
        else:
            theta = '0.0'
        variant = f'figure-eight (Gerono) of half-width {size:g} m, {speed:g} m/s at the tips'
    else:
        raise ScenarioError(
            f'trajectory: unknown kind {kind!r} (choose {", ".join(TRAJECTORIES)})'
        )
    if not tangent and kind != 'line':
        variant += ', constant heading (the formation translates)'
    return variant, x, y, theta


def initial_poses(scenario: Scenario, initial: InitialSpec) -> NDArray[np.float64]:
    """Initial poses ``(N, 3)`` [m, m, rad; world]: each robot's desired pose at t = 0 plus
    Gaussian noise (``initial``), in scenario order."""
    for name in ('position_noise', 'heading_noise'):
        value = getattr(initial, name)
        if not (math.isfinite(value) and value >= 0.0):
            raise ScenarioError(f'initial: {name} must be a finite number >= 0 (got {value})')
    rng = np.random.default_rng(initial.seed)
    out = np.empty((len(scenario.robots), 3))
    for k, i in enumerate(scenario.robot_ids):
        desired = scenario.desired_state(i, 0.0)
        out[k, :2] = desired.position
        out[k, 2] = desired.theta
    noise = rng.standard_normal((len(scenario.robots), 3))
    out[:, :2] += initial.position_noise * noise[:, :2]
    out[:, 2] += initial.heading_noise * noise[:, 2]
    return out


# --- the scenario ------------------------------------------------------------------------------


def _round_down(value: float) -> float:
    """``value`` > 0 rounded down to :data:`GAIN_DIGITS` significant digits."""
    if value <= 0.0:
        return 0.0
    scale = 10.0 ** (GAIN_DIGITS - 1 - math.floor(math.log10(value)))
    return math.floor(value * scale * (1.0 + 1e-12)) / scale


def _check_spec(spec: GenerateSpec) -> None:
    if not 1 <= spec.robots <= MAX_ROBOTS:
        raise ScenarioError(f'robots: must be within 1..{MAX_ROBOTS} (got {spec.robots})')
    if not 0.0 < spec.period_margin <= 1.0:
        raise ScenarioError(f'period_margin must be in (0, 1] (got {spec.period_margin})')
    if not all(math.isfinite(g) and g >= 0.0 for g in spec.gains.values):
        raise ScenarioError(f'gains: every base gain must be finite and >= 0 ({spec.gains})')
    if spec.gains.c_theta <= 0.0:
        raise ScenarioError('gains: c_theta must be > 0')


def _render(
    spec: GenerateSpec,
    edges: Sequence[tuple[int, int]],
    offsets: NDArray[np.float64],
    centre: tuple[str, str, str, str],
    gains: BaseGains,
    poses: NDArray[np.float64],
    header: Sequence[str],
) -> str:
    """The scenario as YAML with unit comments (the layout of config/ten_robots_ring.yaml)."""
    variant, x, y, theta = centre

    def q(text: str) -> str:  # a YAML scalar exactly as given
        return yaml.safe_dump(text, default_style="'", width=10_000).strip().removesuffix('...')

    period_ms = 1e3 / spec.control_rate
    description = (
        f'{spec.robots} unicycles in a {spec.shape.kind} formation ({spec.shape.spacing:g} m '
        f'spacing), {spec.graph.kind} communication graph, virtual centre on a {variant}.'
    )
    lines = [f'# {line}'.rstrip() for text in header for line in textwrap.wrap(text, 96)]
    lines += [
        'format_version: 1           # [-] scenario file format',
        f'name: {q(spec.scenario_name)}',
        'description: >-',
        *(f'  {line}' for line in textwrap.wrap(description, 94)),
        f'duration: {_number(spec.duration)}              # [s]',
        f'control_rate: {_number(spec.control_rate)}          # [Hz] period {period_ms:g} ms',
        'heading_error: unwrapped    # theta_e is a continuous real number (as in the theory)',
        'virtual_centre:',
        f'  variant: {q(variant)}',
        f'  x: {q(x)}          # [m]',
        f'  y: {q(y)}          # [m]',
        f'  theta: {q(theta)}          # [rad]',
        'robots:',
    ]
    g = gains
    for k in range(spec.robots):
        px, py, pt = (_fixed(v) for v in poses[k])
        lx, ly = (_fixed(v) for v in offsets[k])
        lines += [
            f'  - id: {k + 1}',
            f'    initial_pose: [{px}, {py}, {pt}]   # [m, m, rad]',
            f'    gains: {{c_xe: {g.c_xe!r}, c_ye: {g.c_ye!r}, c_theta: {g.c_theta!r}}}'
            '   # [1/s, 1/s, 1/s]',
            f'    offset: {{x: {lx}, y: {ly}}}   # l_{k + 1}^d [m; virtual-centre frame]',
        ]
    lines.append(f'# {spec.graph.kind} graph, {len(edges)} edges; C_ij = C_ji.')
    lines.append('edges:' if edges else 'edges: []')
    lines += [
        f'  - {{between: [{i}, {j}], c_x: {g.c_x!r}, c_y: {g.c_y!r}}}   # [1/s, 1/s]'
        for i, j in edges
    ]
    if spec.perturbations:
        lines.append('perturbations:')
        lines += [
            f'  - {{time: {_number(t)}, robot: {r}, dx: {_number(dx)}, dy: {_number(dy)}, '
            f'dtheta: {_number(dth)}}}   # [s, -, m, m, rad]'
            for t, r, dx, dy, dth in spec.perturbations
        ]
    return '\n'.join(lines) + '\n'


def _parse(text: str, source: str, *, check_period: bool) -> Scenario:
    return parse_scenario(yaml.safe_load(text), source, text=text, check_period=check_period)


def generate(spec: GenerateSpec, source: str = '<generated>') -> Generated:
    """The scenario of ``spec``, validated (see the module docstring); ``source`` names it in
    error messages (e.g. the file it is about to be written to)."""
    _check_spec(spec)
    n = spec.robots
    edges = graph_edges(n, spec.graph)
    shape = spec.shape
    if shape.kind == 'grid' and shape.columns is None and spec.graph.kind == 'grid':
        shape = replace(shape, columns=spec.graph.columns)
    offsets = formation_offsets(n, shape)
    size = spec.trajectory.size if spec.trajectory.size is not None else default_size(offsets)
    centre = centre_expressions(spec.trajectory, size)
    period = 1.0 / spec.control_rate

    zero = np.zeros((n, 3))
    header = [f'Generated by: {spec.command}'] if spec.command else []
    draft = _parse(
        _render(spec, edges, offsets, centre, spec.gains, zero, header), source, check_period=False
    )
    poses = initial_poses(draft, spec.initial)

    factor = 1.0
    gains = spec.gains
    for _ in range(MAX_REFINEMENTS):
        analysis = period_analysis(draft)
        if period <= spec.period_margin * analysis.limit:
            break
        factor *= 0.98 * spec.period_margin * analysis.limit / period
        gains = spec.gains.scaled(factor)
        if gains.c_theta <= 0.0:
            break
        draft = _parse(
            _render(spec, edges, offsets, centre, gains, zero, header), source, check_period=False
        )
    else:
        analysis = period_analysis(draft)
    if not period <= spec.period_margin * analysis.limit:
        raise ScenarioError(
            f'{source}: no gain factor makes the control period {period * 1e3:g} ms stable '
            f'(max stable period {analysis.limit * 1e3:.4g} ms at factor {factor:.3g}): raise '
            'control_rate'
        )
    header += [
        f'Gains: the base gains {_gain_text(spec.gains)} x {factor:.4g} (rounded down), so that '
        f'the control period {period * 1e3:g} ms is at most {spec.period_margin:g} x the max '
        f'stable period {analysis.limit * 1e3:.4g} ms (formation_ctrl.core.scenario.'
        f'period_analysis; fastest mode {analysis.rho:.4g} 1/s).',
        f'Initial poses: the desired poses at t = 0 plus N(0, {spec.initial.position_noise:g} m) '
        f'per axis and N(0, {spec.initial.heading_noise:g} rad), seed {spec.initial.seed}.',
    ]
    text = _render(spec, edges, offsets, centre, gains, poses, header)
    scenario = _parse(text, source, check_period=True)
    return Generated(text, scenario, gains, factor, period_analysis(scenario))


def _gain_text(gains: BaseGains) -> str:
    return (
        f'(c_xe, c_ye, c_theta; c_x, c_y) = ({gains.c_xe:g}, {gains.c_ye:g}, {gains.c_theta:g}; '
        f'{gains.c_x:g}, {gains.c_y:g})'
    )
