"""Run-time formation-change requests as the virtual centre reads and validates them, and the
client's reading of its CHANGE argument (formation_ctrl.ros.virtual_center_node,
formation_ctrl.ros.change_client)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from formation_ctrl.core.errors import ScenarioError
from formation_ctrl.core.scenario import load_scenario, schedule_of
from formation_ctrl.ros.change_client import change_text
from formation_ctrl.ros.virtual_center_node import accept_change, change_request

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = load_scenario(ROOT / 'config' / 'paper_tracking_connected.yaml')


@pytest.mark.parametrize(
    ('text', 'expected'),
    [
        ('{edges: {cut: [[1, 2]]}}', {'edges': {'cut': [[1, 2]]}}),
        ('{"time": 2.5, "edges": {"cut": [[2, 3]]}}', {'time': 2.5, 'edges': {'cut': [[2, 3]]}}),
        ('offsets:\n  2: {x: "0.5", y: "0"}\n', {'offsets': {2: {'x': '0.5', 'y': '0'}}}),
    ],
)
def test_a_request_is_yaml_or_json_text_of_a_mapping(text, expected):
    assert change_request(text) == expected


@pytest.mark.parametrize(
    ('text', 'message'),
    [
        ('[1, 2]', r"'\[1, 2\]' is not a mapping"),
        ('', "'' is not a mapping"),
        ('{edges: [', 'not YAML or JSON'),
    ],
)
def test_a_request_that_is_not_a_mapping_is_refused_naming_it(text, message):
    with pytest.raises(ScenarioError, match=rf'^change request: {message}'):
        change_request(text)


def test_an_accepted_change_applies_at_the_first_unpublished_step_with_a_canonical_entry():
    schedule = schedule_of(SCENARIO)
    accepted = accept_change(schedule, '{edges: {cut: [[1, 2]]}}', 321)
    assert accepted.change.step == 321
    assert json.loads(accepted.change.entry) == {'edges': {'cut': [[1, 2]]}, 'step': 321}
    assert accepted.schedule.neighbours(1, 320) == (2,)
    assert accepted.schedule.neighbours(1, 321) == ()
    # What the other nodes apply from the broadcast entry is the same schedule.
    again = schedule.with_entry(accepted.change.entry)
    assert again.neighbours(2, 321) == accepted.schedule.neighbours(2, 321) == (3,)


@pytest.mark.parametrize(
    ('text', 'message'),
    [
        ('{edges: {cut: [[1, 3]]}}', '1-3 is not an edge at step 100'),
        ('{step: 99, edges: {cut: [[1, 2]]}}', 'step 99 .* is before the earliest step'),
        ('{time: 1}', 'the change changes nothing'),
    ],
)
def test_a_refused_change_names_the_reason_and_leaves_the_schedule_alone(text, message):
    schedule = schedule_of(SCENARIO)
    with pytest.raises(ScenarioError, match=message):
        accept_change(schedule, text, 100)
    assert schedule.changes == () and schedule.neighbours(1, 100) == (2,)


def test_the_client_reads_a_file_or_takes_the_text_itself(tmp_path):
    path = tmp_path / 'change.yaml'
    path.write_text('edges:\n  cut: [[1, 2]]\n')
    assert change_text(str(path)) == path.read_text()
    assert change_text('{edges: {cut: [[1, 2]]}}') == '{edges: {cut: [[1, 2]]}}'
    with pytest.raises(ScenarioError, match="'no_such.yaml' is not a mapping"):
        change_text('no_such.yaml')
