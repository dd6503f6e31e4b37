"""The per-step checks of the desired trajectories (and what they leave in the cache).

At every control step of the run, per robot: finite values within the bounds, the desired
speed away from zero (with a bound between steps), a desired heading that turns by less than
MAX_TURN_PER_STEP per step, the desired inputs inside the robot's limits, and the bounded law's
a-priori bounds inside them. The heading tracks, the largest desired speeds and the a-priori
bounds are cached on the scenario (``_cache``) for the period bound and the controllers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.core.bounded_law import APrioriBounds, a_priori_bounds, gradient_bound
from formation_ctrl.core.errors import ExpressionError, ScenarioError
from formation_ctrl.core.scenario.bounds import (
    MAX_ANGLE,
    MAX_COORDINATE,
    MAX_DERIVATIVE,
    MAX_TURN_PER_STEP,
)
from formation_ctrl.core.scenario.grid import chunks, grid
from formation_ctrl.core.trajectory import HeadingTrack, sample_centre, unwrap_from
from formation_ctrl.core.trajectory import sample_desired as _sample_desired

if TYPE_CHECKING:
    from formation_ctrl.core.scenario.model import RobotSpec, Scenario

__all__ = ['sample_robots']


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


def sample_robots(scenario: Scenario, indices: Sequence[int] | range) -> None:
    """Check the desired trajectories of robots ``indices`` at every control step of
    [0, duration] (of first_step..K for a changed configuration) and cache their heading tracks
    and largest desired speeds.

    A changed configuration's new track starts on the branch nearest the previous
    configuration's heading at its first step, holds that value before it (never evaluated
    there) and is the previous track itself for a robot whose offset did not change.
    """
    source = scenario.source
    states = [_RobotState(k, scenario.robots[k]) for k in indices]
    centre = scenario.virtual_centre
    start = scenario.first_step
    for first, last in chunks(scenario.step_count, start):
        times = grid(first, last, scenario.period_ns)
        try:
            vc = sample_centre(centre, times)
        except ExpressionError as exc:
            raise ExpressionError(f'{source}: {exc}') from exc
        for row, key in enumerate(('x', 'y', 'theta')):
            limit = MAX_ANGLE if key == 'theta' else MAX_COORDINATE
            _check_range(source, f'virtual_centre.{key}', vc[row], times, limit)
        for state in states:
            _check_robot_chunk(scenario, state, times, vc, first == start)
    tracks: dict[int, HeadingTrack] = scenario._cache.setdefault('tracks', {})
    speeds: dict[int, float] = scenario._cache.setdefault('v_max', {})
    for state in states:
        inherited = scenario.inherited_track(state.robot.id)
        if inherited is not None:
            tracks[state.robot.id] = inherited
        else:
            pieces = [state.headings[0]] + [chunk[1:] for chunk in state.headings[1:]]
            if start:
                pieces.insert(0, np.full(start, state.headings[0][0]))
            tracks[state.robot.id] = HeadingTrack(
                scenario.period_ns, np.concatenate(pieces), _Extension(scenario, state.robot)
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
    if starts and scenario.previous is not None:
        # a changed configuration: continue the previous configuration's heading
        initial = float(scenario.previous.heading_track(robot.id).headings[scenario.first_step])
    elif starts:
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
        times = grid(first, last, self.period_ns)
        velocity = _sample_desired(self.centre, self.offset, times).velocity
        return velocity[0], velocity[1]
