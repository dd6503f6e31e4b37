"""Standard ROS remapping (``--ros-args -r``) on the stack's nodes: topics move as users expect.

The stack is started from the launcher's own process list (formation_ctrl.launch.spec) with
remapping rules added to the nodes' arguments, the way a user adds them to the per-node scripts
or a launch file: a namespace for the whole stack (``-r __ns:=/fleet_a`` for the simulator and
the virtual centre, ``-r __ns:=/fleet_a/robot{i}`` for the controllers), and one topic renamed
(``odom`` -> ``pose``). Before the run starts (the simulator also waits for a node the test
creates only then) the graph must show every node's topics where the rules put them; the run
in lockstep must then be the sampled-data reference exactly, so the moved topics are the ones
the nodes really use.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.launch.spec import ProcessSpec, StackSpec, processes
from formation_ctrl.ros import interfaces as ifc

from .conftest import CONFIG, Probe, Stack
from .stack_helpers import StackRecorder, run_to_end

SCENARIO = CONFIG / 'paper_tracking_connected.yaml'
IDS = (1, 2, 3)
DURATION = 1.0
TOLERANCE = 1e-9
#: The node the simulator also waits for: the test creates it once it has seen the graph.
GATE = 'test_gate'
#: Absolute names by design (ROS conventions, tf2, rclpy): a namespace does not move them.
ABSOLUTE = {
    '/rosout',
    '/parameter_events',
    *(t.name for t in (*ifc.STACK_TOPICS, *ifc.VIEWER_TOPICS) if t.name.startswith('/')),
}

Rules = Callable[[ProcessSpec], Sequence[str]]


def with_rules(spec: StackSpec, rules: Rules) -> tuple[ProcessSpec, ...]:
    """The launcher's processes of ``spec``, each with the ROS arguments ``rules(process)``
    (``-r FROM:=TO`` and ``-p NAME:=VALUE`` pairs) first after ``--ros-args``; a rule or a
    parameter the launcher gave for the same FROM or NAME is dropped (a controller's
    ``__ns``, the simulator's ``wait_for_nodes``)."""
    out = []
    for process in processes(spec):
        extra = list(rules(process))
        keys = {a.split(':=')[0] for a in extra[1::2]}
        argv = list(process.argv)
        at = argv.index('--ros-args') + 1
        head, tail = argv[:at], argv[at:]
        kept: list[str] = []
        for flag, value in zip(tail[::2], tail[1::2], strict=True):
            if not (flag in ('-r', '-p') and value.split(':=')[0] in keys):
                kept += [flag, value]
        out.append(dataclasses.replace(process, argv=(*head, *extra, *kept)))
    return tuple(out)


def robot_of(process: ProcessSpec) -> int:
    return int(process.name.removeprefix('controller'))


class Graph:
    """What the probe sees of one node: its publishers, subscriptions and services."""

    def __init__(self, probe: Probe, fqn: str) -> None:
        self.probe = probe
        ns, _, self.name = fqn.rpartition('/')
        self.ns = ns or '/'

    def _names(self, query: Callable[[str, str], list]) -> set[str]:
        if (self.name, self.ns) not in self.probe.node.get_node_names_and_namespaces():
            return set()
        return {name for name, _types in query(self.name, self.ns)}

    def publishers(self) -> set[str]:
        return self._names(self.probe.node.get_publisher_names_and_types_by_node)

    def subscriptions(self) -> set[str]:
        return self._names(self.probe.node.get_subscriber_names_and_types_by_node)

    def services(self) -> set[str]:
        return self._names(self.probe.node.get_service_names_and_types_by_node)


def expected_graph(ns: str, odom: Mapping[int, str]) -> dict[str, dict[str, set[str]]]:
    """Node -> {'pub', 'sub', 'srv'} -> topics each must have (at least), in stack namespace
    ``ns``, with robot i's odometry on ``odom[i]``."""
    scenario = load_scenario(SCENARIO)
    root = ns.rstrip('/')
    out: dict[str, dict[str, set[str]]] = {
        f'{root}/{ifc.SIM_NODE}': {
            'pub': {f'{root}/perturbations', *odom.values()},
            'sub': {f'{root}/robot{i}/step_cmd' for i in IDS},
            'srv': {f'{root}/perturb'},
        },
        f'{root}/{ifc.VIRTUAL_CENTER_NODE}': {
            'pub': {f'{root}/virtual_center'},
            'sub': set(),
            'srv': set(),
        },
    }
    for i in IDS:
        neighbours = {c.neighbour for c in scenario.couplings(i)}
        out[f'{root}/robot{i}/controller'] = {
            'pub': {f'{root}/robot{i}/{t}' for t in ('tracking_error', 'step_cmd', 'status')},
            'sub': {odom[i], f'{root}/virtual_center'}
            | {f'{root}/robot{j}/tracking_error' for j in neighbours},
            'srv': set(),
        }
    return out


def graph_check(
    probe: Probe, ns: str, odom: Mapping[int, str], absent: Sequence[str]
) -> Callable[[], list[str]]:
    """A function listing what the graph does not show yet, what a node has at a name outside
    ``ns`` (but for the absolute names), and who uses a name of ``absent``."""
    expected = expected_graph(ns, odom)
    root = ns.rstrip('/') + '/'

    def problems() -> list[str]:
        out = []
        for fqn, kinds in expected.items():
            graph = Graph(probe, fqn)
            seen = {'pub': graph.publishers(), 'sub': graph.subscriptions()}
            seen['srv'] = graph.services()
            for kind, names in kinds.items():
                out += [f'{fqn}: no {kind} {n}' for n in sorted(names - seen[kind])]
            for kind in ('pub', 'sub'):
                stray = {n for n in seen[kind] - ABSOLUTE if not n.startswith(root)}
                out += [f'{fqn}: {kind} {n} outside {ns}' for n in sorted(stray)]
        for name in absent:
            users = probe.node.count_publishers(name) + probe.node.count_subscribers(name)
            out += [f'{name} has {users} publishers and subscriptions'] if users else []
        return out

    return problems


def run_remapped(
    stack: Stack,
    probe: Probe,
    rules: Rules,
    *,
    ns: str = '/',
    odom: Mapping[int, str],
    absent: Sequence[str],
    renamed: Mapping[str, str] | None = None,
) -> StackRecorder:
    """Start the stack with ``rules``; once the graph is as expected (robot i's odometry on
    ``odom[i]``, nobody on the names ``absent``), let it run; check it is the reference."""
    import rclpy

    scenario = load_scenario(SCENARIO)
    recorder = StackRecorder(probe, IDS, lockstep=True, stack_ns=ns, renamed=renamed)
    spec = StackSpec.create(
        SCENARIO,
        lockstep=True,
        duration=DURATION,
        logs=stack.tmp_path,
        wait_for=('/test_probe', f'/{GATE}'),
        record=False,
    )
    stack.launch(with_rules(spec, rules))
    problems = graph_check(probe, ns, odom, absent)
    try:
        probe.wait_for(lambda: not problems(), 60, 'the remapped graph')
    except AssertionError as err:
        raise AssertionError(f'{err}: {problems()}\n{stack.logs()}') from None
    gate = rclpy.create_node(GATE, context=probe.context)
    try:
        code = run_to_end(stack, probe, 150, recorder, round(DURATION * scenario.control_rate) + 1)
    finally:
        gate.destroy_node()
    assert code == 0, stack.logs()
    reference = simulate_sampled(scenario, t_end=DURATION)
    for col, i in enumerate(IDS):
        _, poses = recorder.poses(i)
        assert len(poses) == len(reference.t), f'robot {i}: {len(poses)} states'
        deviation = np.max(np.abs(poses - reference.poses[:, :, col]))
        assert deviation < TOLERANCE, f'robot {i}: largest pose deviation {deviation:.3g}'
    return recorder


def namespace_rules(ns: str, wait_for_stack: bool = False) -> Rules:
    """``-r __ns:=<ns>`` for the stack's nodes, ``<ns>/robot{i}`` for robot i's controller.

    The simulator's wait list (the launcher gives it the nodes' names in the root namespace)
    names the nodes in ``ns``; ``wait_for_stack`` false: without the simulator's own list of
    the stack's nodes (see the test below).
    """
    nodes = [f'{ns}/virtual_center', *(f'{ns}/robot{i}/controller' for i in IDS)]

    def rules(process: ProcessSpec) -> Sequence[str]:
        if process.role == 'controller':
            return ['-r', f'__ns:={ns}/robot{robot_of(process)}']
        if process.role == 'sim':
            wait = ','.join([*nodes, '/test_probe', f'/{GATE}'])
            return [
                '-r', f'__ns:={ns}',
                '-p', f'wait_for_nodes:=[{wait}]',
                '-p', f'wait_for_stack:={"true" if wait_for_stack else "false"}',
            ]  # fmt: skip
        return ['-r', f'__ns:={ns}']

    return rules


def test_a_stack_pushed_into_a_namespace_has_every_topic_and_service_under_it(stack, probe):
    ns = '/fleet_a'
    root_names = [
        *(ifc.stack_topic(t) for t in ifc.STACK_TOPICS if t not in (ifc.CLOCK,)),
        *(ifc.robot_topic(t, i) for t in ifc.ROBOT_TOPICS for i in IDS),
    ]
    odom = {i: f'{ns}/robot{i}/odom' for i in IDS}
    run_remapped(stack, probe, namespace_rules(ns), ns=ns, odom=odom, absent=root_names)


def test_a_simulator_in_a_namespace_waits_for_the_stack_nodes_of_its_namespace(stack, probe):
    ns = '/fleet_a'
    spec = StackSpec.create(SCENARIO, lockstep=True, record=False, logs=stack.tmp_path)
    sim = [
        p for p in with_rules(spec, namespace_rules(ns, wait_for_stack=True)) if p.role == 'sim'
    ]
    stack.launch(sim)
    line = probe.wait_for(
        lambda: next((x for x in stack.log('sim').splitlines() if 'waiting for' in x), ''),
        60,
        'the simulator to say what it waits for',
    )
    nodes = [f'{ns}/virtual_center', *(f'{ns}/robot{i}/controller' for i in IDS)]
    assert line.split('waiting for ', 1)[1].split(', ') == [*nodes, '/test_probe', f'/{GATE}']


def test_a_topic_renamed_on_both_ends_carries_the_data(stack, probe):
    """``-r odom:=pose`` on robot 1's controller (its relative ``odom`` becomes
    ``/robot1/pose``) and ``-r robot1/odom:=robot1/pose`` on the simulator, which publishes
    ``robot{i}/odom`` in the stack namespace (a rule matches the whole expanded name, so
    ``odom:=pose`` alone does not reach it)."""

    def rules(process: ProcessSpec) -> Sequence[str]:
        if process.role == 'controller' and robot_of(process) == 1:
            return ['-r', 'odom:=pose']
        if process.role == 'sim':
            return ['-r', 'robot1/odom:=robot1/pose']
        return []

    odom = {1: '/robot1/pose', 2: '/robot2/odom', 3: '/robot3/odom'}
    renamed = {'/robot1/odom': '/robot1/pose'}
    run_remapped(stack, probe, rules, odom=odom, absent=['/robot1/odom'], renamed=renamed)
