"""Controller features through the real stack: the safety filter's sensing, formation changes
(scheduled and at run time), /diagnostics, the stamped velocity command."""

from __future__ import annotations

import numpy as np

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario

from .conftest import CONFIG
from .test_lockstep import POSE_TOLERANCE, run_lockstep


def assert_equals(recorder, reference, ids) -> None:
    for col, i in enumerate(ids):
        t, poses = recorder.poses(i)
        np.testing.assert_array_equal(t, reference.t)
        deviation = np.max(np.abs(poses - reference.poses[:, :, col]))
        assert deviation < POSE_TOLERANCE, f'robot {i}: largest pose deviation {deviation:.3g}'
        steps, errors = recorder.errors(i)
        np.testing.assert_array_equal(steps, np.arange(len(reference.t)))
        assert np.max(np.abs(errors - reference.errors[:, :, col])) < POSE_TOLERANCE


def test_the_safety_filter_in_lockstep_senses_the_same_poses_as_the_reference(stack, probe):
    duration = 20.0
    recorder = run_lockstep(stack, probe, 'crossing_paths', duration)
    scenario = load_scenario(CONFIG / 'crossing_paths.yaml')
    reference = simulate_sampled(scenario, t_end=duration)
    assert reference.filtered.any()
    assert_equals(recorder, reference, scenario.robot_ids)
    for col, i in enumerate(scenario.robot_ids):
        statuses = recorder.messages(f'/robot{i}/status')
        assert [s.step for s in statuses] == list(range(len(reference.t)))
        flags = np.array([(s.filtered, s.fallback) for s in statuses])
        np.testing.assert_array_equal(flags[:, 0], reference.filtered[:, col])
        np.testing.assert_array_equal(flags[:, 1], reference.fallback[:, col])
