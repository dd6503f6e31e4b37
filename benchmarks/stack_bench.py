"""Lockstep speed of the real stack: steps per second, real-time factor and CPU per step.

Starts the virtual centre, one controller per robot and the simulator (lockstep, as fast as
possible, no recording) from the per-node scripts, lets the run finish, and reads the
simulator's own timing line. CPU time is summed over every node between the start of the run
and its end (start-up and imports excluded). Prints one JSON line.

usage: python benchmarks/stack_bench.py SCENARIO [--duration S]
       (run with scripts/env.sh sourced; uses the caller's ROS_DOMAIN_ID)
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from formation_ctrl.core.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / 'scripts'
DONE = re.compile(
    r'run complete: t = ([\d.]+) s, (\d+) steps in ([\d.]+) s wall \((\d+) steps/s, '
    r'real-time factor ([\d.]+)\)'
)


def cpu_seconds(pid: int) -> float:
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def wait_for_line(path: Path, text: str, proc: subprocess.Popen, timeout: float) -> None:
    """Poll a log file for a line (benchmark plumbing; tests wait on topics instead)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists() and text in path.read_text(errors='replace'):
            return
        if proc.poll() is not None:
            raise RuntimeError(f'{proc.args[0]} exited early:\n{path.read_text()[-2000:]}')
        time.sleep(0.02)
    raise RuntimeError(f'no "{text}" in {path} within {timeout} s')


def run(scenario_path: Path, duration: float) -> dict:
    scenario = load_scenario(scenario_path)
    logs = Path(tempfile.mkdtemp(prefix='stack-bench-'))
    procs: dict[str, subprocess.Popen] = {}

    def start(name: str, argv: list[str]) -> None:
        with open(logs / f'{name}.log', 'wb') as log:
            procs[name] = subprocess.Popen(
                argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL
            )

    try:
        start(
            'virtual_center',
            [str(SCRIPTS / 'virtual_center.sh'), str(scenario_path), '--lockstep'],
        )
        for i in scenario.robot_ids:
            start(
                f'controller{i}',
                [str(SCRIPTS / 'controller.sh'), str(scenario_path), str(i), '--lockstep'],
            )
        start(
            'sim',
            [
                str(SCRIPTS / 'sim.sh'), str(scenario_path), '--lockstep',
                '--param', 'real_time_factor:=0.0', '--param', f'duration:={float(duration)}',
                '--param', 'progress_period:=0.0',
            ],
        )  # fmt: skip
        sim = procs['sim']
        wait_for_line(logs / 'sim.log', 'the run starts', sim, 120)
        cpu0 = {name: cpu_seconds(p.pid) for name, p in procs.items()}
        wait_for_line(logs / 'sim.log', 'run complete', sim, 3600)
        cpu1 = {name: cpu_seconds(p.pid) for name, p in procs.items()}
        sim.wait(timeout=30)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(2)
        for p in procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    match = DONE.search((logs / 'sim.log').read_text())
    if match is None:
        raise RuntimeError(f'no timing line in {logs / "sim.log"}')
    steps = int(match.group(2))
    wall = float(match.group(3))
    cpu = {name: cpu1[name] - cpu0[name] for name in cpu0}
    return {
        'benchmark': 'stack_lockstep',
        'scenario': scenario.name,
        'robots': len(scenario.robot_ids),
        'steps': steps,
        'seconds': wall,
        'steps_per_s': round(steps / wall, 1),
        'real_time_factor': round(float(match.group(1)) / wall, 2),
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
    except RuntimeError as err:
        print(f'stack_bench: {err}', file=sys.stderr)
        sys.exit(1)


if __name__ == '__main__':
    main()
