"""plot.sh / plot_cli on reference-simulator output, and on a bag holding the same run.

The metrics are checked against values computed here directly from the RunResult arrays with
plain numpy (not with formation_ctrl.analysis.metrics or reference.settling_time). Tolerances:
times are sample times, so they must match exactly (to 1e-9 s); values come from the same
float64 arrays, so they must agree to 1e-12 relative; through a bag every array survives
exactly (float64 CDR) except the heading, which comes back from a quaternion (1e-12 rad), and
V, which the bag holds as per-robot shares (1e-12 relative).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from formation_ctrl.analysis.plotting import FIGURES
from formation_ctrl.analysis.run_data import from_bag, load_run
from formation_ctrl.cli.plot_cli import main as plot_main
from formation_ctrl.core.reference import RunResult, simulate_sampled
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.recording.types import MessageTypes
from formation_ctrl.recording.writer import BagWriter
from formation_ctrl.ros.interfaces import stack_topic_table

from .bag_helpers import clock, odometry, perturbation_event, status, tracking_error

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / 'config' / 'paper_tracking_connected.yaml'
T_END = 26.0  # covers the perturbation at 25 s
PNG = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, RunResult]:
    scenario = load_scenario(SCENARIO)
    result = simulate_sampled(scenario, t_end=T_END)
    path = tmp_path_factory.mktemp('ref') / 'run.npz'
    result.save(path)
    return path, result


def settle(t: np.ndarray, values: np.ndarray, threshold: float) -> float | None:
    above = [k for k in range(values.size) if values[k] >= threshold]
    if not above:
        return float(t[0])
    return None if above[-1] == values.size - 1 else float(t[above[-1] + 1])


def test_plot_cli_on_a_reference_run_writes_the_figures_and_metrics_that_match_the_arrays(
    reference, tmp_path
):
    npz, result = reference
    assert plot_main([str(npz), '--out', str(tmp_path), '--scenario', str(SCENARIO)]) == 0
    for name in FIGURES:
        data = (tmp_path / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000, name
    metrics = json.loads((tmp_path / 'metrics.json').read_text())
    assert (tmp_path / 'metrics.md').read_text().startswith('# Metrics: paper_tracking_connected')

    t = result.t
    norms = np.sqrt(result.errors[:, 0, :] ** 2 + result.errors[:, 1, :] ** 2)
    worst = norms.max(axis=1)
    conv = metrics['convergence']['tracking']
    assert conv['1cm']['whole_run'] == pytest.approx(settle(t, worst, 0.01), abs=1e-9)
    before = t < 25.0
    expected_before = settle(t[before], worst[before], 0.01)
    assert conv['1cm']['segments'][0]['time'] == pytest.approx(expected_before, abs=1e-9)
    sigma = np.max(
        [
            np.hypot(*(result.errors[:, :, a] - result.errors[:, :, b]).T)
            for a, b in ((0, 1), (0, 2), (1, 2))
        ],
        axis=0,
    )
    coord = metrics['convergence']['coordination']['1cm']['whole_run']
    assert coord == settle(t, sigma, 0.01) or coord == pytest.approx(settle(t, sigma, 0.01))
    final = metrics['final']
    for col, i in enumerate(result.robot_ids):
        row = final['robots'][str(i)]
        assert row['ex'] == pytest.approx(result.errors[-1, 0, col], rel=1e-12, abs=1e-18)
        assert row['theta_e'] == pytest.approx(result.heading_errors[-1, col], rel=1e-12)
        peak = metrics['peaks']['robots'][str(i)]
        assert peak['v'] == pytest.approx(np.abs(result.inputs[:, 0, col]).max(), rel=1e-12)
        assert peak['omega'] == pytest.approx(np.abs(result.inputs[:, 1, col]).max(), rel=1e-12)
    (p,) = metrics['perturbations']
    kp = int(np.flatnonzero(t >= 25.0)[0])
    assert p['time'] == pytest.approx(t[kp]) and p['robot'] == 1
    for col, i in enumerate(result.robot_ids):
        row = p['robots'][str(i)]
        assert row['error_before'] == pytest.approx(norms[kp - 1, col], rel=1e-12)
        assert row['peak_error'] == pytest.approx(norms[kp:, col].max(), rel=1e-12)
        recovered = settle(t[kp:], norms[kp:, col], 0.01)
        expected = None if recovered is None else recovered - t[kp]
        assert row['recovery_1cm'] == pytest.approx(expected, abs=1e-9)
    assert metrics['lyapunov']['V0'] == pytest.approx(result.V[0], rel=1e-12)


def write_bag_of(result: RunResult, path: Path) -> None:
    """The run as the stack would record it: clock, odometry, tracking errors, status, events."""
    writer = BagWriter(path, MessageTypes(), {'scenario_name': 'ref-as-bag'})
    ids = [int(i) for i in result.robot_ids]
    for topic, spec in stack_topic_table(ids).items():
        writer.add_topic(topic, spec.type_name)
    (path / 'scenario.yaml').write_text(SCENARIO.read_text())
    kp = int(np.flatnonzero(result.t >= 25.0)[0])
    for k in range(result.t.size):
        t_ns = k * result.period_ns
        writer.write('/clock', clock(t_ns), t_ns, 0)
        for col, i in enumerate(ids):
            writer.write(f'/robot{i}/odom', odometry(i, t_ns, result.poses[k, :, col]), t_ns, 0)
            ex, ey = result.errors[k, :, col]
            data = tracking_error(i, k, t_ns, ex, ey, result.heading_errors[k, col])
            writer.write(f'/robot{i}/tracking_error', data, t_ns, 0)
            v, omega = result.inputs[k, :, col]
            data = status(i, k, t_ns, v, omega, result.V[k] / len(ids))
            writer.write(f'/robot{i}/status', data, t_ns, 0)
        if k == kp:
            writer.write('/perturbations', perturbation_event(1, k, t_ns, 1.0, -0.5), t_ns, 0)
    writer.close()


def test_the_same_plotting_works_on_a_bag_of_the_run_and_gives_the_same_numbers(
    reference, tmp_path
):
    npz, result = reference
    write_bag_of(result, tmp_path / 'bag')
    from_npz = load_run(npz, SCENARIO)
    run = from_bag(tmp_path / 'bag')
    assert run.robot_ids == from_npz.robot_ids and run.edges == from_npz.edges
    np.testing.assert_array_equal(run.t, from_npz.t)
    np.testing.assert_array_equal(run.errors, from_npz.errors)
    np.testing.assert_array_equal(run.poses[:, :2], from_npz.poses[:, :2])
    np.testing.assert_array_equal(run.inputs, from_npz.inputs)
    np.testing.assert_allclose(run.poses[:, 2], from_npz.poses[:, 2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.V, from_npz.V, rtol=1e-12)
    np.testing.assert_array_equal(run.desired, from_npz.desired)
    assert run.perturbations == from_npz.perturbations

    assert plot_main([str(tmp_path / 'bag'), '--no-figures']) == 0
    assert plot_main([str(npz), '--out', str(tmp_path / 'npz'), '--no-figures']) == 0
    from_bag_metrics = json.loads((tmp_path / 'bag' / 'plots' / 'metrics.json').read_text())
    from_npz_metrics = json.loads((tmp_path / 'npz' / 'metrics.json').read_text())
    for key in ('convergence', 'final', 'peaks', 'perturbations', 'integrals'):
        assert from_bag_metrics[key] == from_npz_metrics[key], key
    assert from_bag_metrics['lyapunov']['V0'] == pytest.approx(result.V[0], rel=1e-12)


def test_plot_sh_runs_and_reports_bad_input(reference, tmp_path):
    npz, _ = reference
    done = subprocess.run(
        [str(ROOT / 'scripts' / 'plot.sh'), str(npz), '--out', str(tmp_path), '--no-figures'],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert str(tmp_path / 'metrics.json') in done.stdout
    assert plot_main([str(tmp_path / 'nothing-here')]) == 1
