"""The workspace is real: our interfaces cross process boundaries through rclpy and DDS."""

import math
import subprocess

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from formation_msgs.msg import ControllerStatus, StepCommand, TrackingError, VirtualCenter
from formation_msgs.srv import Perturb

from .conftest import PEERS, ROOT, SCRIPTS, Stack


def tracking_error(k: int) -> TrackingError:
    msg = TrackingError(robot_id=2, step=k, ex=0.1 * k, ey=-0.25 * k, theta_e=math.pi + k)
    msg.header.frame_id = 'world'
    msg.header.stamp.sec = k
    msg.header.stamp.nanosec = 5_000_000
    return msg


def virtual_center(k: int) -> VirtualCenter:
    values = [k + 0.125 * j for j in range(9)]
    msg = VirtualCenter(step=k)
    for name, value in zip(
        ('x', 'y', 'theta', 'dx', 'dy', 'dtheta', 'ddx', 'ddy', 'ddtheta'), values, strict=True
    ):
        setattr(msg, name, value)
    msg.header.frame_id = 'world'
    return msg


def status(k: int) -> ControllerStatus:
    return ControllerStatus(robot_id=3, step=k, v=0.4, omega=-1.5, mu_x=2.0, saturated=k % 2 == 0)


def step_command(k: int) -> StepCommand:
    return StepCommand(robot_id=1, step=k, v=0.3 + k, omega=-0.1 * k)


#: The peer's echo QoS. Transient local both ways: discovery is asymmetric (the side that sees
#: a match may send before the other side's writer has matched its reader: the echo was lost),
#: and a late match still delivers.
ECHO_QOS = QoSProfile(
    depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


@pytest.mark.parametrize(
    ('msg_type', 'make'),
    [
        (TrackingError, tracking_error),
        (VirtualCenter, virtual_center),
        (ControllerStatus, status),
        (StepCommand, step_command),
    ],
)
def test_each_message_survives_a_round_trip_through_another_process(stack, probe, msg_type, make):
    type_name = f'formation_msgs/msg/{msg_type.__name__}'
    stack.python('peer', PEERS / 'interface_peer.py', type_name, '/in', '/out')
    publisher = probe.node.create_publisher(msg_type, '/in', ECHO_QOS)
    received = probe.collect(msg_type, '/out', transient_local=True)
    probe.wait_for(
        lambda: publisher.get_subscription_count() >= 1 and probe.matched('/out') >= 1,
        30,
        'the peer process to match /in and /out',
    )
    sent = [make(k) for k in range(5)]
    for msg in sent:
        publisher.publish(msg)
    probe.wait_for(lambda: len(received) >= len(sent), 20, 'the echoed messages')
    assert received == sent


def test_a_raw_subscription_receives_the_serialized_bytes(stack, probe):
    stack.python(
        'peer', PEERS / 'interface_peer.py', 'formation_msgs/msg/TrackingError', '/in', '/out'
    )
    publisher = probe.node.create_publisher(TrackingError, '/in', ECHO_QOS)
    raw = probe.collect(TrackingError, '/out', raw=True, transient_local=True)
    probe.wait_for(
        lambda: publisher.get_subscription_count() >= 1 and probe.matched('/out') >= 1,
        30,
        'the peer process to match /in and /out',
    )
    sent = tracking_error(7)
    publisher.publish(sent)
    probe.wait_for(lambda: raw, 20, 'the raw message')
    assert isinstance(raw[0], bytes)
    # Equal as messages and in size; not byte for byte: TrackingError has alignment padding
    # (after run_id) that rmw_fastrtps leaves uninitialised, so two serializations of one
    # message may differ there.
    assert len(raw[0]) == len(serialize_message(sent))
    assert deserialize_message(raw[0], TrackingError) == sent


def test_the_perturb_service_is_callable_across_processes(stack, probe):
    stack.python('peer', PEERS / 'interface_peer.py', 'std_msgs/msg/Empty', '/in', '/out')
    probe.warm_up(Perturb, '/perturb', Perturb.Request(robot_id=9, dx=1.0))  # refused: no change
    reply = probe.call(
        Perturb, '/perturb', Perturb.Request(robot_id=2, dx=1.0, dy=-0.5, dtheta=0.25)
    )
    assert reply.success, reply.message
    assert (reply.x, reply.y, reply.theta) == (1.0, -0.5, 0.25)
    second = probe.call(Perturb, '/perturb', Perturb.Request(robot_id=2, dx=1.0))
    assert (second.x, second.y) == (2.0, -0.5)
    rejected = probe.call(Perturb, '/perturb', Perturb.Request(robot_id=9, dx=1.0))
    assert not rejected.success
    assert '9' in rejected.message


def perturb_sh(stack: Stack, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(SCRIPTS / 'perturb.sh'), *args],
        env=stack.env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_the_perturb_client_prints_the_reply_and_exits_0_if_applied_and_1_if_rejected(
    stack, probe
):
    stack.python('peer', PEERS / 'interface_peer.py', 'std_msgs/msg/Empty', '/in', '/out')
    probe.warm_up(Perturb, '/perturb', Perturb.Request(robot_id=9))  # up (refused: no change)
    ok = perturb_sh(stack, '2', '1.0', '-0.5', '0.25')
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "success=True message='robot 2 displaced'" in ok.stdout
    assert 'pose x=1.000000 y=-0.500000 theta=0.250000' in ok.stdout
    rejected = perturb_sh(stack, '9', '1.0', '0')
    assert rejected.returncode == 1, rejected.stdout + rejected.stderr
    assert "success=False message='unknown robot 9'" in rejected.stdout


def test_the_perturb_client_finds_the_service_in_a_pushed_stack_namespace(stack, probe):
    stack.python(
        'peer',
        PEERS / 'interface_peer.py',
        'std_msgs/msg/Empty',
        '/in',
        '/out',
        '--ros-args',
        '-r',
        '__ns:=/fleet',
    )
    probe.warm_up(Perturb, '/fleet/perturb', Perturb.Request(robot_id=9))  # refused
    ok = perturb_sh(stack, '3', '0.5', '0', '--ros-args', '-r', '__ns:=/fleet')
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert 'pose x=0.500000' in ok.stdout


def test_the_perturb_client_exits_3_when_no_service_answers_in_time(stack):
    missing = perturb_sh(stack, '1', '0.1', '0', '--timeout', '0.5')
    assert missing.returncode == 3, missing.stdout + missing.stderr
    assert 'perturb: no /perturb service within 0.5 s' in missing.stderr


@pytest.mark.parametrize(
    ('args', 'fragment'),
    [
        (('-1', '0', '0'), 'robot_id=-1 is not a robot id'),
        (('x', '0', '0'), "argument robot: 'x' is not a decimal integer"),
        (('1', '0'), 'the following arguments are required: dy'),
    ],
)
def test_the_perturb_client_exits_2_on_bad_arguments_naming_them(stack, args, fragment):
    bad = perturb_sh(stack, *args)
    assert bad.returncode == 2, bad.stdout + bad.stderr
    assert fragment in bad.stderr


#: Arguments out of range (core.perturbation) and what perturb.sh says. Before the range
#: checks: 4294967297 displaced robot 1 (exit 0), 12345678901234567890 was wrapped to robot
#: 3944680146, an id past 2**64 gave a SystemError traceback, 1e308 was sent (the simulator then
#: aborted on a non-finite command), and a timeout of -1, 0 or nan sent the request anyway or
#: claimed that no service existed (exit 3).
OUT_OF_RANGE = [
    (('4294967297', '0.5', '0'), 'robot_id=4294967297 is not a robot id'),
    (('12345678901234567890', '0.5', '0'), 'robot_id=12345678901234567890 is not a robot id'),
    (('99999999999999999999', '0.5', '0'), 'robot_id=99999999999999999999 is not a robot id'),
    (('0', '0.5', '0'), 'robot_id=0 is not a robot id'),
    (('1', '1e308', '0'), r'dx=1e+308 is out of range: |dx| <= 1000 m'),
    (('1', '0', 'nan'), 'dy=nan is not a finite number'),
    (('1', '0', '0', '1e400'), 'dtheta=inf is not a finite number'),
    (('1', '0', '0', '-3.5'), 'dtheta=-3.5 is out of range: |dtheta| <= 3 rad'),
    (('1', '0.5', '0', '--timeout', '-1'), "argument --timeout: '-1' is not a positive finite"),
    (('1', '0.5', '0', '--timeout', '0'), "argument --timeout: '0' is not a positive finite"),
    (('1', '0.5', '0', '--timeout', 'nan'), "argument --timeout: 'nan' is not a positive finite"),
]


def test_the_perturb_client_refuses_out_of_range_arguments_before_sending_anything(stack, probe):
    stack.python('peer', PEERS / 'interface_peer.py', 'std_msgs/msg/Empty', '/in', '/out')
    probe.warm_up(Perturb, '/perturb', Perturb.Request(robot_id=9))  # up (refused: no change)
    problems = []
    for args, fragment in OUT_OF_RANGE:
        bad = perturb_sh(stack, *args)
        if bad.returncode != 2 or fragment not in bad.stderr or 'Traceback' in bad.stderr:
            problems.append(f'{args}: exit {bad.returncode}: {bad.stdout + bad.stderr}')
    assert not problems, '\n'.join(problems)
    untouched = probe.call(Perturb, '/perturb', Perturb.Request(robot_id=1))
    assert (untouched.x, untouched.y, untouched.theta) == (0.0, 0.0, 0.0)  # nothing was sent
