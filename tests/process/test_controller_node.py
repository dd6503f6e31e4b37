"""The controller node constructed in this process: its names, its parameters, its checks, what
it publishes for its inputs."""

from __future__ import annotations

import itertools
import math
import struct
import time
from collections.abc import Iterator

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from formation_ctrl.core.controller_core import Command, ErrorSample
from formation_ctrl.core.errors import FormationError, ParameterError
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.core.trajectory import DesiredState
from formation_ctrl.ros.controller_node import TWIST_CHECK_STEPS, ControllerNode, tracking_error_of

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
        f'{prefix}/formation_changes',
        f'{prefix}/robot1/tracking_error',
        f'{prefix}/robot3/tracking_error',
    }
    assert publishers == {
        f'{prefix}/robot2/{name}' for name in ('tracking_error', 'step_cmd', 'status', 'cmd_vel')
    } | {'/diagnostics'}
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
        (('run_id', -1), 'run_id.*out of range'),
        (('run_id', 2**32), 'run_id.*out of range'),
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


class Capture:
    """Stands in for a publisher: keeps what is published; ``matched`` subscriptions."""

    def __init__(self, matched: int = 0) -> None:
        self.data: list[bytes] = []
        self.matched = matched

    def publish(self, data: bytes) -> None:
        self.data.append(data)

    def get_subscription_count(self) -> int:
        return self.matched


def feed_step_zero(node: ControllerNode) -> tuple[Capture, Capture, Capture]:
    """Robot 2's inputs of step 0 (reference, odometry, both neighbours' errors) as bytes, the
    way the other nodes send them; what it published."""
    from rclpy.serialization import serialize_message

    from formation_ctrl.core.scenario import load_scenario
    from formation_ctrl.ros import wire
    from formation_ctrl.ros.convert import reference_to_msg, tracking_error_msg

    scenario = load_scenario(SCENARIO)
    errors, commands, twists = Capture(), Capture(), Capture(matched=1)
    node.error_pub, node.step_cmd_pub = errors, commands  # type: ignore[assignment]
    if node.twist_pub is not None:
        node.twist_pub = twists  # type: ignore[assignment]
    reference = scenario.virtual_centre.reference(0.0)
    node.reference_callback(serialize_message(reference_to_msg(reference, 0, 0)))
    x, y, theta = scenario.robot(2).initial_pose
    node.odom_callback(
        wire.OdometryWriter('world', 'robot2/base_link').encode(0, x, y, theta, 0, 0)
    )
    for j in (1, 3):
        error = tracking_error_msg(j, 0, 0, np.array((0.1 * j, -0.2)), 0.0)
        node.neighbour_callback(j, serialize_message(error))
    return errors, commands, twists


@pytest.mark.parametrize('lockstep', [True, False])
def test_a_command_carries_steady_clock_stamps_in_real_time_only(context, lockstep):
    from rclpy.serialization import deserialize_message

    from formation_msgs.msg import StepCommand, TrackingError

    node = controller(context, '/robot2', ('lockstep', lockstep))
    before = time.monotonic_ns()
    errors, commands, twists = feed_step_zero(node)
    after = time.monotonic_ns()
    assert len(errors.data) == 1 and len(commands.data) == 1
    error = deserialize_message(errors.data[0], TrackingError)
    command = deserialize_message(commands.data[0], StepCommand)
    assert (error.robot_id, error.step, command.robot_id, command.step) == (2, 0, 2, 0)
    assert command.header.frame_id == 'robot2/base_link' and error.header.frame_id == 'world'
    if lockstep:
        assert (command.error_sent_ns, command.sent_ns) == (0, 0)
        assert twists.data == []
    else:
        assert before <= command.error_sent_ns <= command.sent_ns <= after
        assert len(twists.data) == 1
    node.destroy_node()


def test_the_twist_goes_out_only_while_someone_subscribes_to_cmd_vel(context):
    node = controller(context, '/robot2')
    twists = Capture(matched=0)
    node.twist_pub = twists
    node.step_cmd_pub = Capture()
    desired = DesiredState(np.zeros(2), np.zeros(2), np.zeros(2), 0.0, 0.0, 0.0)
    sample = ErrorSample(1, 0.005, np.zeros(3), desired, np.zeros(2), 0.0)
    command = Command(0.5, 0.1, 0.5, 0.1, np.zeros(2), 0.0, (), False)

    def commands(count: int) -> None:
        for _ in range(count):
            node.steps_computed += 1
            node._publish_command(sample, command)

    commands(TWIST_CHECK_STEPS)  # checked at the first command: nobody listens
    assert twists.data == []
    twists.matched = 1
    commands(TWIST_CHECK_STEPS)  # found at the next check, then sent with every command
    assert len(twists.data) == TWIST_CHECK_STEPS
    twists.matched = 0
    commands(2 * TWIST_CHECK_STEPS)
    assert len(twists.data) == TWIST_CHECK_STEPS
    node.destroy_node()


def test_inputs_that_are_not_little_endian_xcdr1_are_read_through_rclpy():
    """A big-endian TrackingError (a publisher on a big-endian host) is not what
    formation_ctrl.ros.wire reads; the node falls back to rclpy's deserialization."""
    data = b'\x00\x00\x00\x00' + struct.pack(
        '>iII6s2xII4xQddd', 3, 4, 6, b'world\x00', 2, 9, 7, 0.5, -0.25, 0.125
    )
    assert tracking_error_of(data) == (2, 9, 7, 3_000_000_004, 0.5, -0.25, 0.125)


@pytest.mark.parametrize(
    ('own', 'sent', 'used'), [(0, 5, True), (7, 0, True), (7, 7, True), (7, 5, False)]
)
def test_errors_and_commands_carry_the_run_id_and_a_reference_of_another_run_is_ignored(
    context, own, sent, used
):
    from rclpy.serialization import deserialize_message, serialize_message

    from formation_ctrl.ros.convert import reference_to_msg
    from formation_msgs.msg import StepCommand, TrackingError

    node = controller(context, '/robot2', ('lockstep', True), ('run_id', own))
    other = reference_to_msg(load_scenario(SCENARIO).virtual_centre.reference(0.0), 0, 0)
    other.run_id = sent
    node.reference_callback(serialize_message(other))
    assert (0 in node.refs) is used
    assert node.trust.stray == (0 if used else 1)
    node.refs.clear()
    errors, commands, _ = feed_step_zero(node)
    error = deserialize_message(errors.data[0], TrackingError)
    command = deserialize_message(commands.data[0], StepCommand)
    assert (error.run_id, command.run_id) == (own, own)
    node.destroy_node()


def test_a_step_whose_reference_requires_a_change_waits_for_it_and_uses_it(context):
    """ref(0).changes = 1: the odometry of step 0 waits until FormationChange 1 is applied
    (and change 2, heard first, waits for 1); the error then has change 1's offset."""
    from rclpy.serialization import deserialize_message, serialize_message

    from formation_ctrl.core.controller_core import ControllerConfig, RobotController
    from formation_ctrl.core.scenario import schedule_of
    from formation_ctrl.ros import wire
    from formation_ctrl.ros.convert import reference_to_msg
    from formation_msgs.msg import FormationChange, TrackingError

    path = str(CONFIG / 'formation_change.yaml')
    scenario = load_scenario(path)
    first = '{"offsets": {"2": {"x": "0.5", "y": "-0.2"}}, "step": 0}'
    second = '{"offsets": {"2": {"x": "0.4", "y": "-0.2"}}, "step": 5}'
    node = controller(context, '/robot2', ('scenario', path), ('lockstep', True))
    errors = Capture()
    node.error_pub, node.step_cmd_pub = errors, Capture()
    ref = reference_to_msg(scenario.virtual_centre.reference(0.0), 0, 0)
    ref.changes = 2
    node.reference_callback(serialize_message(ref))
    x, y, theta = scenario.robot(2).initial_pose
    node.odom_callback(
        wire.OdometryWriter('world', 'robot2/base_link').encode(0, x, y, theta, 0, 0)
    )
    node.formation_change_callback(FormationChange(index=2, step=5, entry=second))
    assert errors.data == [] and node.changes_applied == 0
    node.formation_change_callback(FormationChange(index=1, step=0, entry=first))
    assert node.changes_applied == 2 and len(errors.data) == 1
    schedule = schedule_of(scenario).with_entry(first).with_entry(second)
    core = RobotController(ControllerConfig.from_scenario(scenario, 2, schedule=schedule))
    expected = core.observe(0, 0.0, x, y, theta, scenario.virtual_centre.reference(0.0), 0.0)
    error = deserialize_message(errors.data[0], TrackingError)
    assert (error.ex, error.ey) == tuple(expected.e.tolist())
    unchanged = RobotController(ControllerConfig.from_scenario(scenario, 2))
    before = unchanged.observe(0, 0.0, x, y, theta, scenario.virtual_centre.reference(0.0), 0.0)
    assert abs(before.e[0] - expected.e[0]) > 0.1
    node.destroy_node()


@pytest.mark.parametrize('stamped', [False, True])
def test_cmd_vel_stamped_sends_twist_stamped_with_the_state_time_in_the_base_link(
    context, stamped
):
    from geometry_msgs.msg import Twist, TwistStamped
    from rclpy.serialization import deserialize_message

    node = controller(context, '/robot2', ('cmd_vel_stamped', stamped))
    assert node.twist_pub is not None
    assert node.twist_pub.msg_type is (TwistStamped if stamped else Twist)
    twists = Capture(matched=1)
    node.twist_pub, node.step_cmd_pub = twists, Capture()
    desired = DesiredState(np.zeros(2), np.zeros(2), np.zeros(2), 0.0, 0.0, 0.0)
    sample = ErrorSample(601, 3.005, np.zeros(3), desired, np.zeros(2), 0.0)
    node.pending_ns = 3_005_000_000
    node.steps_computed = 1
    node._publish_command(sample, Command(0.5, -0.25, 0.5, -0.25, np.zeros(2), 0.0, (), False))
    if stamped:
        msg = deserialize_message(twists.data[0], TwistStamped)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 5_000_000)
        assert msg.header.frame_id == 'robot2/base_link'
        twist = msg.twist
    else:
        twist = deserialize_message(twists.data[0], Twist)
    assert (twist.linear.x, twist.angular.z, twist.linear.y, twist.angular.x) == (0.5, -0.25, 0, 0)
    node.destroy_node()


@pytest.mark.parametrize(
    'data',
    [
        b'',
        b'\x07\x07',
        b'\x00\x01\x00\x00' + bytes(3),
        b'\x00\x00\x00\x00' + b'\xff' * 64,
        bytes(range(256)),
    ],
)
def test_bytes_that_are_no_message_are_dropped_and_counted_never_a_crash(context, data):
    node = controller(context, '/robot2', ('lockstep', True))
    node.neighbour_callback(1, data)
    node.reference_callback(data)
    node.odom_callback(data)
    assert node.trust.counts == {(1, 'malformed'): 1, (0, 'malformed'): 1}
    assert node.trust.rejected == 2 and node.refs == {} and node.waiting_odom == []
    node.destroy_node()


def test_a_reference_with_a_non_finite_value_is_rejected(context):
    from rclpy.serialization import serialize_message

    from formation_ctrl.ros.convert import reference_to_msg

    node = controller(context, '/robot2', ('lockstep', True))
    msg = reference_to_msg(load_scenario(SCENARIO).virtual_centre.reference(0.0), 3, 15_000_000)
    msg.ddtheta = math.nan
    node.reference_callback(serialize_message(msg))
    assert node.refs == {} and node.trust.counts == {(0, 'non-finite'): 1}
    node.destroy_node()


@pytest.mark.parametrize('lockstep', [True, False])
def test_sensed_poses_are_those_of_the_step_in_lockstep_and_the_newest_in_real_time(
    context, lockstep
):
    from formation_ctrl.ros import wire

    path = str(CONFIG / 'crossing_paths.yaml')
    node = controller(
        context, '/robot1', ('scenario', path), ('robot_id', 1), ('lockstep', lockstep)
    )
    assert node.others == (2, 3, 4)
    assert {f'/robot{j}/odom' for j in (2, 3, 4)} <= {s.topic_name for s in node.subscriptions}

    def sense(j: int, step: int) -> None:
        odom = wire.OdometryWriter('world', f'robot{j}/base_link')
        node.sensed_callback(j, odom.encode(step * 50_000_000, j + 0.01 * step, -j, 0.0, 0, 0))

    for j in (2, 3):
        for step in (0, 2, 1):
            sense(j, step)
    if lockstep:
        assert node._sensed(1) is None  # robot 4's pose of step 1 is missing
        sense(4, 1)
        assert node._sensed(1) == [
            (2, (2.01, -2.0, 0.0)),
            (3, (3.01, -3.0, 0.0)),
            (4, (4.01, -4.0, 0.0)),
        ]
    else:
        assert node._sensed(5) == [(2, (2.02, -2.0, 0.0)), (3, (3.02, -3.0, 0.0))]
    node.destroy_node()
