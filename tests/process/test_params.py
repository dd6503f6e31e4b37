"""Parameter tables (formation_ctrl.ros.params) on a real rclpy node in this process."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_ctrl.core.errors import ParameterError
from formation_ctrl.ros.params import Param, load_parameters, on_change, table_markdown

_names = itertools.count()


@dataclass(frozen=True)
class Example:
    scenario: str
    rate: float
    count: int
    enabled: bool
    names: tuple[str, ...]
    pace: float


TABLE = (
    Param('scenario', '', 'a file', check=lambda v: None if v else 'is empty'),
    Param('rate', 1.0, 'a rate [Hz]', low=0.0, high=1e6),
    Param('count', 3, 'a count', low=1, high=10),
    Param('enabled', False, 'a switch'),
    Param('names', [''], 'names'),
    Param('pace', 1.0, 'settable pace', low=0.0, high=100.0, read_only=False),
)


@pytest.fixture
def context() -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=230)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def node_with(context: Context, *overrides: tuple[str, object]) -> Node:
    return Node(
        f'params_test_{next(_names)}',
        context=context,
        parameter_overrides=[Parameter(n, value=v) for n, v in overrides],
    )


def test_a_table_loads_into_its_dataclass_with_overrides_applied(context: Context) -> None:
    node = node_with(context, ('scenario', 'a.yaml'), ('rate', 2), ('names', ['x', 'y']))
    params = load_parameters(node, TABLE, Example)
    assert params == Example('a.yaml', 2.0, 3, False, ('x', 'y'), 1.0)
    assert isinstance(params.rate, float)
    desc = node.describe_parameter('rate')
    assert desc.read_only and desc.floating_point_range[0].to_value == 1e6
    assert not node.describe_parameter('pace').read_only
    node.destroy_node()


@pytest.mark.parametrize(
    ('override', 'match'),
    [
        (('rate', -1.0), 'rate'),
        (('rate', math.nan), 'rate'),
        (('count', 11), 'count'),
        (('scenario', ''), 'scenario.*is empty'),
        (('enabled', 'yes'), 'enabled'),
    ],
)
def test_a_bad_value_is_refused_naming_the_parameter(
    context: Context, override: tuple[str, object], match: str
) -> None:
    base = [('scenario', 'a.yaml')] if override[0] != 'scenario' else []
    node = node_with(context, *base, override)
    with pytest.raises(ParameterError, match=match):
        load_parameters(node, TABLE, Example)
    node.destroy_node()


def test_an_override_of_an_unknown_parameter_is_refused(context: Context) -> None:
    node = node_with(context, ('scenario', 'a.yaml'), ('rats', 2.0))
    with pytest.raises(ParameterError, match='unknown parameter.*rats'):
        load_parameters(node, TABLE, Example)
    node.destroy_node()


def test_a_read_only_parameter_refuses_a_change_and_a_settable_one_applies_it(
    context: Context,
) -> None:
    node = node_with(context, ('scenario', 'a.yaml'))
    state = {'params': load_parameters(node, TABLE, Example)}
    on_change(node, TABLE, lambda: state['params'], lambda p: state.update(params=p))
    refused = node.set_parameters([Parameter('rate', value=5.0)])[0]
    assert not refused.successful and 'read-only' in refused.reason
    assert state['params'].rate == 1.0
    bad = node.set_parameters([Parameter('pace', value=500.0)])[0]
    assert not bad.successful and state['params'].pace == 1.0
    good = node.set_parameters([Parameter('pace', value=2.5)])[0]
    assert good.successful and state['params'].pace == 2.5
    node.destroy_node()


def test_the_markdown_table_lists_every_parameter_once() -> None:
    text = table_markdown(TABLE)
    for p in TABLE:
        assert text.count(f'`{p.name}`') == 1
