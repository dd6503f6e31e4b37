"""Proximity reports: distances, closest approach and contact episodes."""

import numpy as np
import pytest

from unicycle_sim.collisions import ProximityMonitor, pairwise_distances


def test_pairwise_distances_are_the_euclidean_distances_of_the_positions():
    poses = np.array([[0.0, 3.0, 0.0], [0.0, 4.0, 1.0], [0.3, -2.0, 9.0]])
    d = pairwise_distances(poses)
    assert d.shape == (3, 3)
    np.testing.assert_allclose(d, d.T)
    assert d[0, 1] == pytest.approx(5.0) and d[0, 2] == pytest.approx(1.0)
    assert np.all(np.diag(d) == 0.0)


def test_a_contact_episode_is_reported_once_when_it_starts():
    monitor = ProximityMonitor((1, 2, 3), limit=0.2)
    far = np.array([[0.0, 1.0, 5.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    near = far.copy()
    near[0, 1] = 0.1
    assert monitor.update(0.0, far) == []
    started = monitor.update(0.005, near)
    assert [c.pair for c in started] == [(1, 2)]
    assert monitor.update(0.010, near) == []
    assert monitor.update(0.015, far) == []
    again = monitor.update(0.020, near)
    assert [c.pair for c in again] == [(1, 2)] and again[0].episodes == 2
    contact = monitor.contacts[(1, 2)]
    assert contact.steps_in_contact == 3
    assert contact.min_distance == pytest.approx(0.1) and contact.min_time == 0.005
    assert monitor.closest().pair == (1, 2)


def test_a_zero_limit_reports_no_contact_but_still_tracks_the_closest_approach():
    monitor = ProximityMonitor((4, 7), limit=0.0)
    assert monitor.update(1.0, np.zeros((3, 2))) == []
    assert monitor.closest().min_distance == 0.0


@pytest.mark.parametrize('limit', [-0.1, float('nan'), float('inf')])
def test_an_invalid_contact_distance_is_rejected(limit):
    with pytest.raises(ValueError, match='contact distance'):
        ProximityMonitor((1, 2), limit)


def test_the_recent_closest_approach_is_that_since_the_last_take_and_then_starts_again():
    monitor = ProximityMonitor((1, 2, 3), limit=0.0)
    assert monitor.take_recent() == (float('inf'), None)
    monitor.update(0.0, np.array([[0.0, 1.0, 5.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    monitor.update(0.1, np.array([[0.0, 3.0, 3.5], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert monitor.take_recent() == (0.5, (2, 3))
    monitor.update(0.2, np.array([[0.0, 3.0, 9.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert monitor.take_recent() == (3.0, (1, 2))
    assert monitor.closest().min_distance == 0.5
