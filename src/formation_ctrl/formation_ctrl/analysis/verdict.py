"""A verdict per run: did it converge, how hard did it push the limits, was it safe and on time.

:func:`compute_verdict` is pure: from a :class:`~formation_ctrl.analysis.run_data.RunData`
(a bag or a reference run) and, when given, the simulator's ``summary.json``
(:mod:`unicycle_sim.summary`) it builds a frozen :class:`Verdict`:

* convergence of the tracking error max_i |e_i| and of the coordination error max |sigma_ij|
  (the primary signal is the coordination error under the coordination law, else tracking):
  the first sample time from which the signal stays below 1 cm / 1 mm to the end of the run
  (:func:`~formation_ctrl.core.reference.settling_time`), and the same before the first
  perturbation; converged = below 1 cm for good;
* saturation share per robot: the steps in which a limit changed the law's command, out of
  the steps known (every step of a reference run; in a bag the steps with a controller status
  message), and, from the simulator's summary key ``saturation`` when present, the steps in
  which the simulator itself had to saturate a command that arrived outside the robot's limits
  (zero when the controllers saturate first, as the stack's do);
* proximity: the smallest distance between two robots over the samples (and the summary's,
  measured at every simulator step, when present) and the collisions: for each pair, the
  episodes of consecutive samples closer than ``collision_distance`` [m];
* V: monotone within a tolerance (a rise counts when V grows by more than
  :data:`~formation_ctrl.analysis.metrics.V_RISE` of its value while above
  :data:`~formation_ctrl.analysis.metrics.V_FLOOR` of its largest value; the steps where a
  perturbation acts are not counted), else where it rose (episodes of consecutive rises);
* timing from the summary: mode, deadline misses of robot steps, robots stopped by the command
  timeout, exit code; stale-neighbour episodes: runs of samples in which a robot's controller
  left a neighbour out (``missing_neighbours`` of its status);
* perturbations: each displacement and the recovery times after it (tracking and formation
  below 1 cm and 1 mm, within the segment up to the next perturbation);
* safety (when the run had a safety filter, ``safety_distance`` its min_distance [m]): the
  episodes of consecutive samples in which a pair was closer than it (violations), and per
  robot the steps in which the filter changed the command and those in which its QP was
  infeasible and the robot stopped (fallbacks), when known;
* formation changes (``change_times`` [s]): listed, and their steps are left out of the V
  check like perturbations (V is a different function after a change).

:meth:`Verdict.to_json` and :meth:`Verdict.to_markdown` render it. Command line (writes
``verdict.json`` and ``verdict.md`` beside the run, prints the headline)::

    python -m formation_ctrl.analysis.verdict RUN [--summary FILE] [--scenario FILE]
        [--collision-distance D] [--out DIR]

RUN is a bag directory (or its .mcap) or a reference run (.npz); without ``--summary`` a
``summary.json`` in the run's folder is used if there is one. The safety distance and the
change times come from a reference run's own arrays, else from the scenario (``--scenario``,
the bag folder's ``scenario.yaml``, or ``config/<name>.yaml`` of this workspace). Exit code 0,
1 if the run cannot be read, 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.analysis.metrics import V_FLOOR, V_RISE, coordination_signal, segments
from formation_ctrl.analysis.run_data import RunData, load_run
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.paths import repository_root
from formation_ctrl.core.reference import RunResult, settling_time
from formation_ctrl.core.scenario import load_scenario, schedule_of

__all__ = [
    'COLLISION_DISTANCE',
    'Collision',
    'Convergence',
    'Perturbation',
    'Proximity',
    'RobotSaturation',
    'Safety',
    'StaleEpisode',
    'Timing',
    'VRise',
    'Verdict',
    'compute_verdict',
    'main',
    'verdict_inputs',
    'write_verdict',
]

Array = NDArray[np.float64]
#: Default distance below which two robots count as colliding [m] (the simulator's default
#: ``contact_distance``).
COLLISION_DISTANCE = 0.1
CM = 0.01
MM = 0.001
#: Most V-rise episodes listed (the count covers them all).
MAX_LISTED = 10
#: Robots x steps of pairwise distances computed at once (bounds the memory).
DISTANCE_BLOCK = 2_000_000


@dataclass(frozen=True)
class Convergence:
    """One error signal [m]: ``t_1cm``/``t_1mm`` [s] from which it stays below 1 cm / 1 mm to the
    end (None: not by the end), ``initial_1cm``/``initial_1mm`` the same before the first
    perturbation (= the whole run without one), ``final`` its last value."""

    signal: str
    t_1cm: float | None
    t_1mm: float | None
    initial_1cm: float | None
    initial_1mm: float | None
    final: float

    @property
    def converged(self) -> bool:
        return self.t_1cm is not None


@dataclass(frozen=True)
class RobotSaturation:
    """``saturated`` of ``steps`` known steps had the robot's command changed by a limit."""

    robot: int
    saturated: int
    steps: int

    @property
    def share(self) -> float:
        return self.saturated / self.steps if self.steps else 0.0


@dataclass(frozen=True)
class Collision:
    """Robots ``pair`` closer than the collision distance from ``start`` to ``end`` [s]
    (``samples`` consecutive samples), at least ``min_distance`` [m] apart."""

    pair: tuple[int, int]
    start: float
    end: float
    samples: int
    min_distance: float


@dataclass(frozen=True)
class Proximity:
    """Closest approach over the samples: ``min_distance`` [m] between ``pair`` at ``t`` [s];
    ``summary_min_distance`` the simulator's (every step; None without a summary);
    ``collisions`` the episodes closer than ``collision_distance`` [m]."""

    collision_distance: float
    min_distance: float | None
    pair: tuple[int, int] | None
    t: float | None
    summary_min_distance: float | None
    collisions: tuple[Collision, ...]


@dataclass(frozen=True)
class VRise:
    """V rose at ``steps`` consecutive samples from ``start`` to ``end`` [s], at most by
    ``largest_relative`` of its value (from ``V_before``)."""

    start: float
    end: float
    steps: int
    V_before: float  # noqa: N815 (the paper's name)
    largest_relative: float


@dataclass(frozen=True)
class Timing:
    """From the simulator's summary: mode, exit code and reason, ``deadline_misses`` of
    ``robot_steps``, ``stopped_robots`` (cmd timeout)."""

    mode: str
    exit_code: int
    reason: str
    deadline_misses: int
    robot_steps: int
    stopped_robots: tuple[int, ...]


@dataclass(frozen=True)
class StaleEpisode:
    """Robot ``robot`` left up to ``max_missing`` neighbours out at ``samples`` consecutive
    known samples from ``start`` to ``end`` [s]."""

    robot: int
    start: float
    end: float
    samples: int
    max_missing: int


@dataclass(frozen=True)
class Perturbation:
    """Robot ``robot`` displaced by (dx, dy) [m], dtheta [rad] at ``time`` [s]; recovery times
    [s after it] of tracking and formation to 1 cm and 1 mm (None: not within its segment)."""

    time: float
    robot: int
    dx: float
    dy: float
    dtheta: float
    tracking_1cm: float | None
    tracking_1mm: float | None
    formation_1cm: float | None
    formation_1mm: float | None


@dataclass(frozen=True)
class Safety:
    """The safety filter's record: ``min_distance`` [m] it keeps; ``violations`` the episodes
    closer than that; per robot the steps in which it changed the command (``filtered``) and in
    which its QP was infeasible and the robot stopped (``fallbacks``), empty when unknown."""

    min_distance: float
    violations: tuple[Collision, ...]
    filtered: tuple[RobotSaturation, ...]
    fallbacks: tuple[RobotSaturation, ...]

    @property
    def fallback_count(self) -> int:
        return sum(f.saturated for f in self.fallbacks)


@dataclass(frozen=True)
class Verdict:
    """The verdict of one run (see the module docstring)."""

    name: str
    source: str
    control_law: str
    robots: tuple[int, ...]
    samples: int
    t_start: float
    t_end: float
    primary: str
    tracking: Convergence
    coordination: Convergence
    saturation_source: str
    saturation: tuple[RobotSaturation, ...]
    enforced: tuple[RobotSaturation, ...]
    proximity: Proximity
    v_tolerance: float
    v_floor: float
    v_rise_count: int
    v_rises: tuple[VRise, ...]
    timing: Timing | None
    stale: tuple[StaleEpisode, ...]
    perturbations: tuple[Perturbation, ...]
    safety: Safety | None = None
    changes: tuple[float, ...] = ()

    @property
    def convergence(self) -> Convergence:
        """The primary signal's convergence."""
        return self.coordination if self.primary == 'coordination' else self.tracking

    @property
    def converged(self) -> bool:
        return self.convergence.converged

    @property
    def v_monotone(self) -> bool:
        return self.v_rise_count == 0

    @property
    def issues(self) -> tuple[str, ...]:
        """What went wrong, one short phrase each (empty: a clean run)."""
        out = []
        if not self.converged:
            out.append(f'{self.primary} error not below 1 cm at the end')
        if self.proximity.collisions:
            pairs = sorted({c.pair for c in self.proximity.collisions})
            out.append(
                f'{len(self.proximity.collisions)} collision episode(s) '
                f'(pairs {", ".join(f"{i}-{j}" for i, j in pairs[:6])})'
            )
        if not self.v_monotone:
            out.append(f'V rose at {self.v_rise_count} sample(s)')
        if self.timing is not None and self.timing.deadline_misses:
            out.append(f'{self.timing.deadline_misses} deadline miss(es)')
        if self.timing is not None and self.timing.exit_code != 0:
            out.append(f'simulator exit code {self.timing.exit_code}')
        if self.stale:
            out.append(f'{len(self.stale)} stale-neighbour episode(s)')
        if self.safety is not None and self.safety.violations:
            out.append(
                f'{len(self.safety.violations)} safety violation episode(s) (closer than '
                f'{self.safety.min_distance:g} m)'
            )
        if self.safety is not None and self.safety.fallback_count:
            out.append(f'{self.safety.fallback_count} safety fallback stop(s)')
        return tuple(out)

    def to_dict(self) -> dict[str, Any]:
        """Every field, plus the derived ``converged``, ``v_monotone``, ``issues`` and the
        saturation shares; non-finite numbers become null."""
        data = dataclasses.asdict(self)
        data['converged'] = self.converged
        data['v_monotone'] = self.v_monotone
        data['issues'] = list(self.issues)
        for key in ('saturation', 'enforced'):
            for row, item in zip(data[key], getattr(self, key), strict=True):
                row['share'] = item.share
        if self.safety is not None:
            for key in ('filtered', 'fallbacks'):
                for row, item in zip(data['safety'][key], getattr(self.safety, key), strict=True):
                    row['share'] = item.share
        return {'format': 1, **_finite(data)}

    def to_json(self) -> str:
        """The verdict as JSON text (strict: no NaN)."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + '\n'

    def headline(self) -> str:
        """One line: converged or not and when, and the issues."""
        conv = self.convergence
        state = (
            f'converged ({self.primary} below 1 cm from {_t(conv.t_1cm)}, 1 mm from '
            f'{_t(conv.t_1mm)})'
            if conv.converged
            else f'NOT converged ({self.primary} error {conv.final:.3g} m at the end)'
        )
        issues = '; '.join(self.issues[1:] if not conv.converged else self.issues)
        return f'verdict {self.name}: {state}' + (f'; {issues}' if issues else '; no issues')

    def summary_lines(self) -> list[str]:
        """The headline, then one indented line each for the errors, the closest approach,
        saturation, V and timing (what run.sh prints at the end of a recorded run)."""
        lines = [self.headline()]
        errors = '; '.join(
            f'{c.signal} final {c.final:.3g} m, below 1 cm from {_t(c.t_1cm)}, '
            + (f'1 mm from {_t(c.t_1mm)}' if c.t_1mm is not None else 'not below 1 mm to the end')
            if c.converged
            else f'{c.signal} final {c.final:.3g} m, not below 1 cm to the end'
            for c in (self.tracking, self.coordination)
        )
        lines.append(f'  errors: {errors}')
        p = self.proximity
        if p.min_distance is not None and p.pair is not None and p.t is not None:
            lines.append(
                f'  closest approach {p.min_distance:.4g} m (robots {p.pair[0]}-{p.pair[1]} at '
                f't = {p.t:.3f} s)'
            )
        if self.saturation_source != 'none' and self.saturation:
            top = max(self.saturation, key=lambda r: r.share)
            lines.append(
                f'  saturation: largest share {100 * top.share:.1f} % (robot {top.robot}; '
                f'{self.saturation_source})'
            )
        lines.append(
            '  V monotone'
            if self.v_monotone
            else f'  V rose at {self.v_rise_count} sample(s) in {len(self.v_rises)} episode(s)'
        )
        if self.timing is not None:
            t = self.timing
            lines.append(
                f'  timing: {t.mode}, {t.deadline_misses} deadline miss(es) of {t.robot_steps} '
                f'robot steps, simulator exit {t.exit_code}'
            )
        return lines

    def to_markdown(self) -> str:
        """A readable report."""
        lines = [
            f'# Verdict: {self.name}',
            '',
            f'**{self.headline()}**',
            '',
            f'Run: `{self.source}`, {self.samples} samples, t = {self.t_start:g} .. '
            f'{self.t_end:g} s, robots {", ".join(map(str, self.robots))}, control law '
            f'`{self.control_law}`.',
            '',
            '## Convergence',
            '',
            '| signal | below 1 cm from | below 1 mm from | before the first perturbation '
            '(1 cm / 1 mm) | final |',
            '|---|---|---|---|---|',
        ]
        for c in (self.tracking, self.coordination):
            mark = ' (primary)' if c.signal == self.primary else ''
            lines.append(
                f'| {c.signal}{mark} | {_t(c.t_1cm)} | {_t(c.t_1mm)} | {_t(c.initial_1cm)} / '
                f'{_t(c.initial_1mm)} | {c.final:.3g} m |'
            )
        lines += ['', '## Saturation', '']
        if self.saturation_source == 'none':
            lines.append('Unknown (no saturation flags in the run).')
        else:
            lines += [
                f'Source: {self.saturation_source}.',
                '',
                '| robot | saturated steps | of | share |',
                '|---|---|---|---|',
                *(
                    f'| {s.robot} | {s.saturated} | {s.steps} | {100 * s.share:.1f} % |'
                    for s in self.saturation
                ),
            ]
        if self.enforced:
            lines += [
                '',
                'Commands the simulator had to saturate itself (they arrived outside the limits): '
                + ', '.join(f'robot {s.robot}: {s.saturated} of {s.steps}' for s in self.enforced)
                + '.',
            ]
        p = self.proximity
        lines += ['', '## Proximity', '']
        if p.min_distance is None:
            lines.append('One robot: no pairs.')
        else:
            assert p.pair is not None and p.t is not None
            near = (
                ''
                if p.summary_min_distance is None
                else f' (simulator, every step: {p.summary_min_distance:.4g} m)'
            )
            lines.append(
                f'Closest approach {p.min_distance:.4g} m, robots {p.pair[0]} and {p.pair[1]} '
                f'at t = {p.t:.3f} s{near}. Collision distance {p.collision_distance:g} m: '
                + (
                    'no collision.'
                    if not p.collisions
                    else f'{len(p.collisions)} collision episode(s):'
                )
            )
            if p.collisions:
                lines += ['', '| pair | from | to | samples | closest |', '|---|---|---|---|---|']
                lines += [
                    f'| {c.pair[0]}-{c.pair[1]} | {c.start:.3f} s | {c.end:.3f} s | '
                    f'{c.samples} | {c.min_distance:.4g} m |'
                    for c in p.collisions
                ]
        lines += self._safety_lines()
        lines += ['', '## Lyapunov function V', '']
        if self.v_monotone:
            lines.append(
                f'Monotone: no rise above {self.v_tolerance:g} of V while V > '
                f'{self.v_floor:.3g} (perturbation and formation-change steps excluded).'
            )
        else:
            lines += [
                f'V rose at {self.v_rise_count} sample(s) (rises above {self.v_tolerance:g} of V '
                f'while V > {self.v_floor:.3g}; perturbation and formation-change steps '
                'excluded):',
                '',
                '| from | to | samples | V before | largest relative rise |',
                '|---|---|---|---|---|',
                *(
                    f'| {r.start:.3f} s | {r.end:.3f} s | {r.steps} | {r.V_before:.4g} | '
                    f'{r.largest_relative:.3g} |'
                    for r in self.v_rises
                ),
            ]
        lines += ['', '## Timing and links', '']
        t = self.timing
        if t is None:
            lines.append('No simulator summary: deadline misses unknown.')
        else:
            stopped = ', '.join(map(str, t.stopped_robots)) or 'none'
            lines.append(
                f'Mode {t.mode}, exit code {t.exit_code}{f" ({t.reason})" if t.reason else ""}; '
                f'deadline misses {t.deadline_misses} of {t.robot_steps} robot steps; robots '
                f'stopped by the command timeout: {stopped}.'
            )
        if self.stale:
            lines += [
                '',
                '| robot | stale from | to | samples | neighbours left out |',
                '|---|---|---|---|---|',
                *(
                    f'| {s.robot} | {s.start:.3f} s | {s.end:.3f} s | {s.samples} | '
                    f'{s.max_missing} |'
                    for s in self.stale
                ),
            ]
        else:
            lines.append('')
            lines.append('No stale-neighbour episode (in the samples with a status).')
        if self.changes:
            lines += [
                '',
                '## Formation changes',
                '',
                'The formation changed at t = '
                + ', '.join(f'{c:g} s' for c in self.changes)
                + '.',
            ]
        lines += ['', '## Perturbations', '']
        if not self.perturbations:
            lines.append('None.')
        else:
            lines += [
                '| t | robot | (dx, dy, dtheta) | tracking 1 cm / 1 mm after | formation 1 cm / '
                '1 mm after |',
                '|---|---|---|---|---|',
                *(
                    f'| {q.time:g} s | {q.robot} | ({q.dx:g}, {q.dy:g}, {q.dtheta:g}) | '
                    f'{_t(q.tracking_1cm)} / {_t(q.tracking_1mm)} | {_t(q.formation_1cm)} / '
                    f'{_t(q.formation_1mm)} |'
                    for q in self.perturbations
                ),
            ]
        return '\n'.join(lines) + '\n'

    def _safety_lines(self) -> list[str]:
        s = self.safety
        if s is None:
            return []
        lines = ['', '## Safety filter', '']
        if s.violations:
            lines += [
                f'min_distance {s.min_distance:g} m: {len(s.violations)} violation episode(s):',
                '',
                '| pair | from | to | samples | closest |',
                '|---|---|---|---|---|',
                *(
                    f'| {c.pair[0]}-{c.pair[1]} | {c.start:.3f} s | {c.end:.3f} s | '
                    f'{c.samples} | {c.min_distance:.4g} m |'
                    for c in s.violations
                ),
            ]
        else:
            lines.append(f'min_distance {s.min_distance:g} m: no pair ever closer.')
        if s.filtered:
            lines += [
                '',
                '| robot | steps filtered | fallback stops | of |',
                '|---|---|---|---|',
                *(
                    f'| {f.robot} | {f.saturated} | {b.saturated} | {f.steps} |'
                    for f, b in zip(s.filtered, s.fallbacks, strict=True)
                ),
            ]
        return lines


def _t(value: float | None) -> str:
    return 'not reached' if value is None else f'{value:.2f} s'


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None and tuples by lists."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


# --- computing it ------------------------------------------------------------------------------


def _opt(value: float | None) -> float | None:
    return None if value is None else float(value)


def _convergence(run: RunData, signal: Array, name: str) -> Convergence:
    first = segments(run)[0]
    return Convergence(
        name,
        _opt(settling_time(run.t, signal, CM)),
        _opt(settling_time(run.t, signal, MM)),
        _opt(settling_time(run.t, signal, CM, first[0], first[1])),
        _opt(settling_time(run.t, signal, MM, first[0], first[1])),
        float(signal[-1]),
    )


def _enforced(run: RunData, summary: Mapping[str, Any] | None) -> tuple[RobotSaturation, ...]:
    """The simulator's own saturations (summary key ``saturation``, SaturationCounter.to_dict)."""
    counted = summary.get('saturation') if summary is not None else None
    if not (isinstance(counted, Mapping) and isinstance(counted.get('robots'), Mapping)):
        return ()
    steps = int(counted.get('steps', 0))
    robots = counted['robots']
    return tuple(RobotSaturation(i, int(robots.get(str(i), 0)), steps) for i in run.robot_ids)


def _saturation(run: RunData) -> tuple[str, tuple[RobotSaturation, ...]]:
    flags = run.saturated
    if flags is None or not np.any(np.isfinite(flags)):
        return 'none', ()
    known = np.isfinite(flags)
    source = 'run (every sample)' if np.all(known) else 'controller status (sampled)'
    return source, tuple(
        RobotSaturation(
            i,
            int(np.count_nonzero(flags[known[:, c], c] > 0.5)),
            int(np.count_nonzero(known[:, c])),
        )
        for c, i in enumerate(run.robot_ids)
    )


def _proximity(
    run: RunData, collision_distance: float, summary: Mapping[str, Any] | None
) -> Proximity:
    near = summary.get('proximity') if summary is not None else None
    summary_min = None
    if isinstance(near, Mapping) and near.get('min_distance') is not None:
        summary_min = float(near['min_distance'])
    n = len(run.robot_ids)
    if n < 2:
        return Proximity(collision_distance, None, None, None, summary_min, ())
    ids = run.robot_ids
    iu, ju = np.triu_indices(n, 1)
    best, best_sample, best_pair = math.inf, 0, 0
    tracker = _Episodes(collision_distance)
    block = max(1, DISTANCE_BLOCK // (n * n))
    for start in range(0, run.t.size, block):
        xy = run.poses[start : start + block, :2, :]
        dist = np.hypot(xy[:, 0, iu] - xy[:, 0, ju], xy[:, 1, iu] - xy[:, 1, ju])  # (B, P)
        if np.any(np.isfinite(dist)):
            k = int(np.nanargmin(dist))
            if dist.flat[k] < best:
                best = float(dist.flat[k])
                best_sample, best_pair = start + k // dist.shape[1], k % dist.shape[1]
        tracker.add(start, dist)
    episodes = [
        Collision(
            (ids[iu[p]], ids[ju[p]]),
            float(run.t[first]),
            float(run.t[last]),
            last - first + 1,
            closest,
        )
        for p, first, last, closest in tracker.finish(run.t.size)
    ]
    episodes.sort(key=lambda c: (c.start, c.pair))
    if not math.isfinite(best):
        return Proximity(collision_distance, None, None, None, summary_min, tuple(episodes))
    return Proximity(
        collision_distance,
        best,
        (ids[iu[best_pair]], ids[ju[best_pair]]),
        float(run.t[best_sample]),
        summary_min,
        tuple(episodes),
    )


class _Episodes:
    """Runs of consecutive samples in which a pair is closer than ``limit``, block by block."""

    def __init__(self, limit: float) -> None:
        self.limit = limit
        self.open: dict[int, tuple[int, float]] = {}  # pair -> (first sample, closest so far)
        self.done: list[tuple[int, int, int, float]] = []  # (pair, first, last, closest)

    def add(self, start: int, dist: Array) -> None:
        """Samples ``start ..`` with the distances ``dist (B, P)`` [m]."""
        close = dist < self.limit
        rows = close.shape[0]
        pairs = set(np.flatnonzero(np.any(close, axis=0)).tolist()) | set(self.open)
        for p in sorted(pairs):
            # [before everything, open from the last block, the block's rows, after]
            column = np.concatenate(([False, p in self.open], close[:, p], [False]))
            edges = np.flatnonzero(np.diff(column.astype(np.int8)))
            for rise, fall in zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True):
                first_row, last_row = rise - 1, fall - 2  # -1: the last block
                inside = dist[max(first_row, 0) : last_row + 1, p]
                closest = float(np.min(inside)) if inside.size else math.inf
                if first_row < 0:
                    first, before = self.open.pop(p)
                    closest = min(before, closest)
                else:
                    first = start + first_row
                if last_row == rows - 1:
                    self.open[p] = (first, closest)
                else:
                    self.done.append((p, first, start + last_row, closest))

    def finish(self, samples: int) -> list[tuple[int, int, int, float]]:
        """Every episode, those still open ending at the last sample."""
        for p, (first, closest) in self.open.items():
            self.done.append((p, first, samples - 1, closest))
        self.open = {}
        return self.done


def _v_rises(run: RunData, changes: Sequence[float] = ()) -> tuple[float, int, tuple[VRise, ...]]:
    v = run.V
    if v.size < 2 or not np.any(np.isfinite(v)):
        return 0.0, 0, ()
    floor = V_FLOOR * float(np.nanmax(np.abs(v)))
    step = np.diff(v)
    with np.errstate(invalid='ignore'):
        rises = (step > V_RISE * np.abs(v[:-1])) & (v[:-1] > floor)
    for time in [*(mark.time for mark in run.perturbations), *changes]:
        k = int(np.searchsorted(run.t, time - 1e-9))
        if 0 < k <= rises.size:
            rises[k - 1] = False
    where = np.flatnonzero(rises)
    episodes: list[VRise] = []
    if where.size:
        breaks = np.flatnonzero(np.diff(where) > 1)
        starts = np.concatenate(([0], breaks + 1))
        stops = np.concatenate((breaks, [where.size - 1]))
        for a, b in zip(starts[:MAX_LISTED], stops[:MAX_LISTED], strict=False):
            ks = where[a : b + 1]
            episodes.append(
                VRise(
                    float(run.t[ks[0]]),
                    float(run.t[ks[-1] + 1]),
                    int(ks.size),
                    float(v[ks[0]]),
                    float(np.max(step[ks] / np.abs(v[ks]))),
                )
            )
    return floor, int(where.size), tuple(episodes)


def _timing(summary: Mapping[str, Any] | None) -> Timing | None:
    if summary is None:
        return None
    return Timing(
        str(summary.get('mode', 'unknown')),
        int(summary.get('exit_code', 0)),
        str(summary.get('reason', '')),
        int(summary.get('deadline_misses', 0)),
        int(summary.get('robot_steps', 0)),
        tuple(int(i) for i in summary.get('stopped_robots', ())),
    )


def _stale(run: RunData) -> tuple[StaleEpisode, ...]:
    if run.missing is None:
        return ()
    out = []
    for c, robot in enumerate(run.robot_ids):
        column = run.missing[:, c]
        known = np.flatnonzero(np.isfinite(column))
        if known.size == 0:
            continue
        bad = column[known] > 0
        k = 0
        while k < known.size:
            if not bad[k]:
                k += 1
                continue
            j = k
            while j + 1 < known.size and bad[j + 1]:
                j += 1
            rows = known[k : j + 1]
            out.append(
                StaleEpisode(
                    robot,
                    float(run.t[rows[0]]),
                    float(run.t[rows[-1]]),
                    int(rows.size),
                    int(np.max(column[rows])),
                )
            )
            k = j + 1
    return tuple(sorted(out, key=lambda s: (s.start, s.robot)))


def _perturbations(run: RunData, tracking: Array, formation: Array) -> tuple[Perturbation, ...]:
    windows = {a: b for a, b in segments(run)}
    out = []
    for mark in run.perturbations:
        stop = windows.get(mark.time)
        times: list[float | None] = []
        for signal in (tracking, formation):
            for threshold in (CM, MM):
                if stop is None:
                    times.append(None)
                    continue
                reached = settling_time(run.t, signal, threshold, mark.time, stop)
                times.append(None if reached is None else reached - mark.time)
        out.append(Perturbation(mark.time, mark.robot, mark.dx, mark.dy, mark.dtheta, *times))
    return tuple(out)


def _flag_counts(run: RunData, flags: Array | None) -> tuple[RobotSaturation, ...]:
    """Per robot: steps with the flag set, of the steps known (``flags (K, N)``)."""
    if flags is None:
        return ()
    values = np.asarray(flags, dtype=np.float64)
    if values.shape != (run.t.size, len(run.robot_ids)):
        raise FormationError(
            f'{run.source}: safety flags of shape {values.shape}, need '
            f'({run.t.size}, {len(run.robot_ids)})'
        )
    known = np.isfinite(values)
    return tuple(
        RobotSaturation(
            i,
            int(np.count_nonzero(values[known[:, c], c] > 0.5)),
            int(np.count_nonzero(known[:, c])),
        )
        for c, i in enumerate(run.robot_ids)
    )


def _safety(
    run: RunData, distance: float | None, filtered: Array | None, fallback: Array | None
) -> Safety | None:
    if not distance:
        return None
    if not distance > 0.0:
        raise FormationError(f'safety_distance must be > 0 m, got {distance!r}')
    violations = _proximity(run, distance, None).collisions
    return Safety(
        float(distance), violations, _flag_counts(run, filtered), _flag_counts(run, fallback)
    )


def compute_verdict(
    run: RunData,
    summary: Mapping[str, Any] | None = None,
    *,
    collision_distance: float = COLLISION_DISTANCE,
    safety_distance: float | None = None,
    filtered: Array | None = None,
    fallback: Array | None = None,
    change_times: Sequence[float] = (),
) -> Verdict:
    """The :class:`Verdict` of ``run`` (and of the simulator's ``summary``, a mapping as in
    summary.json, when given); ``collision_distance`` [m] > 0. With a safety filter:
    ``safety_distance`` its min_distance [m] and, when known, its ``filtered`` and ``fallback``
    flags ``(K, N)`` (1/True where set, NaN where unknown); ``change_times`` [s] the formation
    changes (:func:`verdict_inputs` gathers them from a reference run and its scenario)."""
    if not collision_distance > 0.0:
        raise FormationError(f'collision_distance must be > 0 m, got {collision_distance!r}')
    if run.t.size == 0:
        raise FormationError(f'{run.source}: the run has no samples')
    norms = np.hypot(run.errors[:, 0, :], run.errors[:, 1, :])
    tracking = np.asarray(norms.max(axis=1), dtype=np.float64)
    groups = [c for c in run.components if len(c) > 1]
    formation = (
        coordination_signal(run, groups) if len(run.components) > 1 else coordination_signal(run)
    )
    source, saturation = _saturation(run)
    changes = tuple(float(c) for c in change_times if run.t[0] <= c <= run.t[-1])
    floor, count, rises = _v_rises(run, changes)
    return Verdict(
        name=run.name,
        source=run.source,
        control_law=run.control_law,
        robots=tuple(run.robot_ids),
        samples=int(run.t.size),
        t_start=float(run.t[0]),
        t_end=float(run.t[-1]),
        primary='coordination' if run.coordination else 'tracking',
        tracking=_convergence(run, tracking, 'tracking'),
        coordination=_convergence(run, formation, 'coordination'),
        saturation_source=source,
        saturation=saturation,
        enforced=_enforced(run, summary),
        proximity=_proximity(run, collision_distance, summary),
        v_tolerance=V_RISE,
        v_floor=floor,
        v_rise_count=count,
        v_rises=rises,
        timing=_timing(summary),
        stale=_stale(run),
        perturbations=_perturbations(run, tracking, formation),
        safety=_safety(run, safety_distance, filtered, fallback),
        changes=changes,
    )


def verdict_inputs(
    result: RunResult | None = None, scenario_path: Path | str | None = None
) -> dict[str, Any]:
    """The keyword arguments of :func:`compute_verdict` about safety and formation changes:
    a reference run's own arrays (``result``), or else a scenario file's ``safety.min_distance``
    and the times of its scheduled changes."""
    if result is not None:
        return {
            'safety_distance': result.safety_distance or None,
            'filtered': result.filtered,
            'fallback': result.fallback,
            'change_times': tuple(result.change_times if result.change_times is not None else ()),
        }
    if scenario_path is None:
        return {}
    sc = load_scenario(scenario_path, check_period=False)
    return {
        'safety_distance': sc.safety.min_distance if sc.safety is not None else None,
        'change_times': schedule_of(sc).change_times,
    }


def _scenario_file(path: Path, run: RunData, given: str | None) -> Path | None:
    """The scenario a run's safety and changes are read from (see the module docstring)."""
    if given:
        return Path(given)
    folder = path if path.is_dir() else path.parent
    for candidate in (folder / 'scenario.yaml', repository_root() / 'config' / f'{run.name}.yaml'):
        if candidate.is_file():
            return candidate
    return None


def write_verdict(verdict: Verdict, folder: Path) -> tuple[Path, Path]:
    """Write ``verdict.json`` and ``verdict.md`` into ``folder``; returns their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    json_path = folder / 'verdict.json'
    md_path = folder / 'verdict.md'
    json_path.write_text(verdict.to_json(), encoding='utf-8')
    md_path.write_text(verdict.to_markdown(), encoding='utf-8')
    return json_path, md_path


def _read_summary(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormationError(f'{path}: cannot read the simulator summary ({exc})') from exc
    if not isinstance(data, dict):
        raise FormationError(f'{path}: the simulator summary is not a JSON object')
    return data


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m formation_ctrl.analysis.verdict',
        description='Write verdict.json and verdict.md for a recorded or reference run.',
    )
    parser.add_argument('run', help='bag directory or .mcap, or a reference run (.npz)')
    parser.add_argument('--summary', help="the simulator's summary.json")
    parser.add_argument('--scenario', help='scenario YAML (default: the one stored in the bag)')
    parser.add_argument(
        '--collision-distance',
        type=float,
        default=COLLISION_DISTANCE,
        help=f'robots closer than this collide [m] (default {COLLISION_DISTANCE:g})',
    )
    parser.add_argument('--out', help='folder for verdict.json and verdict.md')
    args = parser.parse_args(argv)
    if not args.collision_distance > 0.0:
        parser.error(f'--collision-distance must be > 0, got {args.collision_distance}')
    path = Path(args.run)
    folder = path if path.is_dir() else path.parent
    try:
        run = load_run(path, args.scenario)
        summary_path = Path(args.summary) if args.summary else folder / 'summary.json'
        summary = _read_summary(summary_path) if args.summary or summary_path.is_file() else None
        result = RunResult.load(path) if path.suffix == '.npz' else None
        extras = verdict_inputs(result, _scenario_file(path, run, args.scenario))
        verdict = compute_verdict(
            run, summary, collision_distance=args.collision_distance, **extras
        )
        written = write_verdict(verdict, Path(args.out) if args.out else folder)
    except (FormationError, OSError) as exc:
        print(f'verdict: {exc}', file=sys.stderr)
        return 1
    print('\n'.join(verdict.summary_lines()), flush=True)
    print(f'verdict: wrote {written[0]} and {written[1]}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
