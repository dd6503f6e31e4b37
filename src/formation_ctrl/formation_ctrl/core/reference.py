"""Reference simulators of the closed loop (1), (7), (8): continuous time and sampled data.

* :func:`simulate_continuous` integrates the closed loop with scipy's ``solve_ivp`` (DOP853,
  rtol 1e-10, atol 1e-12 by default); perturbations split the integration into pieces.
* :func:`simulate_sampled` holds ``(v, omega)`` over each control period and moves every robot
  exactly along the resulting arc (:func:`formation_ctrl.core.kinematics.arc_step`). Each robot's
  control is computed with exactly the calls a distributed controller node makes::

      ref = centre.reference(t_k)
      desired = desired_state(ref, *offset.evaluate(t_k), heading=track_i, t=t_k)
      e_i, theta_e = tracking_error(pose_i, desired, wrap)
      mu_i = law_mu(law_i, e_i, {j: e_j for the neighbours}, gains, couplings)
      v, omega = law_control(law_i, pose_i, desired, theta_e, mu_i, gains)
      v, omega, acted = saturate(v, omega, limits_i)             # the controller's limits

  then, as the simulator does with the commands it holds, ``scenario.fleet_limits().apply``
  (the same saturation: a no-op on commands the controllers already saturated), with
  t_k = step_time(k, period_ns) = (k * period_ns) * 1e-9 and track_i =
  ``scenario.heading_track(i)`` (the desired heading continued along time, a pure function of
  t: the continuous run's solver may evaluate the right-hand side at any times, in any order).

  With a safety filter (``scenario.safety``), each robot's saturated command then goes through
  :func:`~formation_ctrl.core.safety.safety_filter`, sensing the other robots' poses of the same
  step within the sensing radius (:func:`~formation_ctrl.core.safety.sensed_within`), exactly
  as a controller does with the poses it senses.

Formation changes: both simulators take a
:class:`~formation_ctrl.core.scenario.schedule.FormationSchedule` (default: the scenario's own
``changes``; pass one with changes accepted at run time to replay them) and compute every step
with the configuration in effect at it (:meth:`FormationSchedule.configuration`: its gains,
couplings, offsets and heading tracks, and V with its gains and edges); on a grid other than the
scenario's, a change acts at the first step at or after its step time.

Both return a :class:`RunResult` sampled at the control-step times, with the inputs applied
(after the limits), the law's inputs before them and, per robot and step, whether a limit
acted (and whether the safety filter changed the command or fell back to a stop). In continuous
time the limits and the filter act inside the right-hand side (a robot never moves faster than
it can) and the flags are those of the output times.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from formation_ctrl.core.control_law import tracking_error
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.kinematics import arc_step, unicycle_rhs
from formation_ctrl.core.laws import law_control, law_lyapunov, law_mu
from formation_ctrl.core.limits import saturate
from formation_ctrl.core.safety import safety_filter, sensed_within
from formation_ctrl.core.scenario import FormationSchedule, Perturbation, Scenario, schedule_of
from formation_ctrl.core.scenario import check_period as _check_period
from formation_ctrl.core.scenario.grid import step_at_or_after
from formation_ctrl.core.timebase import step_time
from formation_ctrl.core.trajectory import desired_state

__all__ = [
    'DIVERGENCE_LIMIT',
    'RunResult',
    'max_coordination_error',
    'max_tracking_error',
    'settling_time',
    'simulate_continuous',
    'simulate_sampled',
]

#: A sampled run stops (``diverged=True``) when a tracking error exceeds this [m].
DIVERGENCE_LIMIT = 1e4

Progress = Callable[[float], None]


@dataclass(frozen=True, eq=False)
class RunResult:
    """A simulated run at K output times; arrays over robots follow ``robot_ids``.

    ``t (K,)`` [s]; ``poses (K, 3, N)`` [m, m, rad; world]; ``errors (K, 2, N)`` e_i [m; world];
    ``heading_errors (K, N)`` theta_i^e [rad]; ``inputs (K, 2, N)`` (v [m/s], omega [rad/s]);
    ``V (K,)`` eq. (9); ``robot_ids (N,)``. ``mode`` is ``'continuous'`` or ``'sampled'``,
    ``period_ns`` the control (or output) period, ``diverged`` True when a sampled run was
    stopped early because an error exceeded :data:`DIVERGENCE_LIMIT` or became non-finite (the
    arrays then end at the last finite step). ``law_inputs (K, 2, N)`` are the law's commands
    before the limits and ``saturated (K, N)`` whether a limit changed them (None in runs saved
    before they existed). With a safety filter: ``safety_distance`` [m] its min_distance (0:
    no filter), ``filtered (K, N)`` whether it changed the command, ``fallback (K, N)`` whether
    its QP was infeasible and the robot stopped. ``change_times (P,)`` [s]: the sample times at
    which a formation change took effect (empty: none).
    """

    t: NDArray[np.float64]
    poses: NDArray[np.float64]
    errors: NDArray[np.float64]
    heading_errors: NDArray[np.float64]
    inputs: NDArray[np.float64]
    V: NDArray[np.float64]  # noqa: N815 (the paper's name)
    robot_ids: NDArray[np.int64]
    mode: str = 'sampled'
    period_ns: int = 0
    diverged: bool = False
    scenario_name: str = ''
    law_inputs: NDArray[np.float64] | None = None
    saturated: NDArray[np.bool_] | None = None
    safety_distance: float = 0.0
    filtered: NDArray[np.bool_] | None = None
    fallback: NDArray[np.bool_] | None = None
    change_times: NDArray[np.float64] | None = None

    def saturation_counts(self) -> NDArray[np.int64]:
        """Steps in which a limit acted, per robot ``(N,)`` (zeros without the flags)."""
        if self.saturated is None:
            return np.zeros(self.robot_ids.size, dtype=np.int64)
        return np.asarray(np.count_nonzero(self.saturated, axis=0), dtype=np.int64)

    def column(self, robot_id: int) -> int:
        """Column of robot ``robot_id`` in the arrays."""
        matches = np.flatnonzero(self.robot_ids == robot_id)
        if matches.size != 1:
            raise FormationError(f'no robot {robot_id} in this run')
        return int(matches[0])

    def save(self, path: str | Path) -> None:
        """Write the run to an ``.npz`` file (numpy arrays only, no pickling)."""
        arrays: dict[str, NDArray[Any]] = {
            't': self.t,
            'poses': self.poses,
            'errors': self.errors,
            'heading_errors': self.heading_errors,
            'inputs': self.inputs,
            'V': self.V,
            'robot_ids': self.robot_ids,
            'mode': np.array(self.mode),
            'period_ns': np.array(self.period_ns, dtype=np.int64),
            'diverged': np.array(self.diverged),
            'scenario_name': np.array(self.scenario_name),
        }
        if self.law_inputs is not None:
            arrays['law_inputs'] = self.law_inputs
        if self.saturated is not None:
            arrays['saturated'] = self.saturated
        if self.safety_distance:
            arrays['safety_distance'] = np.array(self.safety_distance)
        for key in ('filtered', 'fallback', 'change_times'):
            value = getattr(self, key)
            if value is not None:
                arrays[key] = value
        np.savez(path, allow_pickle=False, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> RunResult:
        """Read a run written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as data:
            return cls(
                t=data['t'],
                poses=data['poses'],
                errors=data['errors'],
                heading_errors=data['heading_errors'],
                inputs=data['inputs'],
                V=data['V'],
                robot_ids=data['robot_ids'],
                mode=str(data['mode']),
                period_ns=int(data['period_ns']),
                diverged=bool(data['diverged']),
                scenario_name=str(data['scenario_name']),
                law_inputs=data['law_inputs'] if 'law_inputs' in data else None,
                saturated=data['saturated'] if 'saturated' in data else None,
                safety_distance=(
                    float(data['safety_distance']) if 'safety_distance' in data else 0.0
                ),
                filtered=data['filtered'] if 'filtered' in data else None,
                fallback=data['fallback'] if 'fallback' in data else None,
                change_times=data['change_times'] if 'change_times' in data else None,
            )


Step = tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.bool_],
]


class _Law:
    """Evaluates every robot's law at one time with the controller's sequence of calls
    (one configuration of the schedule)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.ids = scenario.robot_ids
        self.offsets = [r.offset for r in scenario.robots]
        self.tracks = [scenario.heading_track(i) for i in self.ids]
        self.gains = scenario.gains
        self.couplings = [scenario.couplings(i) for i in self.ids]
        self.wrap = scenario.wrap_heading_error
        self.laws = [r.law for r in scenario.robots]
        self.limits = scenario.limits
        self.fleet = scenario.fleet_limits()
        self.safety = scenario.safety
        self.edges = scenario.edges
        self.filtered = np.zeros(len(self.ids), dtype=bool)
        self.fallback = np.zeros(len(self.ids), dtype=bool)

    def __call__(self, t: float, poses: NDArray[np.float64]) -> Step:
        """``(errors (2,N), heading_errors (N,), inputs (2,N), law inputs (2,N), saturated
        (N,))`` for ``poses (3,N)`` at t: each controller's calls (law, limits, safety filter),
        then the simulator's limits. The safety filter's flags of the call are left in
        :attr:`filtered` and :attr:`fallback` ``(N,)``."""
        ref = self.scenario.virtual_centre.reference(t)
        columns = np.asarray(poses, dtype=np.float64).T.tolist()
        desired = []
        errors: dict[int, NDArray[np.float64]] = {}
        heading = []
        for k, rid in enumerate(self.ids):
            d = desired_state(ref, *self.offsets[k].evaluate(t), heading=self.tracks[k], t=t)
            e, th_e = tracking_error(columns[k], d, self.wrap)
            desired.append(d)
            errors[rid] = e
            heading.append(th_e)
        inputs = []
        law_inputs = []
        acted = []
        n = len(self.ids)
        filtered = self.filtered = np.zeros(n, dtype=bool)
        fallback = self.fallback = np.zeros(n, dtype=bool)
        for k, rid in enumerate(self.ids):
            law = self.laws[k]
            m = law_mu(law, errors[rid], errors, self.gains[k], self.couplings[k])
            v, omega = law_control(law, columns[k], desired[k], heading[k], m, self.gains[k])
            law_inputs.append((v, omega))
            sv, sw, flag = saturate(v, omega, self.limits[k])
            if self.safety is not None:
                others = [(self.ids[j], columns[j]) for j in range(n) if j != k]
                sensed = sensed_within(columns[k], others, self.safety.sensing_radius)
                out = safety_filter(columns[k], sv, sw, sensed, self.safety, self.limits[k])
                sv, sw = out.v, out.omega
                filtered[k], fallback[k] = out.filtered, out.fallback
            inputs.append((sv, sw))
            acted.append(flag)
        held, by_sim = self.fleet.apply(np.array(inputs).T)
        return (
            np.array([errors[rid] for rid in self.ids]).T,
            np.array(heading),
            held,
            np.array(law_inputs).T,
            np.asarray(np.array(acted, dtype=bool) | by_sim, dtype=np.bool_),
        )


def _laws(
    scenario: Scenario, schedule: FormationSchedule | None
) -> tuple[list[_Law], tuple[float, ...]]:
    """One :class:`_Law` per configuration of the schedule (default: the scenario's) and the
    times [s] at which configurations 1.. take effect."""
    chosen = schedule_of(scenario) if schedule is None else schedule
    if chosen.scenario is not scenario:
        raise FormationError(
            f'the schedule is of scenario {chosen.scenario.source!r}, not {scenario.source!r}'
        )
    return [_Law(cfg) for cfg in chosen.configurations], chosen.change_times


def _initial_poses(scenario: Scenario) -> NDArray[np.float64]:
    return np.stack([np.array(r.initial_pose, dtype=np.float64) for r in scenario.robots], axis=1)


def _step_count(t_end: float, period_ns: int) -> int:
    """Number of the last step k with t_k <= t_end (up to 1e-9 s)."""
    k = math.floor(t_end * 1e9 / period_ns + 1e-6)
    while k > 0 and step_time(k, period_ns) > t_end + 1e-9:
        k -= 1
    return k


def _perturb(
    scenario: Scenario, poses: NDArray[np.float64], perturbations: Sequence[Perturbation]
) -> None:
    """Displace the robots named by ``perturbations`` in ``poses (3, N)`` (in place)."""
    for p in perturbations:
        col = scenario.index(p.robot)
        poses[:, col] += (p.dx, p.dy, p.dtheta)


def _switches(times: Sequence[float], pns: int) -> dict[int, int]:
    """``{k: configuration}``: each change at the first step k of the run's grid at or after
    its time (the last of several at the same k wins)."""
    return {step_at_or_after(t, pns): n + 1 for n, t in enumerate(times)}


def simulate_sampled(
    scenario: Scenario,
    period_ns: int | None = None,
    t_end: float | None = None,
    *,
    check_period: bool = True,
    progress: Progress | None = None,
    schedule: FormationSchedule | None = None,
    first_step: int = 0,
    initial_poses: ArrayLike | None = None,
) -> RunResult:
    """Sampled-data run: zero-order hold of (v, omega) over each period, exact arcs.

    ``period_ns`` defaults to the scenario's control period, ``t_end`` [s] to its duration.
    A period longer than :func:`~formation_ctrl.core.scenario.max_stable_period` is a
    :class:`~formation_ctrl.core.errors.ScenarioError` unless ``check_period=False`` (the
    documented override for experiments that want to see the divergence). ``progress`` is
    called with the current time [s] about once per simulated second. ``schedule``: the
    formation changes (default: the scenario's own). ``first_step`` and ``initial_poses (3, N)``
    start the run at a later step from a given state (default: step 0 from the initial poses;
    the perturbations and changes of earlier steps are not applied).
    """
    pns = scenario.period_ns if period_ns is None else int(period_ns)
    if pns < 1:
        raise FormationError(f'period_ns must be >= 1 (got {pns})')
    if check_period:
        _check_period(scenario, pns)
    end = scenario.duration if t_end is None else float(t_end)
    last = _step_count(end, pns)
    first = int(first_step)
    if not 0 <= first <= last:
        raise FormationError(f'first_step must be within [0, {last}] (got {first_step})')
    laws, change_times = _laws(scenario, schedule)
    switches = _switches(change_times, pns)
    current = max((c for k, c in switches.items() if k <= first), default=0)
    law = laws[current]
    n = len(scenario.robots)
    dt = pns * 1e-9
    jumps = scenario.perturbation_steps(pns)
    ids = scenario.robot_ids
    size = last - first + 1
    t = np.empty(size)
    poses = np.empty((size, 3, n))
    errors = np.empty((size, 2, n))
    heading = np.empty((size, n))
    inputs = np.empty((size, 2, n))
    law_inputs = np.empty((size, 2, n))
    saturated = np.zeros((size, n), dtype=bool)
    filtered = np.zeros((size, n), dtype=bool)
    fallback = np.zeros((size, n), dtype=bool)
    lyap = np.empty(size)
    if initial_poses is None:
        q = _initial_poses(scenario)
    else:
        q = np.array(initial_poses, dtype=np.float64)
        if q.shape != (3, n):
            raise FormationError(f'initial_poses of shape {q.shape}, need (3, {n})')
    kind = laws[0].laws[0]
    every = max(1, round(1e9 / pns))
    diverged = False
    count = size
    for k in range(first, last + 1):
        row = k - first
        tk = step_time(k, pns)
        if k in jumps:
            _perturb(scenario, q, jumps[k])
        if k in switches and k > first:
            law = laws[switches[k]]
        e, th_e, u, u_law, acted = law(tk, q)
        t[row] = tk
        poses[row] = q
        errors[row] = e
        heading[row] = th_e
        inputs[row] = u
        law_inputs[row] = u_law
        saturated[row] = acted
        filtered[row] = law.filtered
        fallback[row] = law.fallback
        lyap[row] = law_lyapunov(kind, e, th_e, law.gains, law.edges, robot_ids=ids)
        if not (np.all(np.isfinite(u)) and np.max(np.abs(e)) < DIVERGENCE_LIMIT):
            diverged = True
            count = row + 1
            break
        if progress is not None and k % every == 0:
            progress(tk)
        q = arc_step(q, u[0], u[1], dt)
        if not np.all(np.isfinite(q)):
            diverged = True
            count = row + 1
            break
    safety = scenario.safety
    shown = t[:count]
    return RunResult(
        shown,
        poses[:count],
        errors[:count],
        heading[:count],
        inputs[:count],
        lyap[:count],
        np.array(ids, dtype=np.int64),
        mode='sampled',
        period_ns=pns,
        diverged=diverged,
        scenario_name=scenario.name,
        law_inputs=law_inputs[:count],
        saturated=saturated[:count],
        safety_distance=safety.min_distance if safety is not None else 0.0,
        filtered=filtered[:count] if safety is not None else None,
        fallback=fallback[:count] if safety is not None else None,
        change_times=_applied(switches, first, pns, shown),
    )


def _applied(
    switches: dict[int, int], first: int, pns: int, shown: NDArray[np.float64]
) -> NDArray[np.float64] | None:
    """The sample times of the changes that took effect within the run (None: none)."""
    if not switches:
        return None
    times = [step_time(k, pns) for k in sorted(switches) if k > first]
    return np.array([x for x in times if shown.size and x <= shown[-1]], dtype=np.float64)


def simulate_continuous(
    scenario: Scenario,
    t_end: float | None = None,
    *,
    output_period_ns: int | None = None,
    method: str = 'DOP853',
    rtol: float = 1e-10,
    atol: float = 1e-12,
    progress: Progress | None = None,
    schedule: FormationSchedule | None = None,
) -> RunResult:
    """Continuous-time run of the closed loop (1), (7), (8) with ``solve_ivp``.

    Output at t_k = step_time(k, output_period_ns) for t_k <= t_end (default: the scenario's
    control period and duration). Perturbations are applied at their exact times by restarting
    the integration; the output at a perturbation time shows the perturbed state. Formation
    changes (``schedule``, default the scenario's) restart it too, at their step times.
    ``progress`` is called with the simulated time [s] about once per simulated second.
    """
    pns = scenario.period_ns if output_period_ns is None else int(output_period_ns)
    end = scenario.duration if t_end is None else float(t_end)
    last = _step_count(end, pns)
    times = np.array([step_time(k, pns) for k in range(last + 1)])
    laws, change_times = _laws(scenario, schedule)
    n = len(scenario.robots)
    mark = [0.0]
    active = [laws[0]]

    def rhs(tt: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        q = y.reshape(3, n)
        u = active[0](tt, q)[2]
        if progress is not None and tt >= mark[0] + 1.0:
            mark[0] = math.floor(tt)
            progress(tt)
        return unicycle_rhs(q, u).reshape(-1)

    def configuration(tt: float) -> _Law:
        return laws[bisect.bisect_right(change_times, tt)]

    jumps = {p.time for p in scenario.perturbations if p.time <= end}
    breaks = sorted(jumps | {c for c in change_times if 0.0 < c <= end})
    q = _initial_poses(scenario)
    poses = np.empty((last + 1, 3, n))
    start = 0.0
    for stop in [*breaks, math.inf]:
        upper = min(stop, end)
        active[0] = configuration(start)
        if stop == math.inf:
            mask = times >= start
        else:
            mask = (times >= start) & (times < stop)
        if upper > start:
            sol = solve_ivp(
                rhs,
                (start, upper),
                q.reshape(-1),
                method=method,
                rtol=rtol,
                atol=atol,
                dense_output=True,
            )
            if not sol.success:
                raise FormationError(f'solve_ivp failed at t={sol.t[-1]}: {sol.message}')
            if np.any(mask):
                poses[mask] = sol.sol(times[mask]).T.reshape(-1, 3, n)
            q = sol.y[:, -1].reshape(3, n).copy()
        elif np.any(mask):
            poses[mask] = q
        if stop == math.inf:
            break
        _perturb(scenario, q, [p for p in scenario.perturbations if p.time == stop])
        start = stop
    errors = np.empty((last + 1, 2, n))
    heading = np.empty((last + 1, n))
    inputs = np.empty((last + 1, 2, n))
    law_inputs = np.empty((last + 1, 2, n))
    saturated = np.zeros((last + 1, n), dtype=bool)
    filtered = np.zeros((last + 1, n), dtype=bool)
    fallback = np.zeros((last + 1, n), dtype=bool)
    lyap = np.empty(last + 1)
    kind = laws[0].laws[0]
    for k, tk in enumerate(times):
        law = configuration(float(tk))
        e, th_e, u, u_law, acted = law(float(tk), poses[k])
        errors[k], heading[k], inputs[k] = e, th_e, u
        law_inputs[k], saturated[k] = u_law, acted
        filtered[k], fallback[k] = law.filtered, law.fallback
        lyap[k] = law_lyapunov(kind, e, th_e, law.gains, law.edges, robot_ids=scenario.robot_ids)
    safety = scenario.safety
    applied = [c for c in change_times if c <= times[-1]]
    return RunResult(
        times,
        poses,
        errors,
        heading,
        inputs,
        lyap,
        np.array(scenario.robot_ids, dtype=np.int64),
        mode='continuous',
        period_ns=pns,
        diverged=False,
        scenario_name=scenario.name,
        law_inputs=law_inputs,
        saturated=saturated,
        safety_distance=safety.min_distance if safety is not None else 0.0,
        filtered=filtered if safety is not None else None,
        fallback=fallback if safety is not None else None,
        change_times=np.array(applied, dtype=np.float64) if change_times else None,
    )


def max_tracking_error(result: RunResult) -> NDArray[np.float64]:
    """max_i |e_i| [m] at every output time, shape (K,)."""
    return np.asarray(np.linalg.norm(result.errors, axis=1).max(axis=1), dtype=np.float64)


def max_coordination_error(
    result: RunResult, groups: Sequence[Sequence[int]] | None = None
) -> NDArray[np.float64]:
    """max |sigma_ij| = max |e_i - e_j| [m] over pairs inside each group, shape (K,).

    ``groups`` are tuples of robot ids (e.g. ``Scenario.components()``); default: one group of
    all robots. Groups of one robot contribute nothing; the result is 0 if no pair exists.
    """
    ids = [int(i) for i in result.robot_ids]
    chosen = [ids] if groups is None else [list(g) for g in groups]
    out = np.zeros(result.t.shape)
    for group in chosen:
        cols = [result.column(i) for i in group]
        for a_pos, a in enumerate(cols):
            for b in cols[a_pos + 1 :]:
                sigma = np.linalg.norm(result.errors[:, :, a] - result.errors[:, :, b], axis=1)
                out = np.maximum(out, sigma)
    return out


def settling_time(
    t: NDArray[np.float64],
    values: NDArray[np.float64],
    threshold: float,
    start: float = -math.inf,
    stop: float = math.inf,
) -> float | None:
    """First output time in [start, stop) from which ``values`` stay below ``threshold``.

    ``t (K,)`` [s], ``values (K,)``; the check covers the samples with start <= t < stop.
    Returns None if the last sample of that window is not below the threshold (or the window
    is empty).
    """
    mask = (t >= start) & (t < stop)
    if not np.any(mask):
        return None
    times = t[mask]
    above = np.flatnonzero(~(values[mask] < threshold))
    if above.size == 0:
        return float(times[0])
    if above[-1] == times.size - 1:
        return None
    return float(times[above[-1] + 1])
