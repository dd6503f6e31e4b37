"""The reference simulators' bookkeeping: results, step times, the controller's calls, CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from formation_ctrl.cli import reference_cli
from formation_ctrl.core.control_law import control, lyapunov, mu, tracking_error
from formation_ctrl.core.reference import (
    RunResult,
    max_coordination_error,
    max_tracking_error,
    settling_time,
    simulate_continuous,
    simulate_sampled,
)
from formation_ctrl.core.scenario import load_scenario, parse_scenario
from formation_ctrl.core.timebase import step_time
from formation_ctrl.core.trajectory import desired_state

from .conftest import CONFIG, paper_mapping

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(
    scope='module', params=['paper_tracking_connected', 'paper_tracking_connected_printed']
)
def short_run(request: pytest.FixtureRequest) -> RunResult:
    sc = load_scenario(CONFIG / f'{request.param}.yaml')
    return simulate_sampled(sc, t_end=0.5)


def test_a_sampled_run_has_the_documented_shapes_and_step_times(short_run: RunResult) -> None:
    k = 101  # 0 .. 0.5 s at 5 ms
    assert short_run.t.shape == (k,)
    assert short_run.poses.shape == (k, 3, 3)
    assert short_run.errors.shape == (k, 2, 3)
    assert short_run.heading_errors.shape == (k, 3)
    assert short_run.inputs.shape == (k, 2, 3)
    assert short_run.V.shape == (k,)
    assert short_run.robot_ids.tolist() == [1, 2, 3]
    assert [float(t) for t in short_run.t] == [step_time(i, 5_000_000) for i in range(k)]
    assert short_run.mode == 'sampled' and not short_run.diverged


def test_every_sampled_step_is_the_controller_nodes_sequence_of_calls(
    short_run: RunResult,
) -> None:
    sc = load_scenario(CONFIG / f'{short_run.scenario_name}.yaml')
    for k in (0, 1, 37, 100):
        t = step_time(k, sc.period_ns)
        ref = sc.virtual_centre.reference(t)
        own = {}
        for col, robot in enumerate(sc.robots):
            track = sc.heading_track(robot.id)
            desired = desired_state(ref, *robot.offset.evaluate(t), heading=track, t=t)
            pose = short_run.poses[k, :, col]
            own[robot.id] = (pose, desired, *tracking_error(pose, desired, sc.wrap_heading_error))
        errors = {rid: value[2] for rid, value in own.items()}
        for col, robot in enumerate(sc.robots):
            pose, desired, e, theta_e = own[robot.id]
            mu_i = mu(e, errors, robot.gains, sc.couplings(robot.id))
            v, omega = control(pose, desired, theta_e, mu_i, robot.gains)
            assert (v, omega) == tuple(short_run.inputs[k, :, col])  # bit for bit
            assert tuple(e) == tuple(short_run.errors[k, :, col])
        v_k = lyapunov(short_run.errors[k], short_run.heading_errors[k], sc.gains, sc.edges)
        assert v_k == short_run.V[k]


def test_run_results_survive_a_round_trip_through_npz(
    short_run: RunResult, tmp_path: Path
) -> None:
    path = tmp_path / 'run.npz'
    short_run.save(path)
    back = RunResult.load(path)
    for name in ('t', 'poses', 'errors', 'heading_errors', 'inputs', 'V', 'robot_ids'):
        np.testing.assert_array_equal(getattr(back, name), getattr(short_run, name))
    assert (back.mode, back.period_ns, back.diverged, back.scenario_name) == (
        'sampled',
        5_000_000,
        False,
        short_run.scenario_name,
    )
    assert back.scenario_name.startswith('paper_tracking_connected')


def test_a_continuous_run_reports_at_the_output_grid() -> None:
    sc = load_scenario(CONFIG / 'paper_coordination_connected.yaml')
    run = simulate_continuous(sc, t_end=0.2, output_period_ns=20_000_000)
    assert run.t.tolist() == [step_time(k, 20_000_000) for k in range(11)]
    assert run.mode == 'continuous'
    np.testing.assert_array_equal(run.poses[0], np.stack([r.initial_pose for r in sc.robots], 1))


def test_a_continuous_run_applies_a_perturbation_at_its_exact_time() -> None:
    data = paper_mapping('paper_tracking_disconnected')
    data['perturbations'][0]['time'] = 0.1
    data['duration'] = 0.2
    sc = parse_scenario(data, 'short.yaml')
    run = simulate_continuous(sc, output_period_ns=50_000_000)
    k = int(np.flatnonzero(np.isclose(run.t, 0.1))[0])
    before = simulate_continuous(sc, t_end=0.1 - 1e-9, output_period_ns=1_000_000)
    jump = run.poses[k, :, 0] - before.poses[-1, :, 0]
    np.testing.assert_allclose(jump, [1.0, -0.5, 0.0], atol=1e-5)


@pytest.mark.parametrize(
    ('values', 'expected'),
    [
        ([5.0, 0.5, 0.001, 0.002, 0.001], 2.0),
        ([5.0, 0.005, 0.02, 0.002, 0.001], 3.0),
        ([0.001] * 5, 0.0),
        ([1.0, 0.001, 0.001, 0.001, 1.0], None),
    ],
)
def test_settling_time_is_the_start_of_the_final_stretch_below_threshold(
    values: list[float], expected: float | None
) -> None:
    t = np.arange(5.0)
    assert settling_time(t, np.array(values), 0.01) == expected


def test_settling_time_looks_only_inside_its_window() -> None:
    t = np.arange(6.0)
    values = np.array([1.0, 0.001, 0.001, 1.0, 0.001, 0.001])
    assert settling_time(t, values, 0.01, 0.0, 3.0) == 1.0
    assert settling_time(t, values, 0.01, 3.0) == 4.0
    assert settling_time(t, values, 0.01, 10.0) is None


def test_error_summaries_take_norms_per_robot_and_pairs_per_group(short_run: RunResult) -> None:
    e = short_run.errors
    np.testing.assert_allclose(max_tracking_error(short_run), np.linalg.norm(e, axis=1).max(1))
    pair = np.linalg.norm(e[:, :, 0] - e[:, :, 2], axis=1)
    np.testing.assert_allclose(max_coordination_error(short_run, [(1, 3), (2,)]), pair)
    assert max_coordination_error(short_run).min() >= pair.min()


def test_the_cli_writes_npz_and_csv_and_reports_times_to_one_centimetre(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = reference_cli.main(
        [
            str(CONFIG / 'paper_coordination_connected.yaml'),
            '--duration',
            '1',
            '--out',
            str(tmp_path),
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert 'fastest closed-loop mode rho = 142.7 1/s, max stable period 9.00' in out
    assert 'coordination max |sigma_ij| (all pairs) < 1 cm for good from' in out
    run = RunResult.load(tmp_path / 'paper_coordination_connected_sampled_5ms.npz')
    assert run.t[-1] == pytest.approx(1.0)
    lines = (tmp_path / 'paper_coordination_connected_sampled_5ms.csv').read_text().splitlines()
    assert lines[0].startswith('t,V,x_1,y_1,theta_1,e_x_1,e_y_1,theta_e_1,v_1,omega_1,x_2')
    assert len(lines) == 1 + 11  # 10 Hz rows over 1 s


def test_the_cli_refuses_a_too_long_period_unless_told_otherwise(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [
        str(CONFIG / 'paper_tracking_connected.yaml'),
        '--period-ms',
        '10',
        '--out',
        str(tmp_path),
    ]
    assert reference_cli.main([*args, '--duration', '0.1']) == 2
    assert 'control period 10 ms is too long' in capsys.readouterr().err
    assert reference_cli.main([*args, '--duration', '0.1', '--no-period-check']) == 0
    assert (tmp_path / 'paper_tracking_connected_sampled_10ms.npz').exists()


def test_the_cli_runs_the_continuous_mode(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [str(CONFIG / 'paper_tracking_disconnected.yaml'), '--mode', 'continuous']
    assert reference_cli.main([*args, '--duration', '0.5', '--out', str(tmp_path)]) == 0
    assert 'mode continuous' in capsys.readouterr().out
    assert (tmp_path / 'paper_tracking_disconnected_continuous.npz').exists()


def test_the_cli_reports_scenario_errors_with_exit_code_two(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / 'bad.yaml'
    bad.write_text('format_version: 7\n', encoding='utf-8')
    assert reference_cli.main([str(bad), '--out', str(tmp_path)]) == 2
    assert 'bad.yaml: format_version: unsupported format version' in capsys.readouterr().err


def test_the_reference_script_sources_env_and_runs_the_cli() -> None:
    script = ROOT / 'scripts' / 'reference.sh'
    text = script.read_text(encoding='utf-8').splitlines()
    assert text[0] == '#!/usr/bin/env bash'
    assert 'set -euo pipefail' in text
    assert 'source "$(dirname "$0")/env.sh"' in text
    assert text[-1] == 'exec python -m formation_ctrl.cli.reference_cli "$@"'
    assert script.stat().st_mode & 0o111


@pytest.mark.parametrize('mode', ['sampled', 'continuous'])
def test_both_simulators_continue_the_desired_heading_of_the_printed_iv_a_case(mode: str) -> None:
    """At t = 0 every desired velocity points backwards in the centre's frame, and the formation
    frame turns against the path: the heading errors must stay continuous (no 2 pi jumps)."""
    sc = load_scenario(CONFIG / 'paper_tracking_connected_printed.yaml')
    if mode == 'sampled':
        run = simulate_sampled(sc, t_end=12.0)
    else:
        run = simulate_continuous(sc, 12.0, output_period_ns=10_000_000)
    assert not run.diverged and np.all(np.isfinite(run.poses))
    desired = run.heading_errors + run.poses[:, 2, :]  # theta^d at the output times
    assert np.max(np.abs(np.diff(desired, axis=0))) < 0.05
    for col, rid in enumerate(run.robot_ids):
        thetas = [sc.desired_state(int(rid), float(t)).theta for t in run.t[::100]]
        np.testing.assert_allclose(desired[::100, col], thetas, rtol=0, atol=1e-12)
