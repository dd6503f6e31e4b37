"""Animations of a run (analysis.plotting.write_animation) and plot.sh over several runs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib import animation
from matplotlib.patches import Circle, Polygon
from PIL import Image

from formation_ctrl.analysis.plotting import (
    AnimationStyle,
    animation_figure,
    animation_times,
    write_animation,
)
from formation_ctrl.analysis.run_data import RunData, from_run_result
from formation_ctrl.cli.plot_cli import main as plot_main
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / 'config' / 'paper_tracking_connected.yaml'
SMALL = AnimationStyle(fps=5, speed=1.0, dpi=40, size=(4.0, 3.5))


def frame_count(path: Path) -> int:
    with Image.open(path) as gif:
        return int(gif.n_frames)  # type: ignore[attr-defined]


@pytest.fixture(scope='module')
def short_run() -> RunData:
    scenario = load_scenario(SCENARIO)
    return from_run_result(simulate_sampled(scenario, t_end=1.0), scenario, 'short.npz')


def test_frames_come_every_speed_over_fps_seconds_and_end_at_the_last_sample(short_run) -> None:
    times = animation_times(short_run, SMALL)
    np.testing.assert_allclose(times, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0], atol=1e-12)
    assert animation_times(short_run, AnimationStyle(fps=10, speed=2.0)).size == 6


def test_a_gif_of_a_short_run_has_one_frame_per_time(short_run, tmp_path: Path) -> None:
    lines: list[str] = []
    path = write_animation(short_run, tmp_path / 'a' / 'run.gif', SMALL, progress=lines.append)
    assert frame_count(path) == animation_times(short_run, SMALL).size
    with Image.open(path) as gif:
        assert gif.size == (160, 140)
    assert lines[-1].startswith('animation run.gif: 100 % (6 / 6 frames)')


def test_each_frame_shows_the_robots_their_desired_positions_and_coloured_edges(
    short_run,
) -> None:
    fig, draw = animation_figure(short_run, SMALL)
    k = 100  # t = 0.5 s on the 5 ms grid
    draw(float(short_run.t[k]) + 1e-4)  # between samples: the last sample at or before t
    ax = fig.axes[0]
    glyphs = [p for p in ax.patches if isinstance(p, Polygon)]
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    for col in range(len(short_run.robot_ids)):
        x, y, theta = short_run.poses[k, :, col]
        tip = glyphs[col].get_xy()[0]
        size = math.hypot(tip[0] - x, tip[1] - y)
        assert size > 0
        assert math.atan2(tip[1] - y, tip[0] - x) == pytest.approx(
            math.remainder(theta, 2 * math.pi), abs=1e-9
        )
        assert circles[col].center == pytest.approx(tuple(short_run.desired[k, :, col]))
    edges = [line for line in ax.lines if np.size(line.get_xdata()) == 2]
    assert len(edges) == len(short_run.edges) == 2
    assert ax.get_title().endswith('t = 0.50 s')


def test_a_format_other_than_gif_or_mp4_is_refused(short_run, tmp_path: Path) -> None:
    with pytest.raises(FormationError, match=r'a \.gif or an \.mp4'):
        write_animation(short_run, tmp_path / 'run.avi', SMALL)


@pytest.mark.skipif(animation.writers.is_available('ffmpeg'), reason='ffmpeg is installed')
def test_an_mp4_without_ffmpeg_is_refused_naming_it(short_run, tmp_path: Path) -> None:
    with pytest.raises(FormationError, match='mp4 needs ffmpeg, which is not installed'):
        write_animation(short_run, tmp_path / 'run.mp4', SMALL)


def test_plot_sh_over_several_runs_shows_progress_and_skips_a_bad_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = load_scenario(SCENARIO)
    runs = []
    for name, duration in (('first', 0.6), ('second', 0.4)):
        path = tmp_path / f'{name}.npz'
        simulate_sampled(scenario, t_end=duration).save(path)
        runs.append(str(path))
    missing = str(tmp_path / 'missing.npz')
    args = [*runs, missing, '--out', str(tmp_path / 'out'), '--animation', '--fps', '5']
    args += ['--speed', '1', '--dpi', '40']
    assert plot_main(args) == 1
    captured = capsys.readouterr()
    for name, frames in (('first', 4), ('second', 3)):
        assert frame_count(tmp_path / 'out' / name / 'animation.gif') == frames
        assert (tmp_path / 'out' / name / 'metrics.json').is_file()
        assert str(tmp_path / 'out' / name / 'paths.png') in captured.out
    assert 'plot: 33 % (1 / 3 runs)' in captured.err and 'left' in captured.err
    assert f'plot: {missing}:' in captured.err
    assert 'plot: 1 of 3 runs failed' in captured.err


def test_several_runs_of_one_name_cannot_share_an_output_directory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / 'a').mkdir()
    (tmp_path / 'b').mkdir()
    args = [str(tmp_path / 'a' / 'run.npz'), str(tmp_path / 'b' / 'run.npz'), '--out', 'x']
    assert plot_main(args) == 2
    assert 'several runs of the same name' in capsys.readouterr().err
