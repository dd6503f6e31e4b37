"""Figures of a run in the style of the paper (matplotlib, Agg backend, no display needed).

* ``paths.png``: robot paths in the plane (dashed) and desired paths (solid), as Fig. 1 and 4;
  start positions (circles), end positions (squares), perturbations (crosses, with arrows).
* ``tracking_error_x.png`` / ``tracking_error_y.png``: e_i^x(t), e_i^y(t) per robot, as
  Fig. 2, 3, 5 and 6; dotted vertical lines at the perturbations.
* ``coordination_errors.png``: |sigma_ij(t)| for the communication edges (every pair when the
  graph has none), log scale.
* ``lyapunov.png``: V(t) of eq. (9), log scale.
* ``inputs.png``: v_i(t) and omega_i(t) (symmetric log scale: the first instants reach
  hundreds of m/s with the paper's gains).

All functions take a :class:`~formation_ctrl.analysis.run_data.RunData` and return a matplotlib
``Figure`` (no pyplot state), or write PNG files.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')

import json  # noqa: E402

import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from formation_ctrl.analysis.metrics import compute_metrics, metrics_markdown, pair_norms  # noqa: E402
from formation_ctrl.analysis.run_data import RunData  # noqa: E402

__all__ = [
    'FIGURES',
    'coordination_figure',
    'inputs_figure',
    'lyapunov_figure',
    'paths_figure',
    'tracking_error_figure',
    'write_figures',
]

#: Output file name -> what it shows.
FIGURES = {
    'paths.png': 'paths in the plane (actual dashed, desired solid)',
    'tracking_error_x.png': 'tracking errors e^x per robot',
    'tracking_error_y.png': 'tracking errors e^y per robot',
    'coordination_errors.png': 'coordination errors |sigma_ij|',
    'lyapunov.png': 'Lyapunov function V(t)',
    'inputs.png': 'inputs v and omega per robot',
}
_SIZE = (6.4, 4.2)


def _color(col: int) -> str:
    return f'C{col % 10}'


def _mark_perturbations(ax: Axes, run: RunData) -> None:
    for p in run.perturbations:
        ax.axvline(p.time, color='0.4', linestyle=':', linewidth=1.0)


def _title(run: RunData, what: str) -> str:
    return f'{run.name}: {what}'


def paths_figure(run: RunData) -> Figure:
    """Paths in the plane: actual (dashed) and desired (solid), one colour per robot."""
    fig = Figure(figsize=(6.4, 5.6), layout='constrained')
    ax = fig.add_subplot()
    for col, i in enumerate(run.robot_ids):
        c = _color(col)
        ax.plot(
            run.desired[:, 0, col],
            run.desired[:, 1, col],
            '-',
            color=c,
            linewidth=1.2,
            label=f'desired {i}',
        )
        ax.plot(
            run.poses[:, 0, col],
            run.poses[:, 1, col],
            '--',
            color=c,
            linewidth=1.2,
            label=f'robot {i}',
        )
        ax.plot(run.poses[0, 0, col], run.poses[0, 1, col], 'o', color=c, markersize=5)
        ax.plot(run.poses[-1, 0, col], run.poses[-1, 1, col], 's', color=c, markersize=5)
    for p in run.perturbations:
        col = run.column(p.robot)
        k = int(np.searchsorted(run.t, p.time))
        if 0 < k < run.t.size:
            before, after = run.poses[k - 1, :2, col], run.poses[k, :2, col]
            ax.annotate(
                '',
                xy=(float(after[0]), float(after[1])),
                xytext=(float(before[0]), float(before[1])),
                arrowprops={'arrowstyle': '->', 'color': 'k', 'linewidth': 0.8},
            )
            ax.plot(after[0], after[1], 'x', color='k', markersize=7)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(True, linewidth=0.3)
    ax.legend(fontsize='small', ncols=2)
    ax.set_title(_title(run, 'paths (actual dashed, desired solid)'), fontsize='medium')
    return fig


def tracking_error_figure(run: RunData, axis: int) -> Figure:
    """e_i^x(t) (``axis`` 0) or e_i^y(t) (``axis`` 1) of every robot [m]."""
    name = 'xy'[axis]
    fig = Figure(figsize=_SIZE, layout='constrained')
    ax = fig.add_subplot()
    for col, i in enumerate(run.robot_ids):
        ax.plot(
            run.t,
            run.errors[:, axis, col],
            color=_color(col),
            linewidth=1.0,
            label=f'$e_{i}^{name}$',
        )
    _mark_perturbations(ax, run)
    ax.set_xlabel('t [s]')
    ax.set_ylabel(f'$e^{name}$ [m]')
    ax.grid(True, linewidth=0.3)
    ax.legend(fontsize='small')
    ax.set_title(_title(run, f'tracking errors ({name} coordinate)'), fontsize='medium')
    return fig


def _positive(values: np.ndarray) -> np.ndarray:
    """Values for a log axis: non-positive entries become NaN (gaps, not -inf)."""
    return np.where(values > 0, values, np.nan)


def coordination_figure(run: RunData) -> Figure:
    """|sigma_ij(t)| [m] of the communication edges (all pairs without edges), log scale."""
    pairs = run.plotted_pairs
    fig = Figure(figsize=_SIZE, layout='constrained')
    ax = fig.add_subplot()
    norms = pair_norms(run, pairs)
    for col, (i, j) in enumerate(pairs):
        ax.semilogy(
            run.t,
            _positive(norms[:, col]),
            color=_color(col),
            linewidth=1.0,
            label=f'$|\\sigma_{{{i}{j}}}|$',
        )
    _mark_perturbations(ax, run)
    what = 'edges' if run.edges else 'all pairs (no communication edges)'
    ax.set_xlabel('t [s]')
    ax.set_ylabel(r'$|\sigma_{ij}|$ [m]')
    ax.grid(True, linewidth=0.3)
    ax.legend(fontsize='small')
    ax.set_title(_title(run, f'coordination errors, {what}'), fontsize='medium')
    return fig


def lyapunov_figure(run: RunData) -> Figure:
    """V(t) of eq. (9), log scale."""
    fig = Figure(figsize=_SIZE, layout='constrained')
    ax = fig.add_subplot()
    ax.semilogy(run.t, _positive(run.V), color='C0', linewidth=1.0)
    _mark_perturbations(ax, run)
    ax.set_xlabel('t [s]')
    ax.set_ylabel('V [-]')
    ax.grid(True, linewidth=0.3)
    ax.set_title(_title(run, 'Lyapunov function V (eq. 9)'), fontsize='medium')
    return fig


def inputs_figure(run: RunData) -> Figure:
    """v_i(t) [m/s] and omega_i(t) [rad/s], symmetric log scale (linear within +-1)."""
    fig = Figure(figsize=(6.4, 6.0), layout='constrained')
    axes = fig.subplots(2, 1, sharex=True)
    labels = (('v', 'v [m/s]'), (r'\omega', r'$\omega$ [rad/s]'))
    for row, (symbol, unit) in enumerate(labels):
        ax = axes[row]
        for col, i in enumerate(run.robot_ids):
            known = np.isfinite(run.inputs[:, row, col])  # a bag may hold them every few steps
            ax.plot(
                run.t[known],
                run.inputs[known, row, col],
                color=_color(col),
                linewidth=1.0,
                label=f'${symbol}_{i}$',
            )
        _mark_perturbations(ax, run)
        ax.set_yscale('symlog', linthresh=1.0)
        ax.set_ylabel(unit)
        ax.grid(True, linewidth=0.3)
        ax.legend(fontsize='small')
    axes[1].set_xlabel('t [s]')
    axes[0].set_title(_title(run, 'inputs (symmetric log scale)'), fontsize='medium')
    return fig


def write_figures(run: RunData, out_dir: Path, dpi: int = 150) -> list[Path]:
    """Write every figure of :data:`FIGURES` as PNG into ``out_dir``; return the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = {
        'paths.png': paths_figure(run),
        'tracking_error_x.png': tracking_error_figure(run, 0),
        'tracking_error_y.png': tracking_error_figure(run, 1),
        'coordination_errors.png': coordination_figure(run),
        'lyapunov.png': lyapunov_figure(run),
        'inputs.png': inputs_figure(run),
    }
    written = []
    for name, fig in figures.items():
        path = out_dir / name
        fig.savefig(path, dpi=dpi)
        written.append(path)
    return written


def write_report(run: RunData, out: Path, figures: bool = True, dpi: int = 150) -> list[Path]:
    """Figures (optional), metrics.json and metrics.md of ``run`` in ``out``; their paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = write_figures(run, out, dpi=dpi) if figures else []
    metrics = compute_metrics(run)
    (out / 'metrics.json').write_text(json.dumps(metrics, indent=2) + '\n')
    (out / 'metrics.md').write_text(metrics_markdown(metrics))
    return [*written, out / 'metrics.json', out / 'metrics.md']
