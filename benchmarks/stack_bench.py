"""Lockstep speed of the real stack: steps per second, real-time factor and CPU per step.

Starts the stack through the launcher's description and supervisor (virtual centre, one
controller per robot, the simulator; lockstep, as fast as possible, no recording), lets the
run finish, and reads the simulator's end-of-run summary (JSON). CPU time is summed over
every node between the start of the run and its end (start-up and imports excluded). Prints
one JSON line.

usage: python benchmarks/stack_bench.py SCENARIO [--duration S]
       (run with scripts/env.sh sourced; uses the caller's ROS_DOMAIN_ID)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from formation_ctrl.core.errors import FormationError
from formation_ctrl.launch.spec import StackSpec, processes
from formation_ctrl.launch.summary import read_summary
from formation_ctrl.launch.supervisor import Supervisor


def cpu_seconds(pid: int) -> float:
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def wait_for_line(path: Path, text: str, proc: subprocess.Popen[bytes], timeout: float) -> None:
    """Poll a log file for a line (benchmark plumbing; tests wait on topics instead)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and text in path.read_text(errors='replace'):
            return
        if proc.poll() is not None:
            raise RuntimeError(f'{path.stem} exited early:\n{path.read_text()[-2000:]}')
        time.sleep(0.02)
    raise RuntimeError(f'no "{text}" in {path} within {timeout} s')


def run(scenario_path: Path, duration: float) -> dict:
    logs = Path(tempfile.mkdtemp(prefix='stack-bench-'))
    spec = StackSpec.create(
        scenario_path,
        lockstep=True,
        duration=duration,
        rate=0.0,
        record=False,
        logs=logs,
        summary=logs / 'summary.json',
        params=['sim:progress_period:=0.0'],
    )
    # Nothing to show while it runs: every node writes its log file directly.
    procs = [dataclasses.replace(p, terminal=False) for p in processes(spec)]
    with Supervisor(procs, prog='stack_bench') as supervisor:
        supervisor.start()
        pids = {name: child.proc.pid for name, child in supervisor.children.items()}
        wait_for_line(logs / 'sim.log', 'the run starts', supervisor.children['sim'].proc, 120)
        cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
        supervisor.watch()
        cpu1 = {name: cpu_seconds(pid) for name, pid in pids.items() if name != 'sim'}
        result = supervisor.stop()
    if result.code != 0:
        raise RuntimeError(f'the run failed (exit {result.code}); logs in {logs}')
    cpu1['sim'] = result.exits['sim'].cpu
    try:
        summary = read_summary(logs / 'summary.json')
    except FormationError as err:
        raise RuntimeError(str(err)) from err
    if summary is None:
        raise RuntimeError(f'the simulator wrote no summary; logs in {logs}')
    steps = summary['steps']
    wall = summary['wall_time']
    cpu = {name: cpu1[name] - cpu0[name] for name in cpu0}
    return {
        'benchmark': 'stack_lockstep',
        'scenario': spec.scenario.name,
        'robots': len(spec.robot_ids),
        'steps': steps,
        'seconds': wall,
        'steps_per_s': round(steps / wall, 1),
        'real_time_factor': round(summary['sim_time'] / wall, 2),
        'cpu_ms_per_step': round(1000 * sum(cpu.values()) / steps, 3),
        'cpu_ms_per_step_by_node': {k: round(1000 * v / steps, 3) for k, v in sorted(cpu.items())},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('scenario', type=Path)
    parser.add_argument('--duration', type=float, default=10.0)
    args = parser.parse_args()
    try:
        print(json.dumps(run(args.scenario.resolve(), args.duration)))
    except (RuntimeError, FormationError) as err:
        print(f'stack_bench: {err}', file=sys.stderr)
        sys.exit(1)


if __name__ == '__main__':
    main()
