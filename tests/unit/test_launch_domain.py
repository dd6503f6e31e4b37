"""The launcher's domain check without a ROS graph: which graph entries are another stack's,
what the helper's answers mean, and that a refusal starts nothing (exit 2 naming them)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from formation_ctrl.launch import cli, domain
from formation_ctrl.launch.domain import DomainCheck, check_domain, refusal
from formation_ctrl.launch.spec import StackSpec
from formation_ctrl.launch.supervisor import RunResult
from formation_ctrl.ros.domain_check import stack_members

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / 'config' / 'paper_tracking_connected.yaml'


def test_the_simulator_centre_controllers_and_stack_services_are_a_stack_in_any_namespace():
    nodes = [
        ('unicycle_sim', '/'), ('virtual_center', '/'), ('controller', '/robot12'),
        ('controller', '/fleet_b/robot1'), ('test_probe', '/'), ('controller', '/arm'),
        ('recorder', '/'), ('_ros2cli_daemon_0', '/'),
    ]  # fmt: skip
    services = [
        ('/perturb', ['formation_msgs/srv/Perturb']),
        ('/fleet_b/change_formation', ['formation_msgs/srv/ChangeFormation']),
        ('/perturb_other', ['formation_msgs/srv/Perturb']),
        ('/x/perturb', ['std_srvs/srv/Trigger']),
        ('/virtual_center/get_parameters', ['rcl_interfaces/srv/GetParameters']),
    ]
    assert stack_members(nodes, services) == [
        'node /fleet_b/robot1/controller',
        'node /robot12/controller',
        'node /unicycle_sim',
        'node /virtual_center',
        'service /fleet_b/change_formation',
        'service /perturb',
    ]


def test_nodes_of_no_stack_are_not_a_stack():
    assert stack_members([('test_probe', '/'), ('viewer', '/')], []) == []


def fake_helper(monkeypatch, code: int, out: str = '', err: str = '') -> None:
    script = f'import sys; print({out!r}); print({err!r}, file=sys.stderr); sys.exit({code})'
    monkeypatch.setattr(domain, 'HELPER', (sys.executable, '-c', script))


def spec(**options) -> StackSpec:
    return StackSpec.create(SCENARIO, record=False, **options)


@pytest.mark.parametrize(
    ('code', 'out', 'err', 'expected'),
    [
        (0, '', '', DomainCheck()),
        (1, 'node /unicycle_sim\nservice /perturb', '', DomainCheck(
            found=('node /unicycle_sim', 'service /perturb'))),
        (2, '', 'domain_check: ROS did not start (boom)', DomainCheck(
            error='domain_check: ROS did not start (boom)')),
    ],
)  # fmt: skip
def test_the_helpers_answer_is_clear_found_or_an_error(monkeypatch, code, out, err, expected):
    fake_helper(monkeypatch, code, out, err)
    assert check_domain(spec()) == expected


def test_a_run_with_its_own_discovery_server_has_nothing_to_check(monkeypatch):
    fake_helper(monkeypatch, 1, 'node /unicycle_sim')
    assert check_domain(spec(discovery='server:11999')).skipped


def test_the_refusal_names_the_members_the_domain_and_the_ways_out():
    text = refusal(('node /unicycle_sim', 'service /perturb'), {'ROS_DOMAIN_ID': '43'})
    assert text.startswith(
        'ROS_DOMAIN_ID 43 already holds another stack (node /unicycle_sim, service /perturb)'
    )
    assert 'ROS_DOMAIN_ID=44 scripts/run.sh' in text and '--allow-shared-domain' in text


class NoSupervisor:
    def __init__(self, *args: object, **kwargs: object) -> None:
        raise AssertionError('a process was started')


def test_a_run_on_a_domain_with_another_stack_exits_2_naming_it_before_starting_anything(
    monkeypatch, tmp_path, capsys
):
    fake_helper(monkeypatch, 1, 'node /virtual_center')
    monkeypatch.setattr(cli, 'Supervisor', NoSupervisor)
    logs = tmp_path / 'logs'
    assert cli.main(['run', '--no-record', '--logs', str(logs)]) == 2
    err = capsys.readouterr().err
    assert 'run.sh: ROS_DOMAIN_ID' in err and 'another stack (node /virtual_center)' in err
    assert not logs.exists()


def test_allow_shared_domain_skips_the_check_and_a_failed_check_only_warns(
    monkeypatch, tmp_path, capsys
):
    class Done:
        def __init__(self, *args: object, **kwargs: object) -> None:
            pass

        def run(self):
            return RunResult(0, False, 'sim', {})

    monkeypatch.setattr(cli, 'Supervisor', Done)
    fake_helper(monkeypatch, 1, 'node /unicycle_sim')
    assert cli.main(['run', '--no-record', '--allow-shared-domain', '--logs', str(tmp_path)]) == 0
    fake_helper(monkeypatch, 2, '', 'domain_check: ROS did not start (x)')
    assert cli.main(['run', '--no-record', '--logs', str(tmp_path / 'b')]) == 0
    assert 'could not check the ROS domain for another stack (domain_check: ROS did not start' in (
        capsys.readouterr().err
    )
