"""The verdict's safety and formation-change fields (synthetic runs with known answers, and a
reference run through the command line)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from formation_ctrl.analysis.verdict import compute_verdict, main, verdict_inputs
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.reference import RunResult, simulate_sampled
from formation_ctrl.core.scenario import load_scenario

from .conftest import CONFIG
from .test_verdict import _synthetic


def test_pairs_closer_than_the_safety_distance_are_violation_episodes() -> None:
    # robots 1 and 2 cross at the origin at t = 5 s: |p1 - p2| = sqrt(2) |t - 5|
    v = compute_verdict(_synthetic(), safety_distance=0.5)
    assert v.safety is not None and v.safety.min_distance == 0.5
    (episode,) = v.safety.violations
    assert episode.pair == (1, 2)
    assert (episode.start, episode.end, episode.samples) == (4.7, 5.3, 7)
    assert '1 safety violation episode(s) (closer than 0.5 m)' in v.issues
    assert compute_verdict(_synthetic()).safety is None


def test_the_filters_steps_and_fallback_stops_are_counted_per_robot_of_the_known_steps() -> None:
    filtered = np.zeros((101, 3))
    filtered[40:60, 0] = 1.0
    filtered[::2, 2] = np.nan
    fallback = np.zeros((101, 3))
    fallback[50, 1] = 1.0
    v = compute_verdict(_synthetic(), safety_distance=0.1, filtered=filtered, fallback=fallback)
    assert v.safety is not None
    assert [(f.robot, f.saturated, f.steps) for f in v.safety.filtered] == [
        (1, 20, 101),
        (2, 0, 101),
        (3, 0, 50),
    ]
    assert v.safety.fallback_count == 1
    assert '1 safety fallback stop(s)' in v.issues
    data = json.loads(v.to_json())
    assert data['safety']['filtered'][0]['share'] == pytest.approx(20 / 101)
    assert '## Safety filter' in v.to_markdown()
    with pytest.raises(FormationError, match='safety flags of shape'):
        compute_verdict(_synthetic(), safety_distance=0.1, filtered=np.zeros((3, 3)))


def test_a_rise_of_v_at_a_formation_change_is_not_a_rise() -> None:
    t = np.round(np.arange(101) * 0.1, 10)
    v_values = np.exp(-2.0 * t)
    v_values[60:] *= 3.0
    assert compute_verdict(_synthetic(V=v_values)).v_rise_count == 1
    changed = compute_verdict(_synthetic(V=v_values), change_times=(6.0, 99.0))
    assert changed.v_rise_count == 0 and changed.changes == (6.0,)
    assert 'The formation changed at t = 6 s.' in changed.to_markdown()


def test_a_reference_run_carries_what_the_verdict_needs_through_its_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sc = load_scenario(CONFIG / 'crossing_paths.yaml')
    path = tmp_path / 'run.npz'
    run = simulate_sampled(sc, t_end=10.0)
    run.save(path)
    assert run.filtered is not None
    loaded = RunResult.load(path)
    assert loaded.safety_distance == 0.3
    np.testing.assert_array_equal(loaded.filtered, run.filtered)
    assert verdict_inputs(loaded)['safety_distance'] == 0.3
    assert main([str(path)]) == 0
    data = json.loads((tmp_path / 'verdict.json').read_text(encoding='utf-8'))
    assert data['safety']['min_distance'] == 0.3 and data['safety']['violations'] == []
    assert sum(r['saturated'] for r in data['safety']['filtered']) == int(run.filtered.sum())
    assert 'collision' not in capsys.readouterr().out


def test_the_scenario_gives_the_safety_distance_and_change_times_of_a_bag() -> None:
    assert verdict_inputs(None, CONFIG / 'formation_change.yaml') == {
        'safety_distance': None,
        'change_times': (20.0, 40.0),
    }
    assert verdict_inputs(None, CONFIG / 'crossing_paths.yaml')['safety_distance'] == 0.3
    assert verdict_inputs(None, None) == {}
