"""The simulator node's parameters on a real rclpy node in this process (nothing is spun).

The names and defaults are those the simulator always had; every parameter is read-only
except ``progress_period``, which re-creates the progress timer when it changes.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from formation_ctrl.core.errors import ParameterError
from formation_ctrl.ros.wire import WireError
from formation_msgs.msg import StepCommand
from unicycle_sim.sim_node import PARAMETERS, SimParams, UnicycleSimNode, command_fields

CONFIG = Path(__file__).resolve().parents[2] / 'config'
SCENARIO = str(CONFIG / 'paper_tracking_connected.yaml')
_domains = itertools.count()

#: The simulator's parameters before the table existed, with their defaults.
HISTORIC = {
    'scenario': '',
    'lockstep': False,
    'rate': 0.0,
    'real_time_factor': 1.0,
    'duration': 0.0,
    'cmd_timeout': 0.5,
    'deadline': 0.5,
    'twist_commands': False,
    'contact_distance': 0.1,
    'wait_for_stack': True,
    'wait_for_nodes': [''],
    'startup_timeout': 120.0,
    'step_timeout': 10.0,
    'clock_period': 0.05,
    'progress_period': 2.0,
}


@pytest.fixture
def context() -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=225 + next(_domains) % 4)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def make(context: Context, **overrides: object) -> UnicycleSimNode:
    values = {'scenario': SCENARIO, **overrides}
    return UnicycleSimNode(
        context=context, parameter_overrides=[Parameter(n, value=v) for n, v in values.items()]
    )


def test_the_table_keeps_every_historic_parameter_and_default_and_adds_the_new_ones() -> None:
    table = {p.name: p.default for p in PARAMETERS}
    assert {n: table[n] for n in HISTORIC} == HISTORIC
    assert set(table) - set(HISTORIC) == {'summary', 'scenario_digest', 'run_id', 'tf_rate'}
    assert table['summary'] == '' and table['scenario_digest'] == ''
    assert table['run_id'] == 0 and table['tf_rate'] == 20.0
    assert [f.name for f in dataclasses.fields(SimParams)] == [p.name for p in PARAMETERS]
    assert [p.name for p in PARAMETERS if not p.read_only] == ['progress_period']


def test_the_node_reads_its_parameters_once_into_the_frozen_dataclass(context: Context) -> None:
    node = make(context, lockstep=True, real_time_factor=0, wait_for_nodes=['/recorder'])
    try:
        assert node.params.lockstep and node.params.real_time_factor == 0.0
        assert node.params.wait_for_nodes == ('/recorder',)
        assert node.gate.wait_nodes[0] == '/recorder' and node.gate.needs_recorder
        assert node.sim.timing.step_ns == 5_000_000
        with pytest.raises(dataclasses.FrozenInstanceError):
            node.params.rate = 5.0  # type: ignore[misc]
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    ('overrides', 'match'),
    [
        ({'scenario': ''}, 'parameter scenario.*is empty'),
        ({'deadline': 1.0}, 'parameter deadline.*below 1'),
        ({'real_time_factor': 0.0}, 'parameter real_time_factor: invalid value 0.0'),
        ({'rate': -1.0}, 'rate'),
        ({'contact_distance': -0.1}, 'contact_distance'),
        ({'summary': '/nonexistent-dir/summary.json'}, 'parameter summary.*no existing directory'),
        ({'rats': 2.0}, 'unknown parameter.*rats'),
    ],
)
def test_a_bad_parameter_is_a_parameter_error_naming_it(
    context: Context, overrides: dict[str, object], match: str
) -> None:
    with pytest.raises(ParameterError, match=match):
        make(context, **overrides)


def test_a_read_only_parameter_refuses_a_change_while_running(context: Context) -> None:
    node = make(context)
    try:
        result = node.set_parameters([Parameter('cmd_timeout', value=2.0)])[0]
        assert not result.successful and 'read-only' in result.reason
        assert node.params.cmd_timeout == 0.5
    finally:
        node.destroy_node()


def test_progress_period_can_be_changed_while_running_and_moves_the_timer(
    context: Context,
) -> None:
    node = make(context)
    try:
        assert node.progress_timer is not None
        assert node.progress_timer.timer_period_ns == 2_000_000_000
        assert node.set_parameters([Parameter('progress_period', value=0.5)])[0].successful
        assert node.params.progress_period == 0.5
        assert node.progress_timer.timer_period_ns == 500_000_000
        refused = node.set_parameters([Parameter('progress_period', value=-1.0)])[0]
        assert not refused.successful and node.params.progress_period == 0.5
        assert node.set_parameters([Parameter('progress_period', value=0.0)])[0].successful
        assert node.progress_timer is None
        assert node.set_parameters([Parameter('progress_period', value=3.0)])[0].successful
        assert node.progress_timer.timer_period_ns == 3_000_000_000
        assert len([t for t in node.timers if t.timer_period_ns == 3_000_000_000]) == 1
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    'data', [b'', b'\x00\x01\x00\x00', b'\xff' * 7, b'\x00\x01\x00\x00' + b'\xff' * 100]
)
def test_bytes_that_are_no_step_command_are_a_wire_error_never_an_rmw_error(data: bytes) -> None:
    with pytest.raises(WireError, match=f'{len(data)} bytes are not a StepCommand'):
        command_fields(data)


def test_a_step_command_gives_its_fields_with_the_run_id() -> None:
    msg = StepCommand(robot_id=2, run_id=77, step=9, v=0.5, omega=-1.25, sent_ns=4)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 5
    assert command_fields(serialize_message(msg)) == (3_000_000_005, 2, 77, 9, 0.5, -1.25, 0, 4)
