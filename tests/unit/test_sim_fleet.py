"""The simulator's scalar step and proximity equal their numpy forms to the last bit."""

from __future__ import annotations

import numpy as np
import pytest

from formation_ctrl.core.kinematics import SERIES_BELOW, arc_step
from unicycle_sim.collisions import ProximityMonitor, pairwise_distances
from unicycle_sim.fleet import Fleet, arc_step_lists


@pytest.mark.parametrize('n', [1, 3, 10, 100])
@pytest.mark.parametrize('seed', range(5))
def test_the_step_of_floats_is_arc_step_bit_for_bit(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    poses = rng.uniform(-20, 20, (3, n))
    commands = rng.uniform(-3, 3, (2, n))
    # Turn rates on both sides of the series branch, zero, and large.
    commands[1, ::4] = rng.uniform(-0.9, 0.9, commands[1, ::4].shape) * SERIES_BELOW / 0.0025
    commands[1, 1::5] = 0.0
    for dt in (0.005, 0.3, 2.0):
        expected = arc_step(poses, commands[0], commands[1], dt)
        xs, ys, thetas = poses.tolist()
        vs, omegas = commands.tolist()
        got = np.array(arc_step_lists(xs, ys, thetas, vs, omegas, dt), dtype=np.float64)
        assert np.array_equal(got, expected), dt


def test_a_fleet_of_many_steps_stays_arc_step_bit_for_bit() -> None:
    rng = np.random.default_rng(9)
    poses = rng.uniform(-5, 5, (3, 4))
    fleet = Fleet((1, 2, 3, 4), poses)
    for _ in range(500):
        u = rng.uniform(-2, 2, (2, 4))
        fleet.step(u, 0.005)
        poses = arc_step(poses, u[0], u[1], 0.005)
    assert np.array_equal(fleet.poses, poses)
    assert fleet.pose_rows() == tuple(tuple(row) for row in poses.tolist())
    assert fleet.command_rows() == tuple(tuple(row) for row in u.tolist())


def test_commands_for_another_number_of_robots_are_refused() -> None:
    fleet = Fleet((1, 2), np.zeros((3, 2)))
    with pytest.raises(ValueError, match='commands for 3 robots, the fleet has 2'):
        fleet.step(np.zeros((2, 3)), 0.005)


@pytest.mark.parametrize('as_rows', [False, True])
def test_the_proximity_of_floats_is_pairwise_distances_bit_for_bit(as_rows: bool) -> None:
    rng = np.random.default_rng(4)
    ids = tuple(range(1, 11))
    monitor = ProximityMonitor(ids, 0.5)
    history = [rng.uniform(-3, 3, (3, 10)) for _ in range(20)]
    for k, q in enumerate(history):
        monitor.update(k * 0.005, tuple(map(tuple, q.tolist())) if as_rows else q)
    closest = np.min([pairwise_distances(q) for q in history], axis=0)
    for (i, j), contact in monitor.contacts.items():
        assert contact.min_distance == closest[i - 1, j - 1]
