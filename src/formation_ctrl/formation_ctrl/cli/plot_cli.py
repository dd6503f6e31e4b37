"""Command line behind scripts/plot.sh: figures and a metrics report of one run.

Usage::

    python -m formation_ctrl.cli.plot_cli RUN [--out DIR] [--scenario YAML] [--dpi N]
        [--no-figures]

RUN is a bag (rosbag2 directory or MCAP file, from the recorder) or a reference-simulator run
(``.npz`` written by ``RunResult.save``, e.g. by scripts/reference.sh). The scenario (graph,
perturbations, desired paths) is the one stored in the bag, else ``--scenario``, else for an
``.npz`` ``config/<scenario_name>.yaml``. Writes into DIR (default ``<bag>/plots`` or
``<npz stem>-plots`` next to the file) the PNG figures of
:mod:`formation_ctrl.analysis.plotting`, ``metrics.json``
(:func:`formation_ctrl.analysis.metrics.compute_metrics`) and ``metrics.md``; prints the paths.
Progress of long bags goes to stderr. Exit status 1 with a message on a bad input.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from formation_ctrl.analysis.plotting import write_report
from formation_ctrl.analysis.run_data import load_run, stderr_progress
from formation_ctrl.core.errors import FormationError


def default_out(run_path: Path) -> Path:
    """``<bag>/plots`` for a bag, ``<dir>/<stem>-plots`` for an .npz or .mcap file."""
    if run_path.is_dir():
        return run_path / 'plots'
    return run_path.with_name(f'{run_path.stem}-plots')


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='plot.sh', description='Figures like the paper and a metrics report of one run.'
    )
    parser.add_argument('run', help='bag directory, MCAP file, or reference-run .npz')
    parser.add_argument('--out', help='output directory (default: <bag>/plots)')
    parser.add_argument('--scenario', help='scenario YAML (default: the one in the bag)')
    parser.add_argument('--dpi', type=int, default=150, help='PNG resolution (default 150)')
    parser.add_argument('--no-figures', action='store_true', help='metrics only')
    args = parser.parse_args(argv)
    path = Path(args.run)
    started = time.monotonic()
    try:
        run = load_run(path, args.scenario, progress=stderr_progress)
        out = Path(args.out) if args.out else default_out(path)
        stderr_progress(f'plot: {run.t.size} samples of {run.name} read; writing {out}')
        written = write_report(run, out, figures=not args.no_figures, dpi=args.dpi)
    except (FormationError, OSError) as exc:
        print(f'plot: {exc}', file=sys.stderr)
        return 1
    for item in written:
        print(item)
    stderr_progress(f'plot: done in {time.monotonic() - started:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
