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

Both return a :class:`RunResult` sampled at the control-step times, with the inputs applied
(after the limits), the law's inputs before them and, per robot and step, whether a limit
acted. In continuous time the limits act inside the right-hand side (a robot never moves
faster than it can) and the flags are those of the output times.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from formation_ctrl.core.control_law import tracking_error
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.kinematics import arc_step, unicycle_rhs
from formation_ctrl.core.laws import law_control, law_lyapunov, law_mu
from formation_ctrl.core.limits import saturate
from formation_ctrl.core.scenario import Perturbation, Scenario
from formation_ctrl.core.scenario import check_period as _check_period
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
    before they existed).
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
            )


class _Law:
    """Evaluates every robot's law at one time with the controller's sequence of calls."""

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

    def __call__(
        self, t: float, poses: NDArray[np.float64]
    ) -> tuple[
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.float64],
        NDArray[np.bool_],
    ]:
        """``(errors (2,N), heading_errors (N,), inputs (2,N), law inputs (2,N), saturated
        (N,))`` for ``poses (3,N)`` at t: each controller's calls, then the simulator's
        limits."""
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
        for k, rid in enumerate(self.ids):
            law = self.laws[k]
            m = law_mu(law, errors[rid], errors, self.gains[k], self.couplings[k])
            v, omega = law_control(law, columns[k], desired[k], heading[k], m, self.gains[k])
            law_inputs.append((v, omega))
            sv, sw, flag = saturate(v, omega, self.limits[k])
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


def simulate_sampled(
    scenario: Scenario,
    period_ns: int | None = None,
    t_end: float | None = None,
    *,
    check_period: bool = True,
    progress: Progress | None = None,
) -> RunResult:
    """Sampled-data run: zero-order hold of (v, omega) over each period, exact arcs.

    ``period_ns`` defaults to the scenario's control period, ``t_end`` [s] to its duration.
    A period longer than :func:`~formation_ctrl.core.scenario.max_stable_period` is a
    :class:`~formation_ctrl.core.errors.ScenarioError` unless ``check_period=False`` (the
    documented override for experiments that want to see the divergence). ``progress`` is
    called with the current time [s] about once per simulated second.
    """
    pns = scenario.period_ns if period_ns is None else int(period_ns)
    if pns < 1:
        raise FormationError(f'period_ns must be >= 1 (got {pns})')
    if check_period:
        _check_period(scenario, pns)
    end = scenario.duration if t_end is None else float(t_end)
    last = _step_count(end, pns)
    law = _Law(scenario)
    n = len(scenario.robots)
    dt = pns * 1e-9
    jumps = scenario.perturbation_steps(pns)
    edges, gains, ids = scenario.edges, scenario.gains, scenario.robot_ids
    t = np.empty(last + 1)
    poses = np.empty((last + 1, 3, n))
    errors = np.empty((last + 1, 2, n))
    heading = np.empty((last + 1, n))
    inputs = np.empty((last + 1, 2, n))
    law_inputs = np.empty((last + 1, 2, n))
    saturated = np.zeros((last + 1, n), dtype=bool)
    lyap = np.empty(last + 1)
    q = _initial_poses(scenario)
    kind = law.laws[0]
    every = max(1, round(1e9 / pns))
    diverged = False
    count = last + 1
    for k in range(last + 1):
        tk = step_time(k, pns)
        if k in jumps:
            _perturb(scenario, q, jumps[k])
        e, th_e, u, u_law, acted = law(tk, q)
        t[k] = tk
        poses[k] = q
        errors[k] = e
        heading[k] = th_e
        inputs[k] = u
        law_inputs[k] = u_law
        saturated[k] = acted
        lyap[k] = law_lyapunov(kind, e, th_e, gains, edges, robot_ids=ids)
        if not (np.all(np.isfinite(u)) and np.max(np.abs(e)) < DIVERGENCE_LIMIT):
            diverged = True
            count = k + 1
            break
        if progress is not None and k % every == 0:
            progress(tk)
        q = arc_step(q, u[0], u[1], dt)
        if not np.all(np.isfinite(q)):
            diverged = True
            count = k + 1
            break
    return RunResult(
        t[:count],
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
    )


def simulate_continuous(
    scenario: Scenario,
    t_end: float | None = None,
    *,
    output_period_ns: int | None = None,
    method: str = 'DOP853',
    rtol: float = 1e-10,
    atol: float = 1e-12,
    progress: Progress | None = None,
) -> RunResult:
    """Continuous-time run of the closed loop (1), (7), (8) with ``solve_ivp``.

    Output at t_k = step_time(k, output_period_ns) for t_k <= t_end (default: the scenario's
    control period and duration). Perturbations are applied at their exact times by restarting
    the integration; the output at a perturbation time shows the perturbed state. ``progress``
    is called with the simulated time [s] about once per simulated second.
    """
    pns = scenario.period_ns if output_period_ns is None else int(output_period_ns)
    end = scenario.duration if t_end is None else float(t_end)
    last = _step_count(end, pns)
    times = np.array([step_time(k, pns) for k in range(last + 1)])
    law = _Law(scenario)
    n = len(scenario.robots)
    mark = [0.0]

    def rhs(tt: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        q = y.reshape(3, n)
        u = law(tt, q)[2]
        if progress is not None and tt >= mark[0] + 1.0:
            mark[0] = math.floor(tt)
            progress(tt)
        return unicycle_rhs(q, u).reshape(-1)

    breaks = sorted({p.time for p in scenario.perturbations if p.time <= end})
    q = _initial_poses(scenario)
    poses = np.empty((last + 1, 3, n))
    start = 0.0
    for stop in [*breaks, math.inf]:
        upper = min(stop, end)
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
    lyap = np.empty(last + 1)
    kind = law.laws[0]
    for k, tk in enumerate(times):
        e, th_e, u, u_law, acted = law(float(tk), poses[k])
        errors[k], heading[k], inputs[k] = e, th_e, u
        law_inputs[k], saturated[k] = u_law, acted
        lyap[k] = law_lyapunov(
            kind, e, th_e, scenario.gains, scenario.edges, robot_ids=scenario.robot_ids
        )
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
