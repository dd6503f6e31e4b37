"""Cost of the stack against the number of robots: N = 3 .. 100, lockstep and real time.

For each N a ring scenario at 50 Hz is generated (formation_ctrl.core.generate: polygon formation,
circle trajectory, gains scaled to the period bound) and run through the launcher's description
and supervisor without a recorder, once per mode (lockstep as fast as possible; real time at
1x) and per grouping (one process per robot, and K robots per process). With more participants
than LOCALHOST discovery reaches (``--discovery auto``: more than 24) the run uses a Discovery
Server. Measured per run:

* ``startup_s``: from the launcher's first start to the simulator's "the run starts" log line
  (its wall-clock stamp): imports, scenario loads, discovery and the start-up gate;
* ``steps_per_s``, ``real_time_factor``: the simulator's summary (wall time from t = 0);
* ``miss_rate``: deadline misses / robot steps (real time: a command applied one step late);
* ``cpu_ms_per_step``: utime + stime of every process between the start and the end of the run
  (start-up excluded), summed, over the steps;
* ``rss_mb``: the largest total resident set of all processes during the run, and per robot
  (shared library pages count once per process); ``pss_mb`` the same as proportional set size
  (shared pages split among the processes that map them: what the robots really cost).

The growth law is a least-squares fit cost = a N^b on log-log axes (per mode and grouping).
Writes the rows as JSON (``--out``), a PNG (``--plot``) and, with ``--doc``, the Markdown page
(table, plot, fitted laws, machine, date and the command line).

usage: python benchmarks/scale.py [--robots 3 10 25 50 100] [--modes lockstep realtime]
           [--groups 1 10] [--lockstep-duration S] [--realtime-duration S]
           [--reference N] [--out FILE] [--plot FILE] [--doc FILE] [--from JSON]
       (run with scripts/env.sh sourced; uses the caller's ROS_DOMAIN_ID)
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import os
import platform
import re
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.generate import GenerateSpec, generate
from formation_ctrl.core.progress import Progress
from formation_ctrl.launch.spec import StackSpec, processes
from formation_ctrl.launch.summary import read_summary
from formation_ctrl.launch.supervisor import Supervisor

ROOT = Path(__file__).resolve().parents[1]
RATE = 50.0
#: Above this many participants the run uses a Discovery Server (``--discovery auto``).
LOCALHOST_PARTICIPANTS = 24
#: A hundred processes starting at once on two busy cores take minutes, and the first step
#: (every controller builds its heading track) can take longer than the default step_timeout.
PATIENT = ('sim:startup_timeout:=900.0', 'sim:step_timeout:=120.0')
_STARTS = re.compile(r'\[(\d+\.\d+)\] \[unicycle_sim\]: every participant is up')
_CLOCK_TICKS = os.sysconf('SC_CLK_TCK')
_PAGE = os.sysconf('SC_PAGE_SIZE')


def cpu_seconds(pid: int) -> float:
    """utime + stime of a live (or not yet reaped) process [s]; 0 if it is gone."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS


def rss_bytes(pid: int) -> int:
    """Resident set of a process [bytes]; 0 if it is gone."""
    try:
        with open(f'/proc/{pid}/statm') as f:
            return int(f.read().split()[1]) * _PAGE
    except (OSError, IndexError, ValueError):
        return 0


def exited(pid: int) -> bool:
    """Whether child ``pid`` has exited, leaving it to be reaped (by the supervisor, which
    reads its CPU time from the exit status)."""
    try:
        return os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
    except ChildProcessError:
        return True


def pss_bytes(pid: int) -> int:
    """Proportional set size of a process [bytes] (shared pages split among their users); 0
    if it is gone."""
    try:
        with open(f'/proc/{pid}/smaps_rollup') as f:
            for line in f:
                if line.startswith('Pss:'):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    return 0


def scenario_file(folder: Path, n: int, duration: float) -> Path:
    """The ring scenario of ``n`` robots at 50 Hz (generated once per folder)."""
    path = folder / f'ring_{n}.yaml'
    if not path.exists():
        spec = GenerateSpec(robots=n, control_rate=RATE, duration=duration, name=f'ring_{n}')
        path.write_text(generate(spec, str(path)).text)
    return path


def run_once(
    scenario: Path, *, lockstep: bool, duration: float, k: int, discovery: str, port: int
) -> dict[str, Any]:
    """One run; its measurements (see the module docstring)."""
    logs = Path(tempfile.mkdtemp(prefix=f'scale-{scenario.stem}-'))
    spec = StackSpec.create(
        scenario, lockstep=lockstep, duration=duration, rate=0.0 if lockstep else 1.0,
        record=False, logs=logs, summary=logs / 'summary.json', robots_per_process=k,
        discovery=discovery if discovery != 'server' else f'server:{port}',
        params=['sim:progress_period:=0.0', *PATIENT],
    )  # fmt: skip
    procs = [dataclasses.replace(p, terminal=False) for p in processes(spec)]
    started = time.time()
    with Supervisor(procs, prog='scale') as supervisor:
        supervisor.start()
        pids = {name: child.proc.pid for name, child in supervisor.children.items()}
        sim = supervisor.children['sim'].proc
        end = time.monotonic() + 900
        while not _STARTS.search(_read(logs / 'sim.log')):
            if exited(sim.pid) or time.monotonic() > end:
                supervisor.stop()
                raise RuntimeError(f'{scenario.stem}: the run never started; logs in {logs}')
            time.sleep(0.05)
        cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
        peak = peak_pss = 0
        for sample in itertools.count():
            if exited(sim.pid):
                break
            peak = max(peak, sum(rss_bytes(pid) for pid in pids.values()))
            if sample % 4 == 0:
                peak_pss = max(peak_pss, sum(pss_bytes(pid) for pid in pids.values()))
            time.sleep(0.5)
        cpu1 = {name: cpu_seconds(pid) for name, pid in pids.items() if name != 'sim'}
        supervisor.watch()  # the simulator has exited: it ended the run
        result = supervisor.stop()
    cpu1['sim'] = result.exits['sim'].cpu
    summary = read_summary(logs / 'summary.json')
    if result.code != 0 or summary is None:
        raise RuntimeError(f'{scenario.stem}: the run failed (exit {result.code}); logs in {logs}')
    match = _STARTS.search(_read(logs / 'sim.log'))
    assert match is not None
    steps = summary['steps']
    cpu = sum(cpu1[name] - cpu0[name] for name in cpu0)
    n = len(spec.robot_ids)
    return {
        'robots': n,
        'mode': 'lockstep' if lockstep else 'real time',
        'robots_per_process': k,
        'processes': len(procs),
        'discovery': spec.discovery.mode,
        'steps': steps,
        'wall_s': round(summary['wall_time'], 3),
        'startup_s': round(float(match.group(1)) - started, 2),
        'steps_per_s': round(summary['steps_per_second'], 2),
        'real_time_factor': round(summary['real_time_factor'], 3),
        'miss_rate': round(summary['deadline_misses'] / max(summary['robot_steps'], 1), 5),
        'cpu_ms_per_step': round(1000.0 * cpu / max(steps, 1), 3),
        'rss_mb': round(peak / 2**20, 1),
        'rss_mb_per_robot': round(peak / 2**20 / n, 2),
        'pss_mb': round(peak_pss / 2**20, 1),
        'pss_mb_per_robot': round(peak_pss / 2**20 / n, 2),
        'logs': str(logs),
    }


def reference_check(scenario: Path, duration: float, k: int, port: int) -> dict[str, Any]:
    """A recorded lockstep run of ``scenario``: its largest pose deviation from the sampled
    reference over every step of every robot [m, rad]."""
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message

    from formation_ctrl.core.reference import simulate_sampled
    from formation_ctrl.core.scenario import load_scenario
    from formation_ctrl.recording.reader import open_bag, read_messages

    logs = Path(tempfile.mkdtemp(prefix=f'scale-reference-{scenario.stem}-'))
    spec = StackSpec.create(
        scenario, lockstep=True, duration=duration, record=True, bag=logs / 'bag', logs=logs,
        summary=logs / 'summary.json', robots_per_process=k, discovery=f'server:{port}',
        params=['sim:progress_period:=0.0', *PATIENT],
    )  # fmt: skip
    procs = [dataclasses.replace(p, terminal=False) for p in processes(spec)]
    result = Supervisor(procs, prog='scale').run()
    if result.code != 0:
        raise RuntimeError(f'the recorded run failed (exit {result.code}); logs in {logs}')
    loaded = load_scenario(scenario)
    reference = simulate_sampled(loaded, t_end=duration)
    bag = open_bag(logs / 'bag')
    worst = 0.0
    for col, i in enumerate(loaded.robot_ids):
        msgs = [
            deserialize_message(m.data, Odometry) for m in read_messages(bag, [f'/robot{i}/odom'])
        ]
        xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in msgs])
        yaw = np.unwrap(
            [2 * np.arctan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w) for m in msgs]
        )
        got = np.column_stack((xy, yaw))
        if got.shape != reference.poses[:, :, col].shape:
            raise RuntimeError(
                f'robot {i}: {got.shape[0]} states recorded, {reference.t.size} ref'
            )
        worst = max(worst, float(np.max(np.abs(got - reference.poses[:, :, col]))))
    return {
        'robots': len(loaded.robot_ids),
        'steps': int(reference.t.size),
        'robots_per_process': k,
        'max_pose_deviation': worst,
        'logs': str(logs),
    }


def _read(path: Path) -> str:
    try:
        return path.read_text(errors='replace')
    except OSError:
        return ''


def growth(rows: Sequence[dict[str, Any]], key: str) -> dict[str, tuple[float, float]]:
    """``{'<mode>, K=<k>': (a, b)}``: the fit ``key ~ a N^b`` per mode and grouping."""
    out: dict[str, tuple[float, float]] = {}
    for label, group in _series(rows).items():
        n = np.array([r['robots'] for r in group], dtype=float)
        y = np.array([r[key] for r in group], dtype=float)
        keep = y > 0
        if keep.sum() < 2:
            continue
        b, log_a = np.polyfit(np.log(n[keep]), np.log(y[keep]), 1)
        out[label] = (float(math.exp(log_a)), float(b))
    return out


def _series(rows: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    series: dict[str, list[dict[str, Any]]] = {}
    for row in sorted(rows, key=lambda r: r['robots']):
        series.setdefault(f'{row["mode"]}, K={row["robots_per_process"]}', []).append(row)
    return series


def plot(rows: Sequence[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    panels = [
        ('cpu_ms_per_step', 'CPU per step [ms]'),
        ('startup_s', 'start-up to t = 0 [s]'),
        ('pss_mb', 'total PSS [MB]'),
        ('real_time_factor', 'real-time factor'),
    ]
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    for ax, (key, title) in zip(axes.flat, panels, strict=True):
        for label, group in _series(rows).items():
            n = [r['robots'] for r in group]
            ax.plot(n, [r[key] for r in group], marker='o', label=label)
        ax.set_xscale('log')
        ax.set_yscale('log')
        ax.set_xlabel('robots N')
        ax.set_title(title)
        ax.grid(True, which='both', alpha=0.3)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle('formation_ctrl at scale (50 Hz ring scenarios)')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def machine() -> str:
    model = ''
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    memory = os.sysconf('SC_PHYS_PAGES') * _PAGE / 2**30
    return (
        f'{os.cpu_count()} cores ({model or platform.processor()}), {memory:.0f} GiB, '
        f'kernel {platform.release()}, Python {platform.python_version()}'
    )


def load_average() -> str:
    try:
        return ' '.join(Path('/proc/loadavg').read_text().split()[:3])
    except OSError:
        return '?'


def write_doc(
    path: Path,
    rows: Sequence[dict[str, Any]],
    reference: dict[str, Any] | None,
    figure: Path,
    command: str,
    notes: dict[str, str],
) -> None:
    """The Markdown page: how, the table, the plot, the growth laws and the targets."""
    header = (
        '| N | mode | K | processes | discovery | start-up [s] | steps/s | real-time factor | '
        'miss rate | CPU/step [ms] | RSS [MB] | PSS [MB] | PSS/robot [MB] |'
    )
    table = [header, '|' + '---|' * 13]
    for r in sorted(rows, key=lambda r: (r['mode'], r['robots_per_process'], r['robots'])):
        miss = f'{100 * r["miss_rate"]:.2f} %' if r['mode'] == 'real time' else '-'
        table.append(
            f'| {r["robots"]} | {r["mode"]} | {r["robots_per_process"]} | {r["processes"]} | '
            f'{r["discovery"]} | {r["startup_s"]:.1f} | {r["steps_per_s"]:.1f} | '
            f'{r["real_time_factor"]:.2f} | {miss} | {r["cpu_ms_per_step"]:.1f} | '
            f'{r["rss_mb"]:.0f} | {r["pss_mb"]:.0f} | {r["pss_mb_per_robot"]:.1f} |'
        )
    laws = []
    for key, what in (('cpu_ms_per_step', 'CPU per step [ms]'), ('startup_s', 'start-up [s]'),
                      ('pss_mb', 'total PSS [MB]')):  # fmt: skip
        for label, (a, b) in growth(rows, key).items():
            laws.append(f'- {what}, {label}: {a:.3g} N^{b:.2f}')
    lines = [
        '# The stack at scale',
        '',
        f'Generated by `{command}` on {notes["date"]} ({notes["machine"]}; load average before '
        f'the run {notes["load"]}). {notes["status"]}',
        '',
        'Each row is one run of a generated ring scenario at 50 Hz (polygon formation, circle '
        'trajectory; `scripts/scenario.sh generate N`), through the launcher without a recorder. '
        'K = robots per controller process (`--robots-per-process`); discovery `server` = a '
        'Fast DDS Discovery Server (`--discovery server`), used above '
        f'{LOCALHOST_PARTICIPANTS} participants. Start-up: from the first process start to the '
        "simulator's `the run starts` log line; CPU per step: utime + stime of every process "
        'during the run over the steps; RSS, PSS: the largest totals during the run (RSS counts '
        'shared library pages once per process, PSS splits them). How it is '
        'measured: [benchmarks/scale.py](../benchmarks/scale.py).',
        '',
        *table,
        '',
        f'![cost against N]({os.path.relpath(figure, path.parent)})',
        '',
        'Growth laws (least squares on log-log axes, cost = a N^b):',
        '',
        *laws,
        '',
    ]
    lines += ['Against the targets (a 2-core machine):', '', *targets(rows, reference), '']
    if reference is not None and 'error' not in reference:
        lines += [
            f'Reference check: a recorded lockstep run of {reference["robots"]} robots '
            f'({reference["steps"]} steps, K = {reference["robots_per_process"]}) deviates from '
            f'the sampled reference by at most {reference["max_pose_deviation"]:.3g} (pose, '
            'm and rad, every robot and step).',
            '',
        ]
    path.write_text('\n'.join(lines))


def _pick(rows: Sequence[dict[str, Any]], n: int, mode: str) -> list[dict[str, Any]]:
    return sorted(
        (r for r in rows if r['robots'] == n and r['mode'] == mode),
        key=lambda r: r['robots_per_process'],
    )


def targets(rows: Sequence[dict[str, Any]], reference: dict[str, Any] | None) -> list[str]:
    """The issue's targets, each with what was measured (a line per target)."""

    def each(found: list[dict[str, Any]], text: str) -> str:
        if not found:
            return 'not measured'
        return '; '.join(f'K = {r["robots_per_process"]}: {text.format(**r)}' for r in found)

    realtime = _pick(rows, 50, 'real time')
    lockstep = _pick(rows, 100, 'lockstep')
    starts = _pick(rows, 50, 'lockstep') + _pick(rows, 50, 'real time')
    largest = max((r['robots'] for r in rows), default=0)
    memory = [r for r in rows if r['robots'] == largest]
    out = [
        '- 50 robots in real time at 50 Hz with < 1 % misses: '
        + each(realtime, '{real_time_factor:.2f}x real time, {miss_rate:.2%} misses'),
        '- 100 robots to completion in lockstep: '
        + each(lockstep, '{steps} steps at {steps_per_s:.1f} steps/s'),
    ]
    if reference is not None and 'error' in reference:
        out.append(f'- ... equal to the reference to 1e-9: not checked ({reference["error"]})')
    elif reference is not None:
        out.append(
            f'- ... equal to the reference to 1e-9: {reference["max_pose_deviation"]:.2g} '
            f'({reference["robots"]} robots, K = {reference["robots_per_process"]})'
        )
    out += [
        '- start-up of 50 robots under 30 s: ' + each(starts, '{startup_s:.0f} s ({mode})'),
        f'- memory per robot ({largest} robots, PSS): '
        + each(memory, '{pss_mb_per_robot:.0f} MB ({mode})'),
    ]
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--robots', type=int, nargs='+', default=[3, 10, 25, 50, 100])
    parser.add_argument('--modes', nargs='+', choices=('lockstep', 'realtime'),
                        default=['lockstep', 'realtime'])  # fmt: skip
    parser.add_argument('--groups', type=int, nargs='+', default=[1, 10], metavar='K')
    parser.add_argument('--lockstep-duration', type=float, default=10.0, metavar='S')
    parser.add_argument('--realtime-duration', type=float, default=20.0, metavar='S')
    parser.add_argument('--discovery', choices=('auto', 'local', 'server'), default='auto')
    parser.add_argument('--reference', type=int, metavar='N', help='also check N robots')
    parser.add_argument('--out', type=Path, default=ROOT / 'results' / 'scale.json')
    parser.add_argument('--plot', type=Path, default=ROOT / 'docs' / 'figures' / 'scale.png')
    parser.add_argument('--doc', type=Path, help='write the Markdown page here')
    parser.add_argument('--status', default='', help='a sentence for the page (e.g. how busy)')
    parser.add_argument(
        '--update', action='store_true',
        help='keep the rows of --out that this run does not measure again',
    )  # fmt: skip
    parser.add_argument(
        '--from', dest='saved', type=Path, metavar='JSON',
        help='no runs: write the plot and the page from the results of an earlier run',
    )  # fmt: skip
    args = parser.parse_args()
    if args.saved is not None:
        saved = json.loads(args.saved.read_text())
        notes = {key: saved[key] for key in ('date', 'machine', 'load', 'status')}
        plot(saved['rows'], args.plot)
        if args.doc is not None:
            write_doc(
                args.doc, saved['rows'], saved['reference'], args.plot, saved['command'], notes
            )
        return 0
    command = shlex.join(['python', 'benchmarks/scale.py', *sys.argv[1:]])
    load = load_average()
    port = 11811 + int(os.environ.get('ROS_DOMAIN_ID', '0'))
    folder = Path(tempfile.mkdtemp(prefix='scale-scenarios-'))
    duration = max(args.lockstep_duration, args.realtime_duration)
    plan = [
        (n, mode, k)
        for n in args.robots
        for mode in args.modes
        for k in dict.fromkeys(min(k, n) for k in args.groups)
    ]
    rows: list[dict[str, Any]] = []
    progress = Progress('scale', len(plan), 'runs', every=0.0)
    for done, (n, mode, k) in enumerate(plan):
        progress.update(done)
        participants = math.ceil(n / k) + 2
        discovery = args.discovery
        if discovery == 'auto':
            discovery = 'server' if participants > LOCALHOST_PARTICIPANTS else 'local'
        lockstep = mode == 'lockstep'
        try:
            row = run_once(
                scenario_file(folder, n, duration),
                lockstep=lockstep,
                duration=args.lockstep_duration if lockstep else args.realtime_duration,
                k=k,
                discovery=discovery,
                port=port,
            )
        except (RuntimeError, FormationError, subprocess.SubprocessError) as err:
            print(f'scale: N={n} {mode} K={k}: {err}', file=sys.stderr, flush=True)
            continue
        rows.append(row)
        print(json.dumps(row), flush=True)
    progress.finish()
    reference = None
    if args.reference:
        k = max(args.groups)
        try:
            reference = reference_check(
                scenario_file(folder, args.reference, duration), args.lockstep_duration, k, port
            )
        except (RuntimeError, FormationError) as err:
            print(f'scale: reference check of N={args.reference}: {err}', file=sys.stderr)
            reference = {'robots': args.reference, 'robots_per_process': k, 'error': str(err)}
        print(json.dumps(reference), flush=True)
    measured = len(rows)
    if args.update and args.out.exists():
        earlier = json.loads(args.out.read_text())
        again = {(r['robots'], r['mode'], r['robots_per_process']) for r in rows}
        rows += [
            r for r in earlier['rows']
            if (r['robots'], r['mode'], r['robots_per_process']) not in again
        ]  # fmt: skip
        reference = reference or earlier.get('reference')
        command = f'{earlier["command"]}; then {command}'
    args.out.parent.mkdir(parents=True, exist_ok=True)
    notes = {
        'date': time.strftime('%Y-%m-%d %H:%M'),
        'machine': machine(),
        'load': load,
        'status': args.status,
    }
    args.out.write_text(
        json.dumps({'command': command, **notes, 'rows': rows, 'reference': reference}, indent=1)
    )
    if rows:
        plot(rows, args.plot)
    if args.doc is not None:
        write_doc(args.doc, rows, reference, args.plot, command, notes)
    return 0 if measured == len(plan) else 1


if __name__ == '__main__':
    sys.exit(main())
