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

:func:`write_animation` renders the run as a GIF (matplotlib's PillowWriter) or, when ffmpeg
is installed, an MP4: the robots (triangles along their heading), their desired positions
(circles), the communication edges coloured by |sigma_ij| (log scale, green to red) and
trails of the last seconds; frames every ``speed / fps`` s of sim time
(:func:`animation_times`), so a video second shows ``speed`` seconds of the run.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use('Agg')

import json  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

from formation_ctrl.analysis.metrics import compute_metrics, metrics_markdown, pair_norms  # noqa: E402
from formation_ctrl.analysis.run_data import RunData  # noqa: E402
from formation_ctrl.core.errors import FormationError  # noqa: E402
from formation_ctrl.core.progress import Progress  # noqa: E402

__all__ = [
    'ANIMATION_FORMATS',
    'FIGURES',
    'AnimationStyle',
    'animation_times',
    'write_animation',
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


#: Animation formats: file suffix -> the matplotlib writer that makes it.
ANIMATION_FORMATS = {'gif': 'pillow', 'mp4': 'ffmpeg'}


@dataclass(frozen=True)
class AnimationStyle:
    """How an animation is made: ``fps`` frames per video second showing ``speed`` s of sim
    time each; ``trail`` [s] of path behind each robot; |sigma_ij| colours from green at
    ``sigma_good`` to red at ``sigma_bad`` [m]; ``dpi`` and ``size`` [in] of the frames."""

    fps: int = 10
    speed: float = 2.0
    trail: float = 5.0
    sigma_good: float = 0.01
    sigma_bad: float = 1.0
    dpi: int = 80
    size: tuple[float, float] = (6.4, 5.6)


def animation_times(run: RunData, style: AnimationStyle = AnimationStyle()) -> np.ndarray:  # noqa: B008
    """Sim times [s] of the frames: from the first sample every ``speed / fps`` s, and the last
    sample as the final frame."""
    if run.t.size == 0:
        return np.empty(0)
    step = style.speed / style.fps
    times = np.arange(float(run.t[0]), float(run.t[-1]), step)
    return np.append(times, float(run.t[-1]))


def _frame_sample(run: RunData, t: float) -> int:
    """The last sample at or before t."""
    return max(int(np.searchsorted(run.t, t + 1e-12, side='right')) - 1, 0)


def _limits(run: RunData) -> tuple[tuple[float, float], tuple[float, float]]:
    xs = np.concatenate([run.poses[:, 0, :].ravel(), run.desired[:, 0, :].ravel()])
    ys = np.concatenate([run.poses[:, 1, :].ravel(), run.desired[:, 1, :].ravel()])
    xs, ys = xs[np.isfinite(xs)], ys[np.isfinite(ys)]
    span = max(float(np.ptp(xs)), float(np.ptp(ys)), 1.0)
    pad = 0.05 * span
    return (float(xs.min()) - pad, float(xs.max()) + pad), (
        float(ys.min()) - pad,
        float(ys.max()) + pad,
    )


def _triangle(x: float, y: float, theta: float, size: float) -> np.ndarray:
    """Corners (3, 2) of a robot glyph of length ``size`` pointing along theta."""
    c, s = np.cos(theta), np.sin(theta)
    body = np.array([[1.0, 0.0], [-0.6, 0.5], [-0.6, -0.5]]) * size
    return body @ np.array([[c, s], [-s, c]]) + (x, y)


def animation_figure(
    run: RunData,
    style: AnimationStyle = AnimationStyle(),  # noqa: B008
) -> tuple[Figure, Callable[[float], None]]:
    """The animation's figure and ``draw(t)``, which shows the run at sim time t [s]."""
    fig = Figure(figsize=style.size, dpi=style.dpi, layout='constrained')
    ax = fig.add_subplot()
    (x0, x1), (y0, y1) = _limits(run)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect('equal', adjustable='box')
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.grid(True, linewidth=0.3)
    size = 0.02 * max(x1 - x0, y1 - y0)
    norm = LogNorm(style.sigma_good, style.sigma_bad, clip=True)
    cmap = matplotlib.colormaps['RdYlGn_r']
    pairs = list(run.edges)
    edges = [ax.plot([], [], '-', linewidth=2.0, zorder=1)[0] for _ in pairs]
    trails = [
        ax.plot([], [], '-', color=_color(col), linewidth=1.0, alpha=0.7)[0]
        for col in range(len(run.robot_ids))
    ]
    desired: list[Circle] = []
    robots: list[Polygon] = []
    for col, i in enumerate(run.robot_ids):
        circle = Circle((0.0, 0.0), 0.4 * size, fill=False, color=_color(col), linewidth=1.2)
        ax.add_patch(circle)
        desired.append(circle)
        glyph = Polygon(
            _triangle(0.0, 0.0, 0.0, size), closed=True, color=_color(col), label=f'robot {i}'
        )
        ax.add_patch(glyph)
        robots.append(glyph)
    if pairs:
        mappable = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
        fig.colorbar(mappable, ax=ax, label=r'$|\sigma_{ij}|$ [m]', shrink=0.7)
    ax.legend(fontsize='small', loc='upper right')
    ax.set_title(_title(run, f't = {run.t[-1]:.2f} s'), fontsize='medium')
    fig.draw_without_rendering()  # lay the figure out once: every frame has the same layout
    fig.set_layout_engine('none')
    columns = {i: col for col, i in enumerate(run.robot_ids)}

    def draw(t: float) -> None:
        k = _frame_sample(run, t)
        first = max(int(np.searchsorted(run.t, run.t[k] - style.trail)), 0)
        for col in range(len(run.robot_ids)):
            x, y, theta = (float(v) for v in run.poses[k, :, col])
            robots[col].set_xy(_triangle(x, y, theta, size))
            desired[col].center = (float(run.desired[k, 0, col]), float(run.desired[k, 1, col]))
            trails[col].set_data(
                run.poses[first : k + 1, 0, col], run.poses[first : k + 1, 1, col]
            )
        for line, (i, j) in zip(edges, pairs, strict=True):
            a, b = columns[i], columns[j]
            line.set_data(run.poses[k, 0, [a, b]], run.poses[k, 1, [a, b]])
            d = run.errors[k, :, a] - run.errors[k, :, b]
            line.set_color(cmap(norm(max(float(np.hypot(d[0], d[1])), style.sigma_good))))
        ax.set_title(_title(run, f't = {run.t[k]:.2f} s'), fontsize='medium')

    return fig, draw


def write_animation(
    run: RunData,
    path: Path,
    style: AnimationStyle = AnimationStyle(),  # noqa: B008
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Render ``run`` to ``path`` (``.gif``, or ``.mp4`` when ffmpeg exists); the path.

    Raises FormationError for another suffix or an MP4 without ffmpeg. ``progress`` receives
    progress lines (frames rendered, time left).
    """
    kind = path.suffix.lstrip('.').lower()
    writer_name = ANIMATION_FORMATS.get(kind)
    if writer_name is None:
        raise FormationError(f'{path}: an animation is a .gif or an .mp4')
    if not animation.writers.is_available(writer_name):
        raise FormationError(f'{path}: {kind} needs {writer_name}, which is not installed')
    times = animation_times(run, style)
    if times.size == 0:
        raise FormationError(f'{run.source}: no samples to animate')
    fig, draw = animation_figure(run, style)
    job = None
    if progress is not None:
        job = Progress(f'animation {path.name}', int(times.size), 'frames', sink=progress)
    movie = animation.FuncAnimation(fig, lambda n: draw(float(times[n])), frames=times.size)
    writer = animation.writers[writer_name](fps=style.fps)

    def frame_done(n: int, total: int) -> None:
        if job is not None:
            job.update(n + 1)

    path.parent.mkdir(parents=True, exist_ok=True)
    movie.save(str(path), writer=writer, dpi=style.dpi, progress_callback=frame_done)
    if job is not None:
        job.finish()
    return path
