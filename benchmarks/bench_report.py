"""The tables of scripts/bench.sh from its JSON lines: markdown to paste into docs/benchmarks.md.

Reads the lines bench.sh collected (bare_chain.py, stack_bench.py, message_costs.py, each with
the ``round`` it ran in) and prints:

* the machine (CPU, cores, memory, kernel, Python, rclpy, RMW) and the date;
* lockstep speed: per case and variant (the floor on the lean loop and on rclpy's
  SingleThreadedExecutor, the stack of this tree, the stack of a baseline tree) the median
  and range of steps/s over the rounds, the stack's share of the lean floor of the same round
  (median of the per-round ratios), the real-time factor and the CPU ms per step (total, the
  simulator, the mean controller, the virtual centre);
* real time: per case, tree and load (alone, beside a one-core CPU hog) the deadline miss
  rate, the step period p50/p99/max, the real-time factor, the hop latencies p50/p99, the
  largest tracking error of the last seconds and how many runs converged, CPU ms per step;
* the issue's targets against those figures;
* the per-message costs (message_costs.py), when measured.

usage: python benchmarks/bench_report.py RESULTS.jsonl [--load-before L] [--load-after L]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from typing import Any

Row = dict[str, Any]


def machine() -> list[str]:
    """Where the figures come from."""
    model = ''
    try:
        with open('/proc/cpuinfo') as f:
            model = next(
                (ln.split(':', 1)[1].strip() for ln in f if ln.startswith('model name')), ''
            )
        with open('/proc/meminfo') as f:
            mem_kb = int(next(ln.split()[1] for ln in f if ln.startswith('MemTotal')))
    except (OSError, StopIteration, ValueError):
        mem_kb = 0
    try:
        rclpy = subprocess.run(
            [sys.executable, '-m', 'pip', 'show', 'ros-jazzy-rclpy'],
            capture_output=True, text=True, timeout=60, check=False,
        ).stdout  # fmt: skip
        rclpy_version = next(
            (ln.split(':', 1)[1].strip() for ln in rclpy.splitlines() if ln.startswith('Version')),
            '?',
        )
    except (OSError, subprocess.TimeoutExpired):
        rclpy_version = '?'
    return [
        f'- date: {time.strftime("%Y-%m-%d %H:%M %Z")}',
        f'- CPU: {model or platform.processor()}, {os.cpu_count()} cores; memory '
        f'{mem_kb / 2**20:.1f} GiB; kernel {platform.release()}',
        f'- Python {platform.python_version()}, rclpy {rclpy_version}, '
        f'{os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")}, executor '
        f'{os.environ.get("FORMATION_EXECUTOR", "lean (default)")}',
    ]


def med(values: Iterable[float]) -> float:
    values = list(values)
    return statistics.median(values) if values else float('nan')


def spread(values: list[float], fmt: str = '.0f') -> str:
    """``median (min-max)``, or the one value."""
    if not values:
        return '-'
    if len(values) == 1:
        return format(values[0], fmt)
    return f'{format(med(values), fmt)} ({format(min(values), fmt)}-{format(max(values), fmt)})'


def _cpu(rows: list[Row], key: str, pick: Callable[[dict[str, float]], float]) -> str:
    values = [pick(r[key]) for r in rows if r.get(key)]
    return f'{med(values):.2f}' if values else '-'


def _controllers(cpu: dict[str, float]) -> float:
    return statistics.mean(v for k, v in cpu.items() if k.startswith('controller'))


CASES = {3: 'IV-A connected, 3 robots', 10: 'ten_robots_ring, 10 robots'}


def lockstep_table(rows: list[Row]) -> list[str]:
    out = [
        '| case | variant | rounds | steps/s median (min-max) | of the lean floor | '
        'real-time factor | CPU ms/step total | sim | controller (mean) | virtual centre |',
        '|---|---|---|---|---|---|---|---|---|---|',
    ]
    for robots in sorted({r['robots'] for r in rows}):
        mine = [r for r in rows if r['robots'] == robots]
        floor = {r['round']: r['steps_per_s'] for r in mine if r.get('executor') == 'lean'}
        variants: dict[str, list[Row]] = {}
        for r in mine:
            if r['benchmark'] == 'bare_chain':
                name = f'floor ({r["executor"]})'
            else:
                name = f'stack: {r["label"]}'
            variants.setdefault(name, []).append(r)
        for name, group in variants.items():
            rates = [r['steps_per_s'] for r in group]
            ratios = [r['steps_per_s'] / floor[r['round']] for r in group if r['round'] in floor]
            share = f'{100 * med(ratios):.0f} %' if ratios and 'lean' not in name else '-'
            by_node = (
                'cpu_ms_per_step_by_node'
                if group[0]['benchmark'] != 'bare_chain'
                else ('cpu_ms_per_step_by_process')
            )
            rtf = [r['real_time_factor'] for r in group if 'real_time_factor' in r]
            out.append(
                f'| {CASES.get(robots, robots)} | {name} | {len(group)} | {spread(rates)} '
                f'| {share} | {spread(rtf, ".2f") if rtf else "-"} '
                f'| {med(r["cpu_ms_per_step"] for r in group):.2f} '
                f'| {_cpu(group, by_node, lambda c: c["sim"])} '
                f'| {_cpu(group, by_node, _controllers)} '
                f'| {_cpu(group, by_node, lambda c: c.get("virtual_center", float("nan")))} |'
            )
    return out


def _hop(rows: list[Row], hop: str) -> str:
    p50 = [r['hop_latency_ms'][hop]['p50'] for r in rows if _has_hop(r, hop)]
    p99 = [r['hop_latency_ms'][hop]['p99'] for r in rows if _has_hop(r, hop)]
    return f'{med(p50):.2f} / {med(p99):.2f}' if p50 else '-'


def _has_hop(row: Row, hop: str) -> bool:
    hops = row.get('hop_latency_ms')
    return bool(hops and hops.get(hop))


def realtime_table(rows: list[Row]) -> list[str]:
    out = [
        '| case | stack | scheduling | load | runs | misses median (max) '
        '| period p50 / p99 / max [ms] | real-time factor | odom -> error | error -> command '
        '| command -> sim | round trip | largest error, last 5 s [mm] | converged | CPU ms/step |',
        '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|',
    ]

    def key(r: Row) -> tuple[int, str, str, bool]:
        return r['robots'], r['label'], r.get('scheduling', 'normal'), r['hog']

    order = sorted({key(r) for r in rows}, key=lambda k: (k[0], k[1] != 'this tree', *k[1:]))
    for robots, label, scheduling, hog in order:
        group = [r for r in rows if key(r) == (robots, label, scheduling, hog)]
        misses = [100 * r['miss_rate'] for r in group]
        periods = [r['period_ms'] for r in group if r.get('period_ms')]
        errors = [
            1000 * max(e for e in r['final_error_m'].values() if e is not None)
            for r in group
            if r.get('final_error_m') and any(e is not None for e in r['final_error_m'].values())
        ]
        out.append(
            f'| {CASES.get(robots, robots)} | {label} | {scheduling} '
            f'| {"one-core hog" if hog else "alone"} '
            f'| {len(group)} | {med(misses):.2f} % ({max(misses):.2f} %) '
            f'| {med(p["p50"] for p in periods):.2f} / {med(p["p99"] for p in periods):.2f} / '
            f'{med(p["max"] for p in periods):.1f} '
            f'| {med(r["real_time_factor"] for r in group):.3f} '
            f'| {_hop(group, "odom_to_error")} | {_hop(group, "error_to_command")} '
            f'| {_hop(group, "command_to_sim")} | {_hop(group, "round_trip")} '
            f'| {spread(errors, ".1f")} | {sum(bool(r.get("converged")) for r in group)} of '
            f'{len(group)} | {med(r["cpu_ms_per_step"] for r in group):.2f} |'
        )
    return out


def targets(lockstep: list[Row], realtime: list[Row]) -> list[str]:
    """Issue 10's targets, each with the median that decides it (this tree's stack)."""
    out = ['| target | measured (median) | met |', '|---|---|---|']

    def line(what: str, value: float, fmt: str, ok: bool) -> None:
        shown = '-' if value != value else format(value, fmt)  # NaN: not measured
        out.append(f'| {what} | {shown} | {"yes" if ok else "no"} |')

    def stack(robots: int) -> list[Row]:
        return [
            r for r in lockstep
            if r['benchmark'] == 'stack_lockstep' and r['label'] == 'this tree'
            and r['robots'] == robots
        ]  # fmt: skip

    three = stack(3)
    rate3 = med(r['steps_per_s'] for r in three)
    line('lockstep, paper case: >= 600 steps/s', rate3, '.0f', rate3 >= 600)
    floor = {
        r['round']: r['steps_per_s']
        for r in lockstep
        if r.get('executor') == 'lean' and r['robots'] == 3
    }
    share = med(r['steps_per_s'] / floor[r['round']] for r in three if r['round'] in floor)
    line('lockstep, paper case: >= 80 % of the lean floor', 100 * share, '.0f', share >= 0.8)
    rate10 = med(r['steps_per_s'] for r in stack(10))
    line('lockstep, 10-robot ring: >= 200 steps/s', rate10, '.0f', rate10 >= 200)
    schedulings = sorted({r.get('scheduling', 'normal') for r in realtime if r['robots'] == 3})
    for scheduling in schedulings:
        for hog in (False, True):
            group = [
                r for r in realtime
                if r['robots'] == 3 and r['label'] == 'this tree' and r['hog'] == hog
                and r.get('scheduling', 'normal') == scheduling
            ]  # fmt: skip
            if not group:
                continue
            case = f'real time, paper case, {scheduling}, {"one-core hog" if hog else "alone"}'
            miss = med(100 * r['miss_rate'] for r in group)
            line(f'{case}: < 1 % deadline misses', miss, '.2f', miss < 1)
            rtf = med(r['real_time_factor'] for r in group)
            line(f'{case}: real-time factor >= 0.99', rtf, '.3f', rtf >= 0.99)
            p99 = med(r['period_ms']['p99'] for r in group if r.get('period_ms'))
            line(f'{case}: p99 period < 6 ms', p99, '.2f', p99 < 6)
            converged = sum(bool(r.get('converged')) for r in group)
            every = converged == len(group)
            out.append(
                f'| {case}: errors < 1 cm over the last 5 s | {converged} of {len(group)} runs '
                f'| {"yes" if every else "no"} |'
            )
    return out


def message_table(rows: list[Row]) -> list[str]:
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from message_costs import markdown

    return markdown(rows).splitlines()


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or '').splitlines()[0])
    parser.add_argument('results')
    parser.add_argument('--load-before', default='')
    parser.add_argument('--load-after', default='')
    args = parser.parse_args()
    with open(args.results) as f:
        rows = [json.loads(line) for line in f if line.startswith('{')]
    lockstep = [r for r in rows if r.get('benchmark') in ('bare_chain', 'stack_lockstep')]
    realtime = [r for r in rows if r.get('benchmark') == 'stack_realtime']
    messages = [r for r in rows if 'message' in r]
    lines = ['## Machine', '', *machine()]
    if args.load_before:
        lines.append(f'- load average before / after: {args.load_before} / {args.load_after}')
    lines.append('')
    if lockstep:
        lines += ['## Lockstep speed', '', *lockstep_table(lockstep), '']
    if realtime:
        lines += ['## Real time', '', *realtime_table(realtime), '']
    if lockstep or realtime:
        lines += ['## Targets (issue 10)', '', *targets(lockstep, realtime), '']
    if messages:
        lines += ['## Cost of one message', '', *message_table(messages), '']
    print('\n'.join(lines))


if __name__ == '__main__':
    main()
