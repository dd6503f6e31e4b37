"""The controller node constructed in this process: its names, its parameters, its checks."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator

import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from formation_ctrl.core.errors import FormationError, ParameterError
from formation_ctrl.ros.controller_node import ControllerNode

from .conftest import CONFIG

SCENARIO = str(CONFIG / 'paper_tracking_connected.yaml')
_names = itertools.count()
#: Topics every node has, whatever it does.
FRAMEWORK_TOPICS = {'/rosout', '/parameter_events', '/clock'}


@pytest.fixture
def context(domain_id: int) -> Iterator[Context]:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def controller(context: Context, namespace: str, *overrides: tuple[str, object]) -> ControllerNode:
    params = {'scenario': SCENARIO, 'robot_id': 2, **dict(overrides)}
    return ControllerNode(
        context=context,
        namespace=namespace,
        parameter_overrides=[Parameter(n, value=v) for n, v in params.items()],
    )


@pytest.mark.parametrize(('stack_ns', 'prefix'), [('', ''), ('/fleet', '/fleet')])
def test_own_topics_are_in_the_robot_namespace_and_the_others_in_the_stack_namespace(
    context, stack_ns, prefix
):
    node = controller(context, f'{stack_ns}/robot2')
    subscriptions = {s.topic_name for s in node.subscriptions} - FRAMEWORK_TOPICS
    publishers = {p.topic_name for p in node.publishers} - FRAMEWORK_TOPICS
    assert node.get_fully_qualified_name() == f'{prefix}/robot2/controller'
    assert subscriptions == {
        f'{prefix}/robot2/odom',
        f'{prefix}/virtual_center',
        f'{prefix}/robot1/tracking_error',
        f'{prefix}/robot3/tracking_error',
    }
    assert publishers == {
        f'{prefix}/robot2/{name}' for name in ('tracking_error', 'step_cmd', 'status', 'cmd_vel')
    }
    node.destroy_node()


def test_in_lockstep_no_twist_is_published(context):
    node = controller(context, '/robot2', ('lockstep', True))
    assert '/robot2/cmd_vel' not in {p.topic_name for p in node.publishers}
    node.destroy_node()


@pytest.mark.parametrize('namespace', ['/', '/robot3', '/robot2/extra'])
def test_a_controller_outside_its_robot_namespace_is_refused_naming_the_fix(context, namespace):
    with pytest.raises(FormationError, match=r'robot 2 runs in namespace .*__ns:=/robot2'):
        controller(context, namespace)


@pytest.mark.parametrize(
    ('override', 'match'),
    [
        (('scenario', ''), 'scenario.*is empty'),
        (('robot_id', 0), 'robot_id'),
        (('stale_after', 0.0), 'stale_after.*must be > 0'),
        (('stale_after', math.inf), 'stale_after.*not a finite number'),
        (('v_max', -1.0), 'v_max.*out of range'),
        (('omega_max', -0.5), 'omega_max.*out of range'),
        (('link_loss', 1.0), 'link_loss.*must be < 1'),
        (('link_delay_steps', 50), 'link_delay_steps'),
        (('link_delay_steps', -1), 'link_delay_steps'),
        (('status_period', math.nan), 'status_period.*not a finite number'),
        (('stale_afterr', 1.0), 'unknown parameter.*stale_afterr'),
    ],
)
def test_a_bad_parameter_is_refused_naming_it(context, override, match):
    with pytest.raises(ParameterError, match=match):
        controller(context, '/robot2', override)


def test_stale_after_can_be_changed_while_running_and_other_parameters_cannot(context):
    node = controller(context, '/robot2')
    assert node.neighbours.policy.stale_after == 0.25
    changed = node.set_parameters([Parameter('stale_after', value=0.5)])[0]
    assert changed.successful, changed.reason
    assert node.neighbours.policy.stale_after == 0.5 and node.params.stale_after == 0.5
    bad = node.set_parameters([Parameter('stale_after', value=-1.0)])[0]
    assert not bad.successful and 'stale_after' in bad.reason
    assert node.neighbours.policy.stale_after == 0.5
    fixed = node.set_parameters([Parameter('v_max', value=2.0)])[0]
    assert not fixed.successful and 'read-only' in fixed.reason
    assert node.params.v_max == 0.0
    node.destroy_node()


def test_a_status_period_is_turned_into_whole_steps(context):
    every = {}
    for period in (-1.0, 0.0, 0.05, 0.0012):
        node = controller(context, '/robot2', ('status_period', period))
        every[period] = node.status_every
        node.destroy_node()
    assert every == {-1.0: 0, 0.0: 1, 0.05: 10, 0.0012: 1}
