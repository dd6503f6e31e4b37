"""run.sh --view and view.sh: which processes, with which arguments; option errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from formation_ctrl.cli.view_cli import main as view_main
from formation_ctrl.launch.cli import _run_parser
from formation_ctrl.launch.spec import ROLES, StackSpec, processes

from .test_launch_spec import INSTALL, SCENARIO, D, S, declared_parameters

ROOT = Path(__file__).resolve().parents[2]
VIEW_SOURCES = {
    'observer': ROOT / 'src/formation_ctrl/formation_ctrl/ros/observer_node.py',
    'viewer': ROOT / 'src/formation_ctrl/formation_ctrl/recording/foxglove_bridge_node.py',
}
LIB = '/ws/install/formation_ctrl/lib/formation_ctrl'


@pytest.mark.parametrize('role', sorted(VIEW_SOURCES))
def test_the_launcher_knows_exactly_the_parameters_the_view_nodes_declare(role: str) -> None:
    assert set(ROLES[role].parameters) == declared_parameters(VIEW_SOURCES[role])


def test_with_view_the_observer_and_viewer_start_before_the_stack_and_are_waited_for() -> None:
    spec = StackSpec.create(SCENARIO, record=False, view=True, params=['viewer:port:=9000'])
    procs = {p.name: p for p in processes(spec, INSTALL)}
    assert list(procs)[:3] == ['observer', 'viewer', 'virtual_center']
    sim_time = ('-p', 'use_sim_time:=true')
    assert procs['observer'].argv == (f'{LIB}/observer', '--ros-args', '-p', S, '-p', D, *sim_time)
    assert procs['viewer'].argv == (f'{LIB}/viewer', '--ros-args', '-p', 'port:=9000')
    assert {'/observer', '/viewer'} <= set(spec.sim_wait_list())


def test_without_view_nothing_of_the_view_starts() -> None:
    spec = StackSpec.create(SCENARIO, record=False)
    assert not {'observer', 'viewer'} & {p.role for p in processes(spec, INSTALL)}
    assert '/viewer' not in spec.sim_wait_list()


def test_run_sh_takes_view() -> None:
    assert _run_parser().parse_args(['--view']).view is True
    assert _run_parser().parse_args([]).view is False


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        (['--port', '70000'], '--port 70000: not a port number'),
        (['--param', 'sim:duration:=3'], "--param 'sim:duration:=3': view.sh starts only"),
        (['--param', 'viewer:colour:=red'], "unknown parameter 'colour' of the live view"),
        (['no_such_scenario'], "scenario 'no_such_scenario': no such file"),
    ],
)
def test_view_sh_refuses_bad_options_before_starting_anything(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert view_main(args) == 2
    assert message in capsys.readouterr().err
