"""Command line behind scripts/plot.sh: figures, a metrics report and an animation of runs.

Usage::

    python -m formation_ctrl.cli.plot_cli RUN [RUN ...] [--out DIR] [--scenario YAML]
        [--dpi N] [--no-figures] [--animation [gif|mp4]] [--fps N] [--speed S]

Each RUN is a bag (rosbag2 directory or MCAP file, from the recorder) or a reference-simulator
run (``.npz`` written by ``RunResult.save``, e.g. by scripts/reference.sh). The scenario
(graph, perturbations, desired paths) is the one stored in the bag, else ``--scenario``, else
for an ``.npz`` ``config/<scenario_name>.yaml``. Writes, for one RUN into DIR (default
``<bag>/plots`` or ``<npz stem>-plots`` next to the file), for several RUNs into
``DIR/<run name>`` (default: each run's own default): the PNG figures of
:mod:`formation_ctrl.analysis.plotting`, ``metrics.json``
(:func:`formation_ctrl.analysis.metrics.compute_metrics`), ``metrics.md`` and, with
``--animation``, ``animation.gif`` (or ``.mp4``, which needs ffmpeg; :func:`write_animation`:
``--fps`` frames per second, each showing ``--speed`` s of sim time). Prints the paths written.
Progress lines with the time left go to stderr (runs done, messages read, frames rendered).
A run that cannot be read is reported and skipped; the exit status is then 1.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from formation_ctrl.analysis.plotting import (
    ANIMATION_FORMATS,
    AnimationStyle,
    write_animation,
    write_report,
)
from formation_ctrl.analysis.run_data import load_run, stderr_progress
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.progress import Progress


def default_out(run_path: Path) -> Path:
    """``<bag>/plots`` for a bag, ``<dir>/<stem>-plots`` for an .npz or .mcap file."""
    if run_path.is_dir():
        return run_path / 'plots'
    return run_path.with_name(f'{run_path.stem}-plots')


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='plot.sh',
        description='Figures like the paper, a metrics report and an animation of runs.',
    )
    parser.add_argument('runs', nargs='+', metavar='RUN', help='bag directory, MCAP or .npz')
    parser.add_argument(
        '--out', help='output directory (default: <bag>/plots); with several runs, DIR/<run>'
    )
    parser.add_argument('--scenario', help='scenario YAML (default: the one in the bag)')
    parser.add_argument('--dpi', type=int, default=150, help='PNG resolution (default 150)')
    parser.add_argument('--no-figures', action='store_true', help='metrics only')
    parser.add_argument(
        '--animation',
        nargs='?',
        const='gif',
        choices=sorted(ANIMATION_FORMATS),
        help='also render animation.gif (default) or animation.mp4 (needs ffmpeg)',
    )
    parser.add_argument('--fps', type=int, default=10, help='animation frames per second (10)')
    parser.add_argument(
        '--speed', type=float, default=2.0, help='sim seconds per animation second (2)'
    )
    return parser


def _outputs(paths: Sequence[Path], out: str | None) -> list[Path]:
    if out is None:
        return [default_out(p) for p in paths]
    if len(paths) == 1:
        return [Path(out)]
    names = [p.stem if p.suffix in ('.npz', '.mcap') else p.name for p in paths]
    if len(set(names)) != len(names):
        raise FormationError('--out with several runs of the same name: give each its own')
    return [Path(out) / name for name in names]


def plot_one(path: Path, out: Path, args: argparse.Namespace) -> list[Path]:
    """The report (and animation) of one run; the paths written."""
    run = load_run(path, args.scenario, progress=stderr_progress)
    stderr_progress(f'plot: {run.t.size} samples of {run.name} read; writing {out}')
    written = write_report(run, out, figures=not args.no_figures, dpi=args.dpi)
    if args.animation:
        style = AnimationStyle(fps=args.fps, speed=args.speed)
        target = out / f'animation.{args.animation}'
        written.append(write_animation(run, target, style, progress=stderr_progress))
    return written


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.fps < 1 or not args.speed > 0:
        print('plot: --fps must be >= 1 and --speed > 0', file=sys.stderr)
        return 2
    paths = [Path(p) for p in args.runs]
    try:
        outs = _outputs(paths, args.out)
    except FormationError as exc:
        print(f'plot: {exc}', file=sys.stderr)
        return 2
    job = Progress('plot', len(paths), 'runs', every=0.0) if len(paths) > 1 else None
    failed = 0
    for n, (path, out) in enumerate(zip(paths, outs, strict=True)):
        if job is not None:
            job.update(n)
        try:
            written = plot_one(path, out, args)
        except (FormationError, OSError) as exc:
            print(f'plot: {path}: {exc}', file=sys.stderr)
            failed += 1
            continue
        for item in written:
            print(item, flush=True)
    if job is not None:
        job.finish()
    if failed:
        print(f'plot: {failed} of {len(paths)} runs failed', file=sys.stderr)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
