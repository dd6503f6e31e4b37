"""Command line for the reference simulator.

Usage::

    python -m formation_ctrl.cli.reference_cli SCENARIO [--mode continuous|sampled]
        [--period-ms X] [--duration S] [--out DIR] [--no-period-check]

Writes ``DIR/<name>_<mode>[_<period>ms].npz`` (a :class:`~formation_ctrl.core.reference.RunResult`)
and a small ``.csv`` (10 Hz rows: t, V and per robot x, y, theta, e_x, e_y, theta_e, v, omega),
prints progress lines with an estimate of the time left to stderr
(:class:`formation_ctrl.core.progress.Progress`, every 2 s) and a summary to stdout: the
fastest closed-loop mode, the max stable period and, per interval between perturbations, the
time from which the errors stay below 1 cm (tracking: max_i |e_i|; coordination: max
|sigma_ij| over all pairs and, for a disconnected graph, inside each connected component).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.progress import Progress
from formation_ctrl.core.reference import (
    RunResult,
    max_coordination_error,
    max_tracking_error,
    settling_time,
    simulate_continuous,
    simulate_sampled,
)
from formation_ctrl.core.scenario import Scenario, fastest_mode, load_scenario, max_stable_period

#: Threshold of the settling report [m].
SETTLED_BELOW = 0.01
#: Rows per second of the CSV summary.
CSV_RATE = 10.0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='python -m formation_ctrl.cli.reference_cli',
        description='Reference simulation of the formation-control law (7)-(8).',
    )
    parser.add_argument('scenario', help='scenario YAML file')
    parser.add_argument('--mode', choices=('continuous', 'sampled'), default='sampled')
    parser.add_argument(
        '--period-ms',
        type=float,
        default=None,
        help='control period [ms] (sampled) or output period (continuous); '
        'default: the scenario control rate',
    )
    parser.add_argument('--duration', type=float, default=None, help='run length [s]')
    parser.add_argument('--out', default='results', help='output directory (default: results)')
    parser.add_argument(
        '--no-period-check',
        action='store_true',
        help='run even if the period exceeds the max stable period (to see the divergence)',
    )
    return parser


def _format_time(value: float | None) -> str:
    return 'not reached' if value is None else f'{value:8.3f} s'


def settling_report(scenario: Scenario, result: RunResult) -> list[str]:
    """Lines of the times-to-1cm summary, one block per interval between perturbations."""
    t = result.t
    end = float(t[-1]) + 1.0
    cuts = sorted({p.time for p in scenario.perturbations if p.time <= t[-1]})
    bounds = list(zip([0.0, *cuts], [*cuts, end], strict=True))
    signals = [('tracking max_i |e_i|', max_tracking_error(result))]
    signals.append(('coordination max |sigma_ij| (all pairs)', max_coordination_error(result)))
    components = scenario.components()
    if len(components) > 1 and any(len(c) > 1 for c in components):
        signals.append(
            (
                'coordination inside components ' + ' '.join(map(str, components)),
                max_coordination_error(result, components),
            )
        )
    lines = []
    for start, stop in bounds:
        label = f'[{start:g}, {min(stop, float(t[-1])):g}] s'
        lines.append(f'interval {label}:')
        for name, values in signals:
            settled = settling_time(t, values, SETTLED_BELOW, start, stop)
            window = values[(t >= start) & (t < stop)]
            last = float(window[-1]) if window.size else math.nan
            after = '' if settled is None else f' ({settled - start:.3f} s after the start)'
            lines.append(
                f'  {name} < {SETTLED_BELOW * 100:g} cm for good from '
                f'{_format_time(settled)}{after}; last value {last:.3g} m'
            )
    return lines


def _write_csv(path: Path, result: RunResult) -> None:
    step = max(1, round(1.0 / CSV_RATE / max(result.t[1] - result.t[0], 1e-12)))
    step = step if result.t.size > 1 else 1
    header = ['t', 'V']
    for rid in result.robot_ids:
        header += [f'{name}_{rid}' for name in ('x', 'y', 'theta', 'e_x', 'e_y', 'theta_e')]
        header += [f'v_{rid}', f'omega_{rid}']
    with path.open('w', newline='', encoding='utf-8') as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        for k in range(0, result.t.size, step):
            row = [f'{result.t[k]:.6f}', f'{result.V[k]:.9g}']
            for col in range(result.robot_ids.size):
                values = (
                    *result.poses[k, :, col],
                    *result.errors[k, :, col],
                    result.heading_errors[k, col],
                    *result.inputs[k, :, col],
                )
                row += [f'{v:.9g}' for v in values]
            writer.writerow(row)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code (2 for scenario errors)."""
    args = _parser().parse_args(argv)
    try:
        scenario = load_scenario(args.scenario, check_period=not args.no_period_check)
        period_ns = scenario.period_ns if args.period_ms is None else round(args.period_ms * 1e6)
        if period_ns < 1:
            raise FormationError(f'--period-ms must be > 0 (got {args.period_ms})')
        duration = scenario.duration if args.duration is None else args.duration
        if not duration > 0.0:
            raise FormationError(f'--duration must be > 0 (got {args.duration})')
        rho = fastest_mode(scenario)
        limit = max_stable_period(scenario)
        wall = time.monotonic()
        job = Progress(f'reference {scenario.name} ({args.mode})', duration, 's')
        progress = job.update

        if args.mode == 'sampled':
            result = simulate_sampled(
                scenario,
                period_ns,
                duration,
                check_period=not args.no_period_check,
                progress=progress,
            )
        else:
            result = simulate_continuous(
                scenario, duration, output_period_ns=period_ns, progress=progress
            )
    except FormationError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    job.finish()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f'{scenario.name}_{args.mode}'
    if args.mode == 'sampled':
        stem += f'_{period_ns * 1e-6:g}ms'
    result.save(out / f'{stem}.npz')
    _write_csv(out / f'{stem}.csv', result)
    print(
        f'scenario {scenario.name} ({scenario.source}), mode {args.mode}, '
        f'period {period_ns * 1e-6:g} ms, {result.t[-1]:g} s simulated in '
        f'{time.monotonic() - wall:.2f} s'
    )
    print(f'fastest closed-loop mode rho = {rho:.4g} 1/s, max stable period {limit * 1e3:.4g} ms')
    if result.diverged:
        print(f'DIVERGED at t = {result.t[-1]:.3f} s')
    for line in settling_report(scenario, result):
        print(line)
    print(f'wrote {out / stem}.npz and .csv')
    return 0


if __name__ == '__main__':
    sys.exit(main())
