"""Theorems 3.1 and 3.2, eq. (10) along runs, Remark 3.3 and the perturbation of Section IV-A."""

from __future__ import annotations

import numpy as np
import pytest

from formation_ctrl.core.reference import (
    max_coordination_error,
    max_tracking_error,
    simulate_continuous,
    simulate_sampled,
)
from formation_ctrl.core.scenario import parse_scenario

from .conftest import continuous, paper, paper_mapping, sampled, without_perturbations

TRACKING = (
    'paper_tracking_connected',
    'paper_tracking_disconnected',
    'paper_tracking_connected_printed',
)


def _at(t: np.ndarray, time: float) -> int:
    return int(np.searchsorted(t, time - 1e-9))


@pytest.mark.parametrize('name', TRACKING)
def test_theorem_3_1_drives_every_tracking_error_to_zero(name: str) -> None:
    run = continuous(name)
    err = max_tracking_error(run)
    before = _at(run.t, 25.0) - 1
    assert err[before] < 0.1 * err[0]
    assert err[-1] < 1e-4
    assert np.max(np.abs(run.heading_errors[-1])) < 1e-4
    assert run.V[-1] < 1e-8 * run.V[0]


@pytest.mark.parametrize(
    'name',
    [*TRACKING, 'paper_coordination_connected'],
)
def test_v_never_increases_between_perturbations(name: str) -> None:
    run = continuous(name)
    steps = np.diff(run.V)
    jump = [_at(run.t, p.time) for p in paper(name).perturbations]
    smooth = np.ones(steps.size, dtype=bool)
    for k in jump:
        smooth[k - 1] = False
    assert np.all(steps[smooth] <= 1e-9 * run.V[0])
    for k in jump:
        assert run.V[k] > run.V[k - 1]  # the displacement of robot 1 raises V


def test_theorem_3_2_coordinates_the_robots_but_does_not_track() -> None:
    run = continuous('paper_coordination_connected')
    sigma = max_coordination_error(run)
    assert sigma[0] > 1.0
    assert sigma[-1] < 1e-5
    assert np.max(np.abs(run.heading_errors[-1])) < 1e-4
    # Remark 3.4: a common offset from the desired trajectory remains.
    assert np.min(np.linalg.norm(run.errors[-1], axis=0)) > 0.5


def test_without_coupling_the_coordination_law_neither_tracks_nor_coordinates() -> None:
    run = continuous('paper_coordination_disconnected')
    assert max_coordination_error(run)[-1] > 1.0
    assert np.max(np.abs(run.heading_errors[-1])) < 1e-4


def test_remark_3_3_coordinates_only_inside_connected_components() -> None:
    line = "'0.5 + 0.4*t'"
    robots = []
    poses = ([-1.0, 1.5, 0.3], [0.5, -1.0, -0.4], [1.5, 2.0, 0.9], [-2.0, -2.5, 0.1])
    for k, pose in enumerate(poses):
        robots.append(
            {
                'id': k + 1,
                'initial_pose': pose,
                'gains': {'c_xe': 0.0, 'c_ye': 0.0, 'c_theta': 1.0},
                'offset': {'x': 0.0, 'y': 0.5 * k - 0.75},
            }
        )
    data = {
        'format_version': 1,
        'name': 'two_components',
        'duration': 25.0,
        'control_rate': 200.0,
        'virtual_centre': {'x': line.strip("'"), 'y': 0.0, 'theta': 0.0},
        'robots': robots,
        'edges': [
            {'between': [1, 2], 'c_x': 4.0, 'c_y': 6.0},
            {'between': [3, 4], 'c_x': 5.0, 'c_y': 5.0},
        ],
    }
    sc = parse_scenario(data, 'two_components')
    assert sc.components() == [(1, 2), (3, 4)]
    run = simulate_continuous(sc, output_period_ns=50_000_000)
    inside = max_coordination_error(run, sc.components())
    across = max_coordination_error(run, [(1, 3)])
    assert inside[-1] < 1e-4
    assert across[-1] > 0.1
    assert np.max(np.abs(run.heading_errors[-1])) < 1e-3


def test_unperturbed_robots_ignore_the_perturbation_when_disconnected() -> None:
    name = 'paper_tracking_disconnected'
    calm = simulate_sampled(without_perturbations(name))
    hit = sampled(name)
    np.testing.assert_array_equal(hit.poses[:, :, 1:], calm.poses[:, :, 1:])
    assert np.max(np.abs(hit.poses[:, :2, 0] - calm.poses[:, :2, 0])) > 0.5
    calm_c = simulate_continuous(without_perturbations(name), output_period_ns=10_000_000)
    np.testing.assert_allclose(continuous(name).poses[:, :, 1:], calm_c.poses[:, :, 1:], atol=1e-6)


def test_unperturbed_robots_leave_their_trajectories_to_keep_formation_when_connected() -> None:
    name = 'paper_tracking_connected'
    calm = simulate_sampled(without_perturbations(name))
    hit = sampled(name)
    k = _at(hit.t, 25.0)
    np.testing.assert_array_equal(hit.poses[:k, :, 1:], calm.poses[:k, :, 1:])
    moved = np.linalg.norm(hit.poses[k:, :2, 1:] - calm.poses[k:, :2, 1:], axis=1).max(axis=0)
    assert np.all(moved > 0.05)


def test_the_sampled_run_approaches_the_continuous_run_as_the_period_shrinks() -> None:
    # Start 1-2 cm and 0.05 rad off the desired states: the paper's start (metres off, gains of
    # hundreds) makes the first steps so violent that every period gives a different transient.
    mapping = paper_mapping('paper_tracking_connected')
    mapping['perturbations'] = []
    mapping['duration'] = 8.0
    plan = without_perturbations('paper_tracking_connected')
    for k, robot in enumerate(mapping['robots']):
        d = plan.desired_state(robot['id'], 0.0)
        robot['initial_pose'] = [
            float(d.position[0]) + 0.02 * (k - 1),
            float(d.position[1]) - 0.01,
            d.theta + 0.05 * (1 - k),
        ]
    sc = parse_scenario(mapping, 'near the desired trajectory')
    exact = simulate_continuous(sc, output_period_ns=5_000_000)
    gaps = {}
    for period_ms in (5, 1):
        run = simulate_sampled(sc, period_ns=period_ms * 1_000_000)
        rows = np.searchsorted(run.t, exact.t - 1e-12)
        gaps[period_ms] = np.max(np.abs(run.poses[rows, :2] - exact.poses[:, :2]))
    assert gaps[1] < gaps[5] < 5e-3
    assert gaps[5] / gaps[1] > 3.0  # first order in the period


def test_a_five_ms_period_behaves_like_continuous_time_with_the_paper_gains() -> None:
    run = sampled('paper_tracking_connected')
    err = max_tracking_error(run)
    assert not run.diverged
    assert err[_at(run.t, 25.0) - 1] < 0.01
    assert err[-1] < 1e-4
    coord = sampled('paper_coordination_connected')
    assert max_coordination_error(coord)[-1] < 1e-4


def test_a_ten_ms_period_diverges_with_the_paper_gains() -> None:
    run = sampled('paper_tracking_connected', 10_000_000, 10.0)
    assert run.diverged or max_tracking_error(run)[-1] > 10.0
    assert np.max(max_tracking_error(run)[_at(run.t, 3.0) :]) > 100.0
    coord = sampled('paper_coordination_connected', 10_000_000, 20.0)
    sigma = max_coordination_error(coord)
    assert np.min(sigma[_at(coord.t, 10.0) :]) > 0.1  # never coordinates
    assert np.max(np.abs(coord.inputs[-100:, 1])) > 10.0  # and keeps spinning


def test_the_heading_branch_decides_where_the_coordinated_formation_ends_up() -> None:
    data = paper_mapping('paper_coordination_connected')
    data['duration'] = 20.0
    unwrapped = simulate_sampled(parse_scenario(data, 'unwrapped'))
    data['heading_error'] = 'wrapped'
    wrapped = simulate_sampled(parse_scenario(data, 'wrapped'))
    # Robot 1 starts at heading pi against a desired heading of about -0.12 rad.
    assert unwrapped.heading_errors[0, 0] < -np.pi < wrapped.heading_errors[0, 0] <= np.pi
    assert wrapped.heading_errors[0, 0] - unwrapped.heading_errors[0, 0] == pytest.approx(
        2 * np.pi
    )
    for run in (unwrapped, wrapped):
        assert max_coordination_error(run)[-1] < 1e-3
    offset = np.abs(unwrapped.errors[-1, :, 0] - wrapped.errors[-1, :, 0])
    assert np.max(offset) > 0.1
