"""Metrics of one run: convergence times, final errors, peak inputs, effect of perturbations.

Everything here is a pure function of a :class:`~formation_ctrl.analysis.run_data.RunData`
(arrays of a bag or of a reference run; shapes and units in run_data). Definitions:

* tracking error signal: max_i |e_i(t)| [m]; coordination error signal: max |sigma_ij(t)| =
  max |e_i - e_j| over all pairs [m] (and, when the graph is disconnected, over the pairs inside
  each connected component, Remark 3.3); heading: max_i |theta_i^e(t)| [rad].
* time to a threshold (1 cm, 1 mm): the first sample time from which the signal stays below the
  threshold until the end of the window (None = not reached by then;
  :func:`formation_ctrl.core.reference.settling_time`). Windows: the whole run, and the segments
  between perturbations (``[t_0, t_p1)``, ``[t_p1, t_p2)``, ..., ``[t_pn, end]``).
* per perturbation at t_p (the first sample that holds the displaced state): for each robot
  |e_i| at the last sample before t_p, its peak in the segment after t_p and when, and the
  recovery time (time after t_p from which |e_i| stays below 1 cm / 1 mm in that segment; 0 if
  it never left); the same for max |sigma_ij|; peak |v| and |omega| in the segment.
* integrals (trapezoid rule) of sum_i |e_i|, of each |e_i| and of max |sigma_ij| [m s], over
  the run and over each segment.
* V: first and final value, and how often it rose from one sample to the next by more than
  ``1e-9`` relative (samples where a perturbation acts excluded), in all and while V was above
  1e-6 of its largest value.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.analysis.run_data import RunData
from formation_ctrl.core.paths import relative_to_root
from formation_ctrl.core.reference import settling_time

__all__ = [
    'HEADING_THRESHOLDS',
    'THRESHOLDS',
    'compute_metrics',
    'coordination_signal',
    'metrics_markdown',
    'pair_norms',
    'segments',
    'tracking_norms',
]

Array = NDArray[np.float64]
#: Position thresholds of the convergence times [m].
THRESHOLDS: Mapping[str, float] = {'1cm': 0.01, '1mm': 0.001}
#: Heading thresholds [rad].
HEADING_THRESHOLDS: Mapping[str, float] = {'0.01rad': 0.01, '0.001rad': 0.001}
#: Relative rise of V between two samples counted as an increase [-].
V_RISE = 1e-9
#: Rises of V while V is below this fraction of its largest value are also reported apart
#: (there a sampled loop's rounding-level wobble is large relative to V) [-].
V_FLOOR = 1e-6


def tracking_norms(errors: Array) -> Array:
    """|e_i(t)| [m], shape (K, N), from ``errors (K, 2, N)``."""
    return np.asarray(np.hypot(errors[:, 0, :], errors[:, 1, :]), dtype=np.float64)


def pair_norms(run: RunData, pairs: Sequence[tuple[int, int]]) -> Array:
    """|sigma_ij(t)| = |e_i - e_j| [m] for each pair, shape (K, P)."""
    out = np.zeros((run.t.size, len(pairs)))
    for col, (i, j) in enumerate(pairs):
        d = run.errors[:, :, run.column(i)] - run.errors[:, :, run.column(j)]
        out[:, col] = np.hypot(d[:, 0], d[:, 1])
    return out


def coordination_signal(run: RunData, groups: Sequence[Sequence[int]] | None = None) -> Array:
    """max |sigma_ij(t)| [m] over the pairs inside each group (default: all robots), (K,)."""
    chosen = [run.robot_ids] if groups is None else groups
    pairs = [p for g in chosen for p in itertools.combinations(g, 2)]
    if not pairs:
        return np.zeros(run.t.size)
    return np.asarray(pair_norms(run, pairs).max(axis=1), dtype=np.float64)


def segments(run: RunData) -> list[tuple[float, float]]:
    """Windows between the distinct perturbation times: (start, stop) [s], stop exclusive;
    the last one ends at +inf."""
    cuts = sorted({p.time for p in run.perturbations if run.t[0] < p.time <= run.t[-1]})
    starts = [float(run.t[0]), *cuts]
    stops = [*cuts, math.inf]
    return list(zip(starts, stops, strict=True))


def _opt(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def _times(run: RunData, signal: Array, thresholds: Mapping[str, float]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    windows = segments(run)
    for label, threshold in thresholds.items():
        rows = []
        for start, stop in windows:
            reached = settling_time(run.t, signal, threshold, start, stop)
            rows.append(
                {
                    'start': start,
                    'end': _opt(stop),
                    'time': _opt(reached),
                    'after_start': None if reached is None else reached - start,
                }
            )
        out[label] = {
            'whole_run': _opt(settling_time(run.t, signal, threshold)),
            'segments': rows,
        }
    return out


def _window(run: RunData, start: float, stop: float) -> NDArray[np.bool_]:
    return np.asarray((run.t >= start) & (run.t < stop), dtype=np.bool_)


def _recovery(run: RunData, signal: Array, start: float, stop: float, threshold: float) -> Any:
    """Time after ``start`` from which ``signal`` stays below ``threshold`` in the window."""
    reached = settling_time(run.t, signal, threshold, start, stop)
    return None if reached is None else reached - start


def _integral(run: RunData, values: Array, start: float, stop: float) -> float:
    mask = _window(run, start, stop)
    if np.count_nonzero(mask) < 2:
        return 0.0
    y = values[mask]
    x = run.t[mask]
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))


def _peak(run: RunData, values: Array, mask: NDArray[np.bool_]) -> tuple[float, float]:
    """(peak of |values| in the mask, its time); (nan, nan) if the mask is empty."""
    masked = np.where(mask, np.abs(values), np.nan)
    if not np.any(np.isfinite(masked)):
        return math.nan, math.nan
    k = int(np.nanargmax(masked))
    return float(np.abs(values[k])), float(run.t[k])


def _perturbation(
    run: RunData, index: int, start: float, stop: float, coordination: Array
) -> dict[str, Any]:
    mark = run.perturbations[index]
    norms = tracking_norms(run.errors)
    after = _window(run, start, stop)
    before = np.flatnonzero(run.t < start)
    robots: dict[str, Any] = {}
    for col, i in enumerate(run.robot_ids):
        peak, when = _peak(run, norms[:, col], after)
        robots[str(i)] = {
            'error_before': float(norms[before[-1], col]) if before.size else None,
            'peak_error': _opt(peak),
            't_peak': _opt(when),
            'recovery_1cm': _recovery(run, norms[:, col], start, stop, THRESHOLDS['1cm']),
            'recovery_1mm': _recovery(run, norms[:, col], start, stop, THRESHOLDS['1mm']),
        }
    sigma_peak, sigma_when = _peak(run, coordination, after)
    tracking = norms.max(axis=1)
    v_peak = max(_peak(run, run.inputs[:, 0, c], after)[0] for c in range(len(run.robot_ids)))
    w_peak = max(_peak(run, run.inputs[:, 1, c], after)[0] for c in range(len(run.robot_ids)))
    return {
        'time': mark.time,
        'robot': mark.robot,
        'dx': mark.dx,
        'dy': mark.dy,
        'dtheta': mark.dtheta,
        'window_end': _opt(stop),
        'robots': robots,
        'max_sigma_before': float(coordination[before[-1]]) if before.size else None,
        'max_sigma_peak': _opt(sigma_peak),
        't_max_sigma_peak': _opt(sigma_when),
        'sigma_recovery_1cm': _recovery(run, coordination, start, stop, THRESHOLDS['1cm']),
        'sigma_recovery_1mm': _recovery(run, coordination, start, stop, THRESHOLDS['1mm']),
        'tracking_recovery_1cm': _recovery(run, tracking, start, stop, THRESHOLDS['1cm']),
        'tracking_recovery_1mm': _recovery(run, tracking, start, stop, THRESHOLDS['1mm']),
        'peak_v': _opt(v_peak),
        'peak_omega': _opt(w_peak),
    }


def _lyapunov(run: RunData) -> dict[str, Any]:
    v = run.V
    step = np.diff(v)
    rises = step > V_RISE * np.maximum(np.abs(v[:-1]), 1e-300)
    for mark in run.perturbations:
        k = int(np.searchsorted(run.t, mark.time))
        if 0 < k <= rises.size:
            rises[k - 1] = False
    relative = step[rises] / np.maximum(np.abs(v[:-1][rises]), 1e-300)
    floor = V_FLOOR * float(np.nanmax(np.abs(v)))
    significant = rises & (v[:-1] > floor)
    return {
        'V0': float(v[0]),
        'V_final': float(v[-1]),
        'increases': int(np.count_nonzero(rises)),
        'max_relative_increase': float(relative.max()) if relative.size else 0.0,
        'max_increase': float(step[rises].max()) if np.any(rises) else 0.0,
        'floor': floor,
        'increases_above_floor': int(np.count_nonzero(significant)),
        'max_relative_increase_above_floor': (
            float((step[significant] / v[:-1][significant]).max()) if np.any(significant) else 0.0
        ),
    }


def compute_metrics(run: RunData) -> dict[str, Any]:
    """Every metric of the run as a JSON-ready mapping (see the module docstring)."""
    norms = tracking_norms(run.errors)
    tracking = norms.max(axis=1)
    coordination = coordination_signal(run)
    heading = np.abs(run.heading_errors).max(axis=1)
    convergence: dict[str, Any] = {
        'tracking': _times(run, tracking, THRESHOLDS),
        'coordination': _times(run, coordination, THRESHOLDS),
        'heading': _times(run, heading, HEADING_THRESHOLDS),
    }
    groups = [c for c in run.components if len(c) > 1]
    if len(run.components) > 1 and groups:
        convergence['coordination_in_components'] = _times(
            run, coordination_signal(run, groups), THRESHOLDS
        )
    last = run.t.size - 1
    final_e = run.errors[last]
    mean = final_e.mean(axis=1)
    pairs = run.all_pairs
    final_pairs = pair_norms(run, pairs)[last] if pairs else np.zeros(0)
    peaks: dict[str, Any] = {}
    everywhere = np.ones(run.t.size, dtype=np.bool_)
    for col, i in enumerate(run.robot_ids):
        v, tv = _peak(run, run.inputs[:, 0, col], everywhere)
        w, tw = _peak(run, run.inputs[:, 1, col], everywhere)
        peaks[str(i)] = {'v': _opt(v), 't_v': _opt(tv), 'omega': _opt(w), 't_omega': _opt(tw)}
    windows = segments(run)
    perturbations = []
    for index, mark in enumerate(run.perturbations):
        window = next(((a, b) for a, b in windows if a == mark.time), None)
        if window is not None:
            perturbations.append(_perturbation(run, index, window[0], window[1], coordination))
    return {
        'run': {
            'name': run.name,
            'source': relative_to_root(run.source),
            'robots': list(run.robot_ids),
            'samples': int(run.t.size),
            't_start': float(run.t[0]),
            't_end': float(run.t[-1]),
            'edges': [list(e) for e in run.edges],
            'components': [list(c) for c in run.components],
            'coordination_law': run.coordination,
            'primary_signal': 'coordination' if run.coordination else 'tracking',
        },
        'thresholds_m': dict(THRESHOLDS),
        'convergence': convergence,
        'final': {
            't': float(run.t[last]),
            'robots': {
                str(i): {
                    'ex': float(final_e[0, col]),
                    'ey': float(final_e[1, col]),
                    'norm': float(norms[last, col]),
                    'theta_e': float(run.heading_errors[last, col]),
                }
                for col, i in enumerate(run.robot_ids)
            },
            'max_error': float(tracking[last]),
            'max_sigma': float(coordination[last]),
            'pairs': {f'{i}-{j}': float(n) for (i, j), n in zip(pairs, final_pairs, strict=True)},
            'mean_error': [float(mean[0]), float(mean[1])],
            'spread': float(np.hypot(*(final_e - mean[:, None])).max()),
            'max_heading_error': float(heading[last]),
        },
        'peaks': {
            'robots': peaks,
            'v': _opt(float(np.nanmax(np.abs(run.inputs[:, 0, :])))),
            'omega': _opt(float(np.nanmax(np.abs(run.inputs[:, 1, :])))),
        },
        'integrals': {
            'sum_error': _integral(run, norms.sum(axis=1), -math.inf, math.inf),
            'max_sigma': _integral(run, coordination, -math.inf, math.inf),
            'robots': {
                str(i): _integral(run, norms[:, col], -math.inf, math.inf)
                for col, i in enumerate(run.robot_ids)
            },
            'segments': [
                {
                    'start': a,
                    'end': _opt(b),
                    'sum_error': _integral(run, norms.sum(axis=1), a, b),
                    'max_sigma': _integral(run, coordination, a, b),
                    'robots': {
                        str(i): _integral(run, norms[:, col], a, b)
                        for col, i in enumerate(run.robot_ids)
                    },
                }
                for a, b in windows
            ],
        },
        'perturbations': perturbations,
        'lyapunov': _lyapunov(run),
    }


# --- Markdown ----------------------------------------------------------------------------


def _t(value: float | None) -> str:
    return 'not reached' if value is None else f'{value:.3f} s'


def _m(value: float | None) -> str:
    return 'n/a' if value is None else f'{value:.4g}'


def _segment_label(start: float, end: float | None) -> str:
    return f'[{start:g}, {"end" if end is None else f"{end:g}"})'


def metrics_markdown(metrics: Mapping[str, Any]) -> str:
    """A readable report of :func:`compute_metrics` output."""
    run = metrics['run']
    conv = metrics['convergence']
    lines = [
        f'# Metrics: {run["name"]}',
        '',
        f'Source: `{run["source"]}`; {run["samples"]} samples from t = {run["t_start"]:g} s '
        f'to {run["t_end"]:g} s; robots {run["robots"]}; edges {run["edges"] or "none"}; '
        f'{"coordination law (all C_i^e = 0)" if run["coordination_law"] else "tracking law"}.',
        '',
        '## Convergence',
        '',
        'Time after which the signal stays below the threshold (absolute time; per segment '
        'between perturbations, and in brackets the time since the segment start).',
        '',
    ]
    signals = [
        (r'max_i \|e_i\|', 'tracking', list(THRESHOLDS)),
        (r'max \|sigma_ij\|', 'coordination', list(THRESHOLDS)),
        (r'max_i \|theta_i^e\|', 'heading', list(HEADING_THRESHOLDS)),
    ]
    if 'coordination_in_components' in conv:
        signals.append(
            (r'max \|sigma_ij\| in components', 'coordination_in_components', list(THRESHOLDS))
        )
    first = conv['tracking']['1cm']['segments']
    header = ['signal', 'threshold', 'whole run'] + [
        _segment_label(s['start'], s['end']) for s in first
    ]
    lines += ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for label, key, thresholds in signals:
        for th in thresholds:
            entry = conv[key][th]
            cells = [label, th.replace('rad', ' rad').replace('cm', ' cm').replace('mm', ' mm')]
            cells.append(_t(entry['whole_run']))
            for seg in entry['segments']:
                cell = _t(seg['time'])
                if seg['after_start'] is not None:
                    cell += f' ({seg["after_start"]:.3f} s)'
                cells.append(cell)
            lines.append('| ' + ' | '.join(cells) + ' |')
    final = metrics['final']
    lines += [
        '',
        f'## Final values (t = {final["t"]:g} s)',
        '',
        r'| robot | e^x [m] | e^y [m] | \|e\| [m] | theta^e [rad] |',
        '|---|---|---|---|---|',
    ]
    for i, row in final['robots'].items():
        lines.append(
            f'| {i} | {_m(row["ex"])} | {_m(row["ey"])} | {_m(row["norm"])} | '
            f'{_m(row["theta_e"])} |'
        )
    pair_text = ', '.join(f'{k}: {_m(v)}' for k, v in final['pairs'].items())
    lines += [
        '',
        f'max_i |e_i| = {_m(final["max_error"])} m; max |sigma_ij| = {_m(final["max_sigma"])} m '
        f'({pair_text}); common offset (mean e_i) = ({_m(final["mean_error"][0])}, '
        f'{_m(final["mean_error"][1])}) m, spread around it {_m(final["spread"])} m; '
        f'max |theta^e| = {_m(final["max_heading_error"])} rad.',
        '',
        '## Peak inputs',
        '',
        r'| robot | peak \|v\| [m/s] | at t [s] | peak \|omega\| [rad/s] | at t [s] |',
        '|---|---|---|---|---|',
    ]
    for i, row in metrics['peaks']['robots'].items():
        lines.append(
            f'| {i} | {_m(row["v"])} | {_m(row["t_v"])} | {_m(row["omega"])} | '
            f'{_m(row["t_omega"])} |'
        )
    integrals = metrics['integrals']
    lines += [
        '',
        f'Integrals over the run: sum_i |e_i| dt = {_m(integrals["sum_error"])} m s, '
        f'max |sigma_ij| dt = {_m(integrals["max_sigma"])} m s.',
        '',
        '## Perturbations',
        '',
    ]
    if not metrics['perturbations']:
        lines.append('None.')
    for p in metrics['perturbations']:
        lines += [
            f'### Robot {p["robot"]} displaced by ({p["dx"]:g}, {p["dy"]:g}) m, '
            f'{p["dtheta"]:g} rad at t = {p["time"]:g} s',
            '',
            r'| robot | \|e\| before [m] | peak \|e\| after [m] | at t [s] | '
            'back below 1 cm after [s] | below 1 mm after [s] |',
            '|---|---|---|---|---|---|',
        ]
        for i, row in p['robots'].items():
            lines.append(
                f'| {i} | {_m(row["error_before"])} | {_m(row["peak_error"])} | '
                f'{_m(row["t_peak"])} | {_t(row["recovery_1cm"])} | {_t(row["recovery_1mm"])} |'
            )
        lines += [
            '',
            f'max |sigma_ij|: {_m(p["max_sigma_before"])} m before, peak '
            f'{_m(p["max_sigma_peak"])} m at t = {_m(p["t_max_sigma_peak"])} s, below 1 cm after '
            f'{_t(p["sigma_recovery_1cm"])}; max_i |e_i| below 1 cm after '
            f'{_t(p["tracking_recovery_1cm"])}; peak |v| {_m(p["peak_v"])} m/s, peak |omega| '
            f'{_m(p["peak_omega"])} rad/s after the perturbation.',
            '',
        ]
    lyap = metrics['lyapunov']
    lines += [
        '## Lyapunov function V (eq. 9)',
        '',
        f'V(t_0) = {_m(lyap["V0"])}, V(end) = {_m(lyap["V_final"])}; V rose between '
        f'{lyap["increases"]} pairs of consecutive samples (perturbation instants excluded), '
        f'by at most {_m(lyap["max_relative_increase"])} relative; '
        f'{lyap["increases_above_floor"]} of them while V > {_m(lyap["floor"])} (1e-6 of its '
        f'largest value), by at most {_m(lyap["max_relative_increase_above_floor"])} relative.',
        '',
    ]
    return '\n'.join(lines)
