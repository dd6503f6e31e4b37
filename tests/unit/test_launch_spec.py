"""The stack description: order, wait lists, exact arguments, and every option check."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import pytest

from formation_ctrl.core.errors import ParameterError, ScenarioError
from formation_ctrl.core.scenario import read_scenario_text, scenario_digest
from formation_ctrl.launch.spec import ROLES, NodeParam, StackSpec, processes, ros_value

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / 'config' / 'paper_tracking_connected.yaml'
INSTALL = Path('/ws/install')
S = f'scenario:={SCENARIO}'
#: The launcher validated the scenario once: every node gets the digest of its text.
D = f'scenario_digest:={scenario_digest(read_scenario_text(SCENARIO))}'

#: Where each role's parameters are declared.
NODE_SOURCES = {
    'sim': ROOT / 'src/unicycle_sim/unicycle_sim/sim_node.py',
    'virtual_center': ROOT / 'src/formation_ctrl/formation_ctrl/ros/virtual_center_node.py',
    'controller': ROOT / 'src/formation_ctrl/formation_ctrl/ros/controller_node.py',
    'recorder': ROOT / 'src/formation_ctrl/formation_ctrl/recording/recorder_node.py',
}


def spec(tmp_path: Path, **options) -> StackSpec:
    options.setdefault('record', False)
    options.setdefault('logs', tmp_path / 'logs')
    return StackSpec.create(SCENARIO, **options)


def argv(stack: StackSpec) -> dict[str, tuple[str, ...]]:
    return {p.name: p.argv for p in processes(stack, INSTALL)}


def test_the_recorder_starts_first_and_the_simulator_last(tmp_path):
    recorded = spec(tmp_path, record=True, bag=tmp_path / 'bag')
    names = [p.name for p in processes(recorded, INSTALL)]
    assert names == [
        'recorder',
        'virtual_center',
        'controller1',
        'controller2',
        'controller3',
        'sim',
    ]
    assert [p.name for p in processes(spec(tmp_path), INSTALL)] == names[1:]


def test_every_process_gets_exactly_the_arguments_of_its_node(tmp_path):
    bag = tmp_path / 'bag'
    got = argv(spec(tmp_path, record=True, bag=bag, lockstep=True, duration=5, v_max=2))
    lib = '/ws/install/formation_ctrl/lib/formation_ctrl'
    assert got['recorder'] == (
        f'{lib}/recorder', '--ros-args', '-p', S, '-p', D, '-p', f'output:={bag}',
        '-p', 'use_sim_time:=true',
    )  # fmt: skip
    assert got['virtual_center'] == (
        f'{lib}/virtual_center', '--ros-args', '-p', S, '-p', D, '-p', 'use_sim_time:=true',
    )  # fmt: skip
    assert got['controller2'] == (
        f'{lib}/controller', '--ros-args', '-r', '__ns:=/robot2', '-p', S, '-p', D,
        '-p', 'robot_id:=2', '-p', 'use_sim_time:=true', '-p', 'lockstep:=true',
        '-p', 'v_max:=2.0',
    )  # fmt: skip
    waits = '[/virtual_center,/robot1/controller,/robot2/controller,/robot3/controller,/recorder]'
    assert got['sim'] == (
        '/ws/install/unicycle_sim/lib/unicycle_sim/unicycle_sim', '--ros-args', '-p', S, '-p', D,
        '-p', 'lockstep:=true', '-p', 'duration:=5.0', '-p', 'real_time_factor:=0.0',
        '-p', f'wait_for_nodes:={waits}',
    )  # fmt: skip


@pytest.mark.parametrize(
    ('options', 'expected'),
    [
        ({}, ['-p', 'lockstep:=false']),
        ({'rate': 2}, ['-p', 'lockstep:=false', '-p', 'real_time_factor:=2.0']),
        ({'lockstep': True}, ['-p', 'lockstep:=true', '-p', 'real_time_factor:=0.0']),
        ({'lockstep': True, 'rate': 1.0}, ['-p', 'lockstep:=true', '-p', 'real_time_factor:=1.0']),
    ],
)
def test_the_mode_and_pace_reach_the_simulator(tmp_path, options, expected):
    sim = argv(spec(tmp_path, **options))['sim']
    assert list(sim[6 : 6 + len(expected)]) == expected


def test_the_simulator_waits_for_every_node_of_the_run_and_the_extra_ones_in_one_argument(
    tmp_path,
):
    stack = spec(tmp_path, wait_for=['/probe'], params=['sim:wait_for_nodes:=[/a, /b]'])
    assert stack.sim_wait_list() == (
        '/virtual_center', '/robot1/controller', '/robot2/controller', '/robot3/controller',
        '/probe', '/a', '/b',
    )  # fmt: skip
    sim = argv(stack)['sim']
    waits = [a for a in sim if a.startswith('wait_for_nodes:=')]
    assert waits == [f'wait_for_nodes:=[{",".join(stack.sim_wait_list())}]']


@pytest.mark.parametrize(
    ('text', 'process', 'argument'),
    [
        ('recorder:name:=a b', 'recorder', 'name:=a b'),
        ('recorder:exclude:=[/rosout, /clock]', 'recorder', 'exclude:=[/rosout, /clock]'),
        ('controller:link_seed:=11', 'controller3', 'link_seed:=11'),
        ('sim:step_timeout:=2.0', 'sim', 'step_timeout:=2.0'),
        ('virtual_center:lead_time:=0.2', 'virtual_center', 'lead_time:=0.2'),
    ],
)  # fmt: skip
def test_an_extra_parameter_reaches_its_node_intact_as_one_argument(
    tmp_path, text, process, argument
):
    got = argv(spec(tmp_path, record=True, bag=tmp_path / 'bag', params=[text]))
    args = got[process]
    assert args[-2:] == ('-p', argument)
    others = [name for name, a in got.items() if argument in a]
    assert others == [name for name in got if name.startswith(process.rstrip('0123456789'))]


@pytest.mark.parametrize(
    ('text', 'field', 'value', 'argument'),
    [
        ('sim:duration:=5', 'duration', 5, 'duration:=5.0'),
        ('sim:real_time_factor:=2', 'rate', 2, 'real_time_factor:=2.0'),
        ('controller:v_max:=1.5', 'v_max', 1.5, 'v_max:=1.5'),
        ('controller:link_delay_steps:=2', 'link_delay', 2, 'link_delay_steps:=2'),
        ('controller:link_loss:=0.3', 'link_loss', 0.3, 'link_loss:=0.3'),
    ],
)
def test_a_parameter_an_option_sets_is_taken_as_that_option(
    tmp_path, text, field, value, argument
):
    stack = spec(tmp_path, params=[text])
    assert getattr(stack, field) == value and stack.params == ()
    assert sum(argument in a for a in argv(stack).values()) >= 1


def test_the_executor_is_set_for_every_process_and_only_logs_of_the_simulator_reach_the_terminal(
    tmp_path,
):
    procs = processes(spec(tmp_path, record=True, bag=tmp_path / 'b', executor='events'), INSTALL)
    assert all(p.env == (('FORMATION_EXECUTOR', 'events'),) for p in procs)
    assert all(p.log == tmp_path / 'logs' / f'{p.name}.log' for p in procs)
    assert [p.name for p in procs if p.terminal] == ['sim']
    assert all(p.env == () for p in processes(spec(tmp_path), INSTALL))


def test_the_summary_path_reaches_the_simulator(tmp_path):
    sim = argv(spec(tmp_path, summary=tmp_path / 's.json'))['sim']
    assert sim[-2:] == ('-p', f'summary:={tmp_path / "s.json"}')


@pytest.mark.parametrize(
    ('value', 'text'),
    [
        (True, 'true'), (False, 'false'), (3, '3'), (5.0, '5.0'), (0.25, '0.25'),
        (1e-05, '1.0e-05'), (1e20, '1.0e+20'), ('a b', 'a b'), (('/a', '/b'), '[/a,/b]'),
    ],
)  # fmt: skip
def test_values_are_written_as_ros_parses_them_back(value, text):
    assert ros_value(value) == text


@pytest.mark.parametrize(
    ('options', 'message'),
    [
        ({'duration': 1e400}, r'--duration inf: must be a finite number > 0'),
        ({'duration': math.nan}, r'--duration nan: must be a finite number > 0'),
        ({'duration': 0.0}, r'--duration 0.0: must be a finite number > 0'),
        ({'duration': -1.0}, r'--duration -1.0: must be a finite number > 0'),
        ({'duration': 60.5}, r"--duration 60.5: longer than the scenario 'paper_tracking_"
                             r"connected' \(60 s\), over which its trajectories are validated"),
        ({'rate': -1.0}, r'--rate -1.0: must be a finite number >= 0'),
        ({'rate': math.inf}, r'--rate inf: must be a finite number >= 0'),
        ({'rate': 0.0}, r'--rate 0.0: must be > 0 in real time'),
        ({'v_max': -0.1}, r'--v-max -0.1: must be a finite number >= 0'),
        ({'omega_max': math.nan}, r'--omega-max nan: must be a finite number >= 0'),
        ({'link_delay': -1}, r'--link-delay -1: must be a whole number of steps'),
        ({'link_delay': 1.5}, r'--link-delay 1.5: must be a whole number of steps'),
        ({'link_loss': 1.0}, r'--link-loss 1.0: must be in \[0, 1\)'),
        ({'link_loss': -0.01}, r'--link-loss -0.01: must be in \[0, 1\)'),
        ({'link_loss': math.nan}, r'--link-loss nan: must be in \[0, 1\)'),
        ({'executor': 'fast'}, r"--executor 'fast': unknown executor \(choose single, events"),
        ({'bag': '/tmp/x'}, r"--bag '/tmp/x': given with --no-record"),
        ({'params': ['simulator:rate:=1']}, r"--param 'simulator:rate:=1': unknown node "
                                            r"'simulator' \(choose sim, virtual_center, contr"),
        ({'params': ['controller:name:=a b']}, r"--param 'controller:name:=a b': unknown "
                                               r"parameter 'name' of the controllers"),
        ({'params': ['virtual_center:lockstep:=true']}, r"'lockstep' of the virtual centre"),
        ({'params': ['sim:lockstep:=true']}, r'lockstep is not settable: every node of a run '
                                             r'is in the same mode: use --lockstep'),
        ({'params': ['controller:robot_id:=2']}, r'robot_id is not settable'),
        ({'params': ['recorder:scenario:=x.yaml']}, r'scenario is not settable'),
        ({'params': ['sim:use_sim_time:=true']}, r'use_sim_time is not settable'),
        ({'params': ['sim']}, r"--param 'sim': expected NODE:NAME:=VALUE"),
        ({'params': ['sim:rate=2']}, r"--param 'sim:rate=2': expected NODE:NAME:=VALUE"),
        ({'params': ['sim::=2']}, r'expected NODE:NAME:=VALUE'),
        ({'params': ['sim:duration:=100']}, r"--param 'sim:duration:=100': longer than the"),
        ({'params': ['sim:duration:=abc']}, r"--param 'sim:duration:=abc': not a number"),
        ({'params': ['controller:link_loss:=1.5']}, r"controller:link_loss:=1.5': must be in "),
        ({'params': ['controller:link_delay_steps:=true']}, r'must be a whole number of steps'),
        ({'duration': 5.0, 'params': ['sim:duration:=4.0']},
         r"--param 'sim:duration:=4.0': duration is already set by --duration"),
        ({'params': ['sim:wait_for_nodes:=/a']}, r'give a list of node names, e.g. \[/a, /b\]'),
        ({'params': ['sim:wait_for_nodes:=[a]']}, r"node name 'a' must be a full name"),
        ({'params': ['sim:wait_for_nodes:=[/a']}, r'not a list of node names'),
    ],
)  # fmt: skip
def test_a_bad_option_is_refused_naming_it_and_its_value(tmp_path, options, message):
    with pytest.raises(ParameterError, match=message):
        spec(tmp_path, **options)


def test_rate_zero_is_as_fast_as_possible_in_lockstep(tmp_path):
    assert spec(tmp_path, lockstep=True, rate=0.0).rate == 0.0


def test_a_bag_directory_that_exists_is_refused(tmp_path):
    (tmp_path / 'bag').mkdir()
    with pytest.raises(ParameterError, match=r"--bag '.*/bag': the bag directory already exists"):
        spec(tmp_path, record=True, bag=tmp_path / 'bag')
    with pytest.raises(ParameterError, match=r"--param 'recorder:output:=.*': the bag directory"):
        spec(tmp_path, record=True, params=[f'recorder:output:={tmp_path / "bag"}'])


def test_the_default_bag_is_named_after_the_scenario_and_the_time():
    stack = StackSpec.create(SCENARIO, now=0.0)
    assert stack.bag is not None and stack.bag.parent == ROOT / 'bags'
    assert stack.bag.name.startswith('paper_tracking_connected-19')


@pytest.mark.parametrize(
    'given', ['paper_tracking_connected', 'paper_tracking_connected.yaml', str(SCENARIO)]
)
def test_a_scenario_is_a_path_or_a_name_under_config(tmp_path, given):
    assert StackSpec.create(given, record=False).scenario_path == SCENARIO


def test_a_missing_scenario_is_refused():
    with pytest.raises(ParameterError, match=r"scenario 'no_such_case': no such file"):
        StackSpec.create('no_such_case', record=False)


def test_an_invalid_scenario_is_refused_naming_the_key(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(SCENARIO.read_text().replace('c_theta: 0.5', 'c_theta: -0.5', 1))
    with pytest.raises(ScenarioError, match=r'robots\[0\]\.gains\.c_theta'):
        StackSpec.create(bad, record=False)


def test_a_node_parameter_is_parsed_with_or_without_its_node():
    assert NodeParam.parse('sim:wait_for_nodes:=[/a, /b]') == NodeParam(
        'sim', 'wait_for_nodes', '[/a, /b]'
    )
    assert NodeParam.parse('name:=x:=y', role='recorder') == NodeParam('recorder', 'name', 'x:=y')


def declared_parameters(path: Path) -> set[str]:
    """Names in ``Param('name', ...)`` and ``declare_parameter('name', ...)`` calls of a file."""
    tree = ast.parse(path.read_text())
    aliases = {
        target.id
        for node in ast.walk(tree)
        if isinstance(node, ast.Assign)
        and isinstance(node.value, ast.Attribute)
        and node.value.attr == 'declare_parameter'
        for target in node.targets
        if isinstance(target, ast.Name)
    }
    names = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call) or not node.args:
            continue
        func = node.func
        called = func.id if isinstance(func, ast.Name) else getattr(func, 'attr', '')
        first = node.args[0]
        if called in {'Param', 'declare_parameter'} | aliases and isinstance(first, ast.Constant):
            names.add(str(first.value))
    return names


@pytest.mark.parametrize('role', sorted(NODE_SOURCES))
def test_the_launcher_knows_exactly_the_parameters_each_node_declares(role):
    assert set(ROLES[role].parameters) == declared_parameters(NODE_SOURCES[role])


def run_id_arguments(stack: StackSpec) -> dict[str, list[str]]:
    """``run_id:=N`` arguments of each process."""
    return {
        name: [a for a in args if a.startswith('run_id:=')] for name, args in argv(stack).items()
    }


def test_the_run_id_reaches_every_node_that_declares_it_and_no_other(tmp_path):
    got = run_id_arguments(spec(tmp_path, record=True, bag=tmp_path / 'bag', run_id=4294967295))
    declaring = {r for r, role in ROLES.items() if 'run_id' in role.parameters}
    assert 'virtual_center' in declaring
    stack = spec(tmp_path, record=True, bag=tmp_path / 'b2', run_id=7, robots_per_process=2)
    for process in processes(stack, INSTALL):
        expected = ['run_id:=7'] if process.role in declaring else []
        assert [a for a in process.argv if a.startswith('run_id:=')] == expected, process.name
    assert got['virtual_center'] == ['run_id:=4294967295']


def test_without_a_run_id_no_node_gets_one(tmp_path):
    got = run_id_arguments(spec(tmp_path, record=True, bag=tmp_path / 'bag'))
    assert all(found == [] for found in got.values())
    assert spec(tmp_path).run_id == 0


@pytest.mark.parametrize('value', [0, -1, 2**32, True, 1.0])
def test_a_run_id_outside_unsigned_32_bit_is_refused_naming_it(tmp_path, value):
    with pytest.raises(ParameterError, match=rf'--run-id {value}: must be a whole number in '):
        spec(tmp_path, run_id=value)


def test_the_run_id_is_set_only_by_the_launcher(tmp_path):
    with pytest.raises(ParameterError, match='run_id is not settable: .*use --run-id N'):
        spec(tmp_path, params=['virtual_center:run_id:=5'])


def test_a_new_run_id_is_never_zero_and_fits_32_bits():
    from formation_ctrl.launch.spec import MAX_RUN_ID, new_run_id

    ids = {new_run_id() for _ in range(200)}
    assert all(1 <= i <= MAX_RUN_ID for i in ids) and len(ids) > 190
