"""Scenario files from the shell: query, validate, generate (scripts/scenario.sh).

usage: scenario.sh ids FILE         robot ids, space separated
       scenario.sh check FILE       validate; print a one-line summary
       scenario.sh generate N [options] -o FILE
                                    write a valid scenario for N robots (--help for options)
Exits 2 with the validation error (naming the key) if a scenario is invalid, or with the
option at fault. ``generate`` validates the text with the loader (load_scenario, the period
bound included) before it replaces FILE, which it refuses to overwrite without --force.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import yaml

from formation_ctrl.core.errors import ScenarioError
from formation_ctrl.core.generate import (
    GRAPHS,
    HEADINGS,
    SHAPES,
    TRAJECTORIES,
    BaseGains,
    GenerateSpec,
    GraphSpec,
    InitialSpec,
    ShapeSpec,
    TrajectorySpec,
    generate,
)
from formation_ctrl.core.scenario import load_scenario

EXIT_BAD = 2


def _summary(path: str) -> int:
    scenario = load_scenario(path)
    print(
        f'{scenario.name}: {len(scenario.robot_ids)} robots, {len(scenario.edges)} edges, '
        f'{scenario.duration:g} s at {scenario.control_rate:g} Hz'
    )
    return 0


def _ids(path: str) -> int:
    print(' '.join(str(i) for i in load_scenario(path).robot_ids))
    return 0


def _perturbation(text: str) -> tuple[float, int, float, float, float]:
    parts = text.split(',')
    try:
        if len(parts) not in (4, 5):
            raise ValueError
        values = [float(p) for p in parts]
        robot = int(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'{text!r}: expected TIME,ROBOT,DX,DY[,DTHETA] (numbers)'
        ) from None
    return (values[0], robot, values[2], values[3], values[4] if len(values) == 5 else 0.0)


def read_offsets(path: Path) -> tuple[tuple[float, float], ...]:
    """Offsets from a file: a YAML list of [x, y] pairs [m; VC frame], or lines ``x, y`` /
    ``x y`` (CSV-like; ``#`` comments). A ScenarioError naming the file and line if not."""
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as err:
        raise ScenarioError(f'{path}: cannot read the offsets ({err.strerror})') from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        data = None
    rows: list[tuple[str, object]]
    if isinstance(data, list):
        rows = [(f'entry {k}', row) for k, row in enumerate(data, 1)]
    else:
        rows = []
        for number, line in enumerate(text.splitlines(), 1):
            values = line.split('#', 1)[0].replace(',', ' ').split()
            if values:
                rows.append((f'line {number}', values))
    out = []
    for where, row in rows:
        try:
            if not isinstance(row, list | tuple) or len(row) != 2:
                raise ValueError
            x, y = float(row[0]), float(row[1])
        except (TypeError, ValueError):
            raise ScenarioError(f'{path} ({where}): expected two numbers x, y [m]') from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ScenarioError(f'{path} ({where}): offsets must be finite')
        out.append((x, y))
    return tuple(out)


def _generate_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='scenario.sh generate',
        description='Write a valid scenario (format_version 1) for N robots.',
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add = parser.add_argument
    add('robots', type=int, help='number of robots N (ids 1..N)')
    add('-o', '--output', required=True, metavar='FILE', help='the scenario file to write')
    add('--force', action='store_true', help='replace FILE if it exists')
    add('--name', help='scenario name (default: <graph>_<N>)')
    add('--rate', type=float, default=50.0, metavar='HZ', help='control rate [Hz]')
    add('--duration', type=float, default=60.0, metavar='S', help='duration [s]')
    add('--graph', choices=GRAPHS, default='ring', help='communication graph')
    add('--graph-columns', type=int, metavar='C', help='columns of a grid graph')
    add('--extra-edges', type=int, metavar='M', help='random graph: edges beyond a tree (N//2)')
    add('--graph-seed', type=int, default=0, metavar='SEED', help='random graph seed')
    add('--shape', choices=SHAPES, default='polygon', help='formation shape')
    add('--spacing', type=float, default=0.5, metavar='M', help='neighbour spacing [m]')
    add('--shape-columns', type=int, metavar='C', help='columns of a grid formation')
    add('--offsets', type=Path, metavar='FILE', help='offsets file (with --shape offsets)')
    add('--trajectory', choices=TRAJECTORIES, default='circle', help='virtual-centre path')
    add('--speed', type=float, default=0.5, metavar='V', help='virtual-centre speed [m/s]')
    add('--size', type=float, metavar='M', help='circle radius / figure-eight half-width [m]')
    add('--heading', type=float, default=0.0, metavar='RAD', help='heading of a line [rad]')
    add('--centre-heading', choices=HEADINGS, default='tangent', help='theta_vc')
    add('--position-noise', type=float, default=0.1, metavar='M', help='initial [m] per axis')
    add('--heading-noise', type=float, default=0.2, metavar='RAD', help='initial heading [rad]')
    add('--seed', type=int, default=0, help='seed of the initial poses')
    base = BaseGains()
    for gain in ('c_xe', 'c_ye', 'c_theta', 'c_x', 'c_y'):
        flag = '--' + gain.replace('_', '-')
        text = f'base gain {gain} [1/s] (scaled down if the rate needs it)'
        add(flag, dest=gain, type=float, default=getattr(base, gain), metavar='G', help=text)
    add('--margin', type=float, default=0.8, help='period <= MARGIN x the max stable period')
    add(
        '--perturbation',
        type=_perturbation,
        action='append',
        default=[],
        metavar='T,ROBOT,DX,DY[,DTH]',
        help='a scheduled displacement [s, -, m, m, rad]; repeatable',
    )
    return parser


def _generate(argv: Sequence[str]) -> int:
    args = _generate_parser().parse_args(argv)
    output = Path(args.output)
    if output.exists() and not args.force:
        print(
            f'scenario.sh generate: {output} exists (give --force to replace it)', file=sys.stderr
        )
        return EXIT_BAD
    offsets = read_offsets(args.offsets) if args.offsets is not None else ()
    if args.shape == 'offsets' and args.offsets is None:
        raise ScenarioError('--shape offsets needs --offsets FILE')
    spec = GenerateSpec(
        robots=args.robots,
        control_rate=args.rate,
        duration=args.duration,
        graph=GraphSpec(args.graph, args.graph_columns, args.extra_edges, args.graph_seed),
        shape=ShapeSpec(args.shape, args.spacing, args.shape_columns, offsets),
        trajectory=TrajectorySpec(
            args.trajectory, args.speed, args.size, args.heading, args.centre_heading
        ),
        initial=InitialSpec(args.position_noise, args.heading_noise, args.seed),
        gains=BaseGains(args.c_xe, args.c_ye, args.c_theta, args.c_x, args.c_y),
        period_margin=args.margin,
        perturbations=tuple(args.perturbation),
        name=args.name,
        command=shlex.join(
            ['scripts/scenario.sh', 'generate', *(a for a in argv if a != '--force')]
        ),
    )
    result = generate(spec, str(output))
    output.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f'.{output.name}.', dir=output.parent)
    try:
        with os.fdopen(handle, 'w', encoding='utf-8') as f:
            f.write(result.text)
        load_scenario(temporary)  # the file exactly as written, through the loader
        os.replace(temporary, output)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)
    analysis = result.analysis
    print(
        f'{output}: {spec.robots} robots, {len(result.scenario.edges)} edges, '
        f'{spec.duration:g} s at {spec.control_rate:g} Hz; gains x {result.factor:.4g}, '
        f'period {1e3 / spec.control_rate:g} ms <= max stable {analysis.limit * 1e3:.4g} ms'
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    commands = {'ids': _ids, 'check': _summary}
    try:
        if args[:1] == ['generate']:
            return _generate(args[1:])
        if len(args) == 2 and args[0] in commands:
            return commands[args[0]](args[1])
    except (ScenarioError, OSError) as err:
        print(f'scenario error: {err}', file=sys.stderr)
        return EXIT_BAD
    stream = sys.stdout if args[:1] in (['-h'], ['--help']) else sys.stderr
    print(__doc__, file=stream)
    return 0 if stream is sys.stdout else EXIT_BAD


if __name__ == '__main__':
    sys.exit(main())
