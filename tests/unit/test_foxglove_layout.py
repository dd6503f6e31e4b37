"""The Foxglove layout (formation_ctrl.recording.foxglove_layout) and its committed copy."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from formation_ctrl.cli.view_cli import main as view_main
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.recording.foxglove_layout import LAYOUT_FILE, layout, layout_json
from formation_ctrl.ros import interfaces as ifc
from formation_ctrl.ros.convert import import_message_type

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / 'config' / 'paper_tracking_connected.yaml'


def paper_layout_text() -> str:
    scenario = load_scenario(PAPER)
    edges = [(e.i, e.j) for e in scenario.edges if e.c_x or e.c_y]
    return layout_json(scenario.robot_ids, edges)


def test_the_committed_layout_is_the_generated_one_for_the_papers_robots() -> None:
    assert (ROOT / LAYOUT_FILE).read_text() == paper_layout_text(), (
        f'{LAYOUT_FILE} is stale: scripts/view.sh --layout {LAYOUT_FILE}'
    )


def _leaves(tree: Any) -> list[str]:
    if isinstance(tree, str):
        return [tree]
    assert set(tree) == {'direction', 'first', 'second', 'splitPercentage'}
    assert tree['direction'] in ('row', 'column') and 0 < tree['splitPercentage'] < 100
    return _leaves(tree['first']) + _leaves(tree['second'])


def test_the_mosaic_shows_every_configured_panel_once() -> None:
    data = layout((1, 2, 3), [(1, 2), (2, 3)])
    assert set(data) == {'configById', 'globalVariables', 'userNodes', 'playbackConfig', 'layout'}
    leaves = _leaves(data['layout'])
    assert sorted(leaves) == sorted(data['configById'])
    assert all(re.fullmatch(r'(3D|Plot|DiagnosticSummary)![a-z_0-9]+', p) for p in leaves)


_PATH = re.compile(r'^(?P<topic>/[\w/]+)\.(?P<field>\w+)(\[(?P<index>\d+)\])?$')


def _topics(robot_ids: tuple[int, ...]) -> dict[str, ifc.Topic]:
    table = ifc.stack_topic_table(robot_ids)
    table.update({ifc.stack_topic(t): t for t in ifc.VIEWER_TOPICS})
    return table


@pytest.mark.parametrize('robot_ids', [(1, 2, 3), (2, 5)])
def test_every_plotted_path_is_a_numeric_field_of_a_topic_the_stack_publishes(
    robot_ids: tuple[int, ...],
) -> None:
    edges = list(zip(robot_ids, robot_ids[1:], strict=False))
    data = layout(robot_ids, edges)
    topics = _topics(robot_ids)
    plotted = []
    for panel_id, config in data['configById'].items():
        if not panel_id.startswith('Plot!'):
            continue
        assert config['foxglovePanelTitle']
        for series in config['paths']:
            match = _PATH.match(series['value'])
            assert match, series['value']
            topic = topics[match['topic']]
            msg_type: Any = import_message_type(topic.type_name)
            fields = msg_type.get_fields_and_field_types()
            kind = fields[match['field']]
            assert kind in ('double', 'sequence<double>'), (series['value'], kind)
            assert (match['index'] is not None) == kind.startswith('sequence')
            assert series['timestampMethod'] == 'receiveTime'  # the viewer sends sim time
            plotted.append(series['value'])
    for i in robot_ids:
        for path in ('tracking_error.ex', 'tracking_error.ey', 'status.v', 'status.omega'):
            assert f'/robot{i}/{path}' in plotted
    assert '/lyapunov.data' in plotted
    assert [p for p in plotted if p.startswith('/coordination_errors')] == [
        f'/coordination_errors.data[{k}]' for k in range(len(edges))
    ]


def test_the_3d_panel_follows_world_and_shows_the_markers_and_the_health_panel_diagnostics() -> (
    None
):
    configs = layout((1, 2), [(1, 2)])['configById']
    three_d = configs['3D!formation']
    assert three_d['followTf'] == ifc.WORLD_FRAME
    assert three_d['topics'] == {'/markers': {'visible': True}}
    assert three_d['scene']['transforms']['showLabel'] is True
    assert configs['DiagnosticSummary!health']['topicToRender'] == '/diagnostics'


def test_view_sh_writes_the_layout_of_a_scenario(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / 'sub' / 'ring.json'
    assert view_main(['ten_robots_ring', '--layout', str(out)]) == 0
    data = json.loads(out.read_text())
    scenario = load_scenario(ROOT / 'config' / 'ten_robots_ring.yaml')
    series = data['configById']['Plot!v']['paths']
    assert [s['label'] for s in series] == [f'v_{i}' for i in scenario.robot_ids]
    assert capsys.readouterr().out.strip() == str(out)
