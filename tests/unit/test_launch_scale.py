"""The launcher at scale: discovery modes, several robots per process, a process waited for
(the Discovery Server) and stopped last, and their command-line options."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import pytest

from formation_ctrl.core.errors import ParameterError
from formation_ctrl.core.scenario import read_scenario_text, scenario_digest
from formation_ctrl.launch import cli, supervisor
from formation_ctrl.launch.groups import group_alive
from formation_ctrl.launch.spec import (
    DISCOVERY_ROLE,
    Discovery,
    ProcessSpec,
    StackSpec,
    controller_groups,
    processes,
)
from formation_ctrl.launch.supervisor import EXIT_FAILED, EXIT_OK, RunResult, Supervisor

from .test_launch_supervisor import FAST, dummies, stopped

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / 'config' / 'paper_tracking_connected.yaml'
INSTALL = Path('/ws/install')
LIB = '/ws/install/formation_ctrl/lib/formation_ctrl'
S = f'scenario:={SCENARIO}'
D = f'scenario_digest:={scenario_digest(read_scenario_text(SCENARIO))}'


def spec(tmp_path: Path, **options) -> StackSpec:
    options.setdefault('record', False)
    options.setdefault('logs', tmp_path / 'logs')
    return StackSpec.create(SCENARIO, **options)


# --- discovery -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('text', 'expected'),
    [
        ('local', Discovery()),
        ('server', Discovery('server', start=True)),
        ('server:12000', Discovery('server', port=12000, start=True)),
        ('server:10.0.0.1:11811', Discovery('server', host='10.0.0.1')),
        ('server:sim-host.lan:4000', Discovery('server', host='sim-host.lan', port=4000)),
        ('static:10.0.0.2', Discovery('static', peers=('10.0.0.2',))),
        ('static:10.0.0.2,b;10.0.0.4', Discovery('static', peers=('10.0.0.2', 'b', '10.0.0.4'))),
    ],
)  # fmt: skip
def test_every_discovery_mode_parses(text, expected):
    assert Discovery.parse(text) == expected


@pytest.mark.parametrize(
    ('text', 'message'),
    [
        ('multicast', 'expected local, server[:PORT], server:HOST:PORT or static'),
        ('local:1', 'expected local'),
        ('server:0', 'PORT must be a number in 1..65535'),
        ('server:70000', 'PORT must be a number in 1..65535'),
        ('server:host:', 'PORT must be a number'),
        ('server:bad host!:11811', "'bad host!' is not an IPv4 address or a host name"),
        ('static:', 'give the peers'),
        ('static:10.0.0.2,,10.0.0.3', 'give the peers'),
    ],
)
def test_a_bad_discovery_mode_is_refused_naming_the_option(text, message):
    with pytest.raises(ParameterError, match=r'--discovery ') as err:
        Discovery.parse(text)
    assert message in str(err.value)


def test_server_mode_starts_the_server_first_and_points_every_node_at_it(tmp_path):
    stack = spec(tmp_path, record=True, bag=tmp_path / 'bag', discovery='server:12345')
    procs = processes(stack, INSTALL)
    server = procs[0]
    assert server.role == DISCOVERY_ROLE and server.name == 'discovery_server'
    assert server.argv == (
        f'{sys.prefix}/bin/fast-discovery-server', '-i', '0', '-l', '127.0.0.1', '-p', '12345',
    )  # fmt: skip
    assert (
        server.ready == 'Server is running'
        and server.log == tmp_path / 'logs/discovery_server.log'
    )
    for proc in procs[1:]:
        env = dict(proc.env)
        assert env['ROS_DISCOVERY_SERVER'] == '127.0.0.1:12345', proc.name
        # The start-up gate and the recorder read the whole graph: super clients.
        expected = 'TRUE' if proc.role in ('sim', 'recorder') else 'FALSE'
        assert env['ROS_SUPER_CLIENT'] == expected, proc.name


def test_an_existing_server_is_used_not_started(tmp_path):
    procs = processes(spec(tmp_path, discovery='server:10.1.2.3:11811'), INSTALL)
    assert DISCOVERY_ROLE not in {p.role for p in procs}
    assert {dict(p.env)['ROS_DISCOVERY_SERVER'] for p in procs} == {'10.1.2.3:11811'}


def test_static_peers_mean_unicast_to_the_peers_and_no_server(tmp_path):
    procs = processes(spec(tmp_path, discovery='static:10.0.0.2,10.0.0.3'), INSTALL)
    for proc in procs:
        assert dict(proc.env) == {
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
            'ROS_STATIC_PEERS': '10.0.0.2;10.0.0.3',
            'ROS_DISCOVERY_SERVER': '',
        }


def test_local_discovery_leaves_the_environment_alone(tmp_path):
    procs = processes(spec(tmp_path, executor='lean'), INSTALL)
    assert {p.env for p in procs} == {(('FORMATION_EXECUTOR', 'lean'),)}


# --- several robots per process ------------------------------------------------------------------


@pytest.mark.parametrize(
    ('k', 'groups', 'names'),
    [
        (1, ((1,), (2,), (3,)), ['controller1', 'controller2', 'controller3']),
        (2, ((1, 2), (3,)), ['controllers1-2', 'controller3']),
        (3, ((1, 2, 3),), ['controllers1-3']),
        (10, ((1, 2, 3),), ['controllers1-3']),
    ],
)
def test_robots_are_grouped_k_per_process_in_scenario_order(tmp_path, k, groups, names):
    stack = spec(tmp_path, robots_per_process=k)
    assert controller_groups(stack) == groups
    procs = processes(stack, INSTALL)
    assert [p.name for p in procs if p.role == 'controller'] == names
    assert [p.name for p in procs][-1] == 'sim'
    assert stack.sim_wait_list()[1:] == tuple(f'/robot{i}/controller' for i in (1, 2, 3))


def test_a_group_gets_its_robots_before_ros_args_and_no_namespace_or_robot_id(tmp_path):
    stack = spec(tmp_path, robots_per_process=2, lockstep=True, v_max=2, link_delay=1)
    got = {p.name: p.argv for p in processes(stack, INSTALL)}
    assert got['controllers1-2'] == (
        f'{LIB}/controller_group', '1', '2', '--ros-args', '-p', S, '-p', D,
        '-p', 'use_sim_time:=true', '-p', 'lockstep:=true', '-p', 'v_max:=2.0',
        '-p', 'link_delay_steps:=1',
    )  # fmt: skip
    assert got['controller3'] == (
        f'{LIB}/controller', '--ros-args', '-r', '__ns:=/robot3', '-p', S, '-p', D,
        '-p', 'robot_id:=3', '-p', 'use_sim_time:=true', '-p', 'lockstep:=true',
        '-p', 'v_max:=2.0', '-p', 'link_delay_steps:=1',
    )  # fmt: skip


@pytest.mark.parametrize('k', [0, -1, True, 1.5])
def test_a_bad_robots_per_process_is_refused(tmp_path, k):
    with pytest.raises(ParameterError, match='--robots-per-process .*: must be a whole number'):
        spec(tmp_path, robots_per_process=k)


# --- the command line ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        (['--discovery', 'bogus'], "run.sh: --discovery 'bogus': expected local"),
        (['--robots-per-process', '0'], 'run.sh: --robots-per-process 0: must be a whole'),
    ],
)
def test_a_bad_scale_option_exits_2_naming_it(monkeypatch, tmp_path, capsys, args, message):
    monkeypatch.setattr(cli, 'Supervisor', None)  # nothing may start
    logs = tmp_path / 'logs'
    assert cli.main(['run', *args, '--no-record', '--logs', str(logs)]) == 2
    assert message in capsys.readouterr().err
    assert not logs.exists()


def execs(monkeypatch) -> list[tuple[tuple[str, ...], dict[str, str]]]:
    ran: list[tuple[tuple[str, ...], dict[str, str]]] = []
    monkeypatch.setattr(cli.os, 'execve', lambda path, argv, env: ran.append((argv, env)))
    return ran


def test_a_controller_start_with_several_robots_runs_them_in_one_process(monkeypatch, tmp_path):
    ran = execs(monkeypatch)
    cli.main(['node', 'controller', str(SCENARIO), '3', '1', '--lockstep'])
    [(argv, _)] = ran
    assert argv[:4] == (f'{ROOT}/install/formation_ctrl/lib/formation_ctrl/controller_group',
                        '3', '1', '--ros-args')  # fmt: skip
    assert '__ns:=/robot3' not in argv and 'lockstep:=true' in argv


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        (['1', '1'], 'controller.sh: ROBOT: each robot once (got 1 1)'),
        (['1', '9'], "controller.sh: ROBOT 9: not a robot of 'paper_tracking_connected'"),
    ],
)
def test_a_bad_robot_list_is_refused(monkeypatch, capsys, args, message):
    ran = execs(monkeypatch)
    assert cli.main(['node', 'controller', str(SCENARIO), *args]) == 2
    assert message in capsys.readouterr().err and ran == []


@pytest.mark.parametrize('role', ['sim', 'controller', 'virtual_center'])
def test_a_node_start_in_server_mode_connects_to_the_server_without_starting_one(
    monkeypatch, role
):
    ran = execs(monkeypatch)
    robot = ['2'] if role == 'controller' else []
    cli.main(['node', role, str(SCENARIO), *robot, '--discovery', 'server:12001'])
    [(argv, env)] = ran
    assert 'fast-discovery-server' not in argv[0]
    assert env['ROS_DISCOVERY_SERVER'] == '127.0.0.1:12001'
    assert env['ROS_SUPER_CLIENT'] == ('TRUE' if role == 'sim' else 'FALSE')


# --- a process waited for, stopped last ----------------------------------------------------------

SERVER = r"""
import os, signal, sys, time
folder, mode = sys.argv[1:]
def stop(signum, frame):
    with open(os.path.join(folder, 'stopped'), 'a') as f:
        f.write('discovery_server\n')
    sys.exit(0)
signal.signal(signal.SIGINT, stop)
if mode == 'exit':
    print('cannot bind', flush=True)
    sys.exit(1)
if mode == 'ready':
    time.sleep(0.3)  # the next process must not start before this line
    open(os.path.join(folder, 'server.up'), 'w').close()
    print('### Server is running ###', flush=True)
while True:
    time.sleep(1)
"""

#: A dummy that records whether the server was up when it started.
CHECK = r"""
import os, signal, sys, time
folder = sys.argv[1]
up = os.path.exists(os.path.join(folder, 'server.up'))
open(os.path.join(folder, 'first.saw' if up else 'first.missed'), 'w').close()
signal.signal(signal.SIGINT, lambda signum, frame: sys.exit(0))
while True:
    time.sleep(1)
"""


def server_stack(tmp_path: Path, mode: str) -> list[ProcessSpec]:
    server = ProcessSpec(
        'discovery_server',
        DISCOVERY_ROLE,
        (sys.executable, '-c', SERVER, str(tmp_path), mode),
        log=tmp_path / 'discovery_server.log',
        ready='Server is running',
    )
    check = ProcessSpec(
        'check', 'check', (sys.executable, '-c', CHECK, str(tmp_path)), log=tmp_path / 'check.log'
    )
    return [server, check, *dummies(tmp_path)]


def run_stack(specs: list[ProcessSpec]) -> tuple[RunResult, str, Supervisor]:
    terminal = io.BytesIO()
    sup = Supervisor(specs, policy=FAST, terminal=terminal)
    result = sup.run()
    for child in sup.children.values():
        assert not group_alive(child.proc.pid), f'{child.spec.name} survived'
    return result, terminal.getvalue().decode(), sup


def test_the_next_process_starts_only_once_the_server_is_up_and_the_server_stops_last(tmp_path):
    result, out, _ = run_stack(server_stack(tmp_path, 'ready'))
    assert result.code == EXIT_OK, out
    assert (tmp_path / 'first.saw').exists()
    order = stopped(tmp_path)
    assert order[-2:] == ['recorder', 'discovery_server'], order


@pytest.mark.parametrize(
    ('mode', 'timeout', 'why'),
    [('exit', 20.0, 'exit 1 (failed)'), ('silent', 2.0, 'not ready in time')],
)
def test_a_server_that_never_gets_ready_fails_the_start_and_nothing_else_starts(
    monkeypatch, tmp_path, mode, timeout, why
):
    monkeypatch.setattr(supervisor, 'READY_TIMEOUT', timeout)
    result, out, sup = run_stack(server_stack(tmp_path, mode))
    assert result.code == EXIT_FAILED and result.failed == ('discovery_server',)
    assert f'discovery_server did not start ({why}); last lines of its log:' in out, out
    assert 'failed while stopping' not in out
    assert list(sup.children) == ['discovery_server']
    if mode == 'exit':
        assert 'cannot bind' in out


def test_a_server_stopping_cleanly_is_no_failure(tmp_path):
    result, out, _ = run_stack(server_stack(tmp_path, 'ready'))
    assert result.exits['discovery_server'].code == 0
    assert not result.exits['discovery_server'].failed, out


# --- the group process's own arguments -----------------------------------------------------------


@pytest.mark.parametrize(
    ('args', 'expected'),
    [(['3'], ((3,), '/')), (['1', '2', '5', '--stack', '/fleet'], ((1, 2, 5), '/fleet'))],
)
def test_a_group_takes_robot_ids_and_a_stack_namespace(args, expected):
    from formation_ctrl.ros.controller_group import parse_group_args

    assert parse_group_args(args) == expected


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        ([], 'the following arguments are required: ROBOT'),
        (['0'], 'robot ids must be >= 1 (got 0)'),
        (['1', '2', '1'], 'robot ids must be distinct (got 1 2 1)'),
        (['1', '--stack', 'fleet'], "--stack 'fleet': must be an absolute namespace"),
    ],
)
def test_a_group_refuses_bad_robot_ids_with_exit_2(capsys, args, message):
    from formation_ctrl.ros.controller_group import parse_group_args

    with pytest.raises(SystemExit) as stop:
        parse_group_args(args)
    assert stop.value.code == 2
    assert message in capsys.readouterr().err
