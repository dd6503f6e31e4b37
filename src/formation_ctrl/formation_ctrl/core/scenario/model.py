"""What a validated scenario is: its robots, edges, perturbations and the :class:`Scenario`."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.core.bounded_law import APrioriBounds
from formation_ctrl.core.control_law import Coupling, RobotGains
from formation_ctrl.core.errors import FormationError, shorten
from formation_ctrl.core.laws import ControlLaw
from formation_ctrl.core.limits import FleetLimits, Limits
from formation_ctrl.core.safety import SafetySettings
from formation_ctrl.core.scenario.bounds import MIN_DESIRED_SPEED
from formation_ctrl.core.scenario.checks import sample_robots
from formation_ctrl.core.scenario.grid import grid, grid_count, step_at_or_after
from formation_ctrl.core.trajectory import (
    DesiredState,
    HeadingTrack,
    Offset,
    SampledDesired,
    VirtualCentre,
    desired_state,
)
from formation_ctrl.core.trajectory import sample_desired as _sample_desired

if TYPE_CHECKING:
    from formation_ctrl.core.scenario.changes import FormationChange

__all__ = ['Edge', 'PeriodAnalysis', 'Perturbation', 'RobotSpec', 'Scenario', 'components']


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
    lost (see :func:`hypothesis_warnings`; those of the changed configurations too);
    ``digest`` the :func:`scenario_digest` of ``text`` ('' without text); ``trusted`` is True
    when the per-step checks were skipped because the caller vouched for the digest;
    ``safety`` the fleet's collision-avoidance filter (None: none); ``changes`` the scheduled
    formation changes as parsed (:mod:`formation_ctrl.core.scenario.changes`; the configurations
    they make are those of :func:`~formation_ctrl.core.scenario.schedule.schedule_of`).

    A changed configuration of a schedule is a Scenario too: the same fleet with the gains,
    offsets and edges in effect from its ``first_step`` on, validated over steps
    first_step..K, and ``previous`` the configuration before it (whose heading tracks it
    continues; a robot whose offset did not change keeps its track object).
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
    safety: SafetySettings | None = None
    changes: tuple[FormationChange, ...] = ()
    first_step: int = 0
    previous: Scenario | None = field(default=None, repr=False)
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
            sample_robots(self, [self.index(robot_id)])
        return bounds[robot_id]

    @property
    def is_coordination(self) -> bool:
        """True when every C_i^e = 0 (the coordination law (13)-(14))."""
        return all(r.gains.c_xe == 0.0 and r.gains.c_ye == 0.0 for r in self.robots)

    @property
    def step_count(self) -> int:
        """K: the last control step, the first with t_K >= duration (the grid is 0..K)."""
        return grid_count(self.duration, self.period_ns)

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
        return components(self.robot_ids, [(e.i, e.j) for e in self.edges if e.c_x or e.c_y])

    def heading_track(self, robot_id: int) -> HeadingTrack:
        """The continued desired heading of robot ``robot_id`` (built once, then cached)."""
        k = self.index(robot_id)
        tracks: dict[int, HeadingTrack] = self._cache.setdefault('tracks', {})
        if robot_id not in tracks:
            inherited = self.inherited_track(robot_id)
            if inherited is not None:
                tracks[robot_id] = inherited
            else:
                sample_robots(self, [k])
        return tracks[robot_id]

    def inherited_track(self, robot_id: int) -> HeadingTrack | None:
        """The previous configuration's track of robot ``robot_id`` when its offset is the same
        object here (then this configuration continues it unchanged), else None."""
        before = self.previous
        if before is None or before.robot(robot_id).offset is not self.robot(robot_id).offset:
            return None
        return before.heading_track(robot_id)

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
        """The control-step times t_0..t_K [s] at which the trajectories are checked (from
        t_first_step for a changed configuration)."""
        return grid(self.first_step, self.step_count, self.period_ns)

    def perturbation_steps(self, period_ns: int | None = None) -> dict[int, list[Perturbation]]:
        """``{k: [Perturbation, ...]}``: each perturbation at the first step k with t_k >= time.

        ``period_ns`` defaults to the scenario's control period.
        """
        pns = self.period_ns if period_ns is None else int(period_ns)
        out: dict[int, list[Perturbation]] = {}
        for p in self.perturbations:
            out.setdefault(step_at_or_after(p.time, pns), []).append(p)
        return out


def components(ids: Sequence[int], pairs: Sequence[tuple[int, int]]) -> list[tuple[int, ...]]:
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
