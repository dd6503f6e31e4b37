"""The serialized hot-path messages (formation_ctrl.ros.wire) against rclpy's own serialization."""

from __future__ import annotations

import math
import random
import struct
from typing import Any

import pytest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock

from formation_ctrl.ros import wire
from formation_ctrl.ros.convert import fill_odometry
from formation_msgs.msg import StepCommand, TrackingError, VirtualCenter

SEEDS = range(8)


def _value(kind: str, rng: random.Random) -> object:
    if kind == 'float64':
        return rng.choice([rng.uniform(-1e3, 1e3), 0.0, -0.0, 1e-300, math.inf, -math.pi])
    if kind == 'int32':
        return rng.randrange(-(2**31), 2**31)
    if kind == 'uint32':
        return rng.randrange(2**32)
    if kind == 'uint64':
        return rng.randrange(2**64)
    if kind == 'int64':
        return rng.randrange(-(2**63), 2**63)
    raise AssertionError(kind)


def _set(msg: object, path: str, value: object) -> None:
    *parents, last = path.split('.')
    for name in parents:
        msg = getattr(msg, name)
    setattr(msg, last, value)


def _get(msg: object, path: str) -> object:
    for name in path.split('.'):
        msg = getattr(msg, name)
    return msg


CASES = [
    (wire.ODOMETRY, Odometry),
    (wire.TRACKING_ERROR, TrackingError),
    (wire.STEP_COMMAND, StepCommand),
    (wire.VIRTUAL_CENTER, VirtualCenter),
    (wire.CLOCK, Clock),
    (wire.TWIST, Twist),
]


def _numbers(layout: wire.CdrLayout) -> list[str]:
    return [f for f, kind in layout.fields if kind not in ('string',) and '[' not in kind]


def _random_message(layout: wire.CdrLayout, msg_type: type, rng: random.Random) -> object:
    msg = msg_type()
    for field, kind in layout.fields:
        if kind == 'string':
            _set(msg, field, 'f' * rng.randrange(0, 23))
        elif '[' not in kind:
            _set(msg, field, _value(kind, rng))
    return msg


def test_every_layout_lists_every_field_of_its_message_type():
    for layout, msg_type in CASES:

        def leaves(t: Any, prefix: str = '') -> list[str]:
            out = []
            for name in t.get_fields_and_field_types():
                path = f'{prefix}{name}'
                sub = getattr(t(), name)
                if hasattr(type(sub), 'get_fields_and_field_types'):
                    out += leaves(type(sub), path + '.')
                else:
                    out.append(path)
            return out

        assert [f for f, _ in layout.fields] == leaves(msg_type), layout.name


@pytest.mark.parametrize('seed', SEEDS)
@pytest.mark.parametrize(('layout', 'msg_type'), CASES, ids=[c[0].name for c in CASES])
def test_a_reader_returns_the_fields_of_what_rclpy_serialized(layout, msg_type, seed):
    rng = random.Random(seed)
    msg = _random_message(layout, msg_type, rng)
    wanted = [f for f in _numbers(layout) if rng.random() < 0.6] or _numbers(layout)[:1]
    values = layout.reader(wanted)(serialize_message(msg))
    assert len(values) == len(wanted)
    for field, value in zip(wanted, values, strict=True):
        assert value == _get(msg, field), field


@pytest.mark.parametrize('seed', SEEDS)
@pytest.mark.parametrize(('layout', 'msg_type'), CASES, ids=[c[0].name for c in CASES])
def test_a_writer_produces_what_rclpy_reads_back_as_the_same_message(layout, msg_type, seed):
    rng = random.Random(seed)
    msg = _random_message(layout, msg_type, rng)
    strings = {f: _get(msg, f) for f in layout.strings}
    written = [f for f in _numbers(layout) if rng.random() < 0.6]
    untouched = [f for f in _numbers(layout) if f not in written]
    for field in untouched:
        _set(msg, field, type(_get(msg, field))(0))
    data = layout.writer(strings, written)(*(_get(msg, f) for f in written))
    expected = serialize_message(msg)
    assert len(data) == len(expected)
    assert deserialize_message(data, msg_type) == msg


def test_written_padding_is_zero_so_equal_values_give_equal_bytes():
    write = wire.TRACKING_ERROR.writer({'header.frame_id': 'world'}, ['robot_id', 'step', 'ex'])
    data = write(2, 5, 1.0)
    assert data == write(2, 5, 1.0)
    # 'world' + NUL ends at 18, robot_id is aligned to 20: two bytes of padding; run_id (not
    # written: 0) at 24, then four bytes of padding before the step at 32.
    assert data[4 + 18 : 4 + 20] == b'\x00\x00'
    assert struct.unpack_from('<II4xQd', data, 4 + 20) == (2, 0, 5, 1.0)


def test_the_odometry_writer_equals_fill_odometry_for_the_same_state():
    writer = wire.OdometryWriter('world', 'robot3/base_link')
    rng = random.Random(3)
    for _ in range(50):
        t_ns = rng.randrange(10**12)
        x, y, theta, v, omega = (rng.uniform(-50, 50) for _ in range(5))
        msg = Odometry()
        msg.header.frame_id = 'world'
        msg.child_frame_id = 'robot3/base_link'
        fill_odometry(msg, t_ns, (x, y, theta), v, omega)
        assert deserialize_message(writer.encode(t_ns, x, y, theta, v, omega), Odometry) == msg


@pytest.mark.parametrize(
    ('data', 'match'),
    [
        (b'\x00\x07\x00\x00' + bytes(56), 'not little-endian XCDR1'),
        (b'\x00\x00\x00\x00' + bytes(56), 'not little-endian XCDR1'),
        (b'\x00\x01\x00\x00' + bytes(6), 'too few'),
        (
            b'\x00\x01\x00\x00' + struct.pack('<iII', 0, 0, 6) + b'world\x00' + bytes(3),
            'layout has 68',
        ),
    ],
)
def test_bytes_of_another_encapsulation_or_size_are_refused_with_a_wire_error(data, match):
    read = wire.TRACKING_ERROR.reader(['step'])
    with pytest.raises(wire.WireError, match=match):
        read(data)


@pytest.mark.parametrize(
    ('call', 'match'),
    [
        (lambda: wire.TRACKING_ERROR.reader(['nope']), "no field 'nope'"),
        (lambda: wire.TRACKING_ERROR.reader(['header.frame_id']), 'is not a number'),
        (lambda: wire.TRACKING_ERROR.reader(['ex', 'step']), 'out of order'),
        (lambda: wire.ODOMETRY.reader(['pose.covariance']), 'is not a number'),
        (lambda: wire.TRACKING_ERROR.writer({}, ['step']), 'no value for the string'),
    ],
)
def test_a_layout_refuses_fields_it_cannot_read_or_write(call, match):
    with pytest.raises(ValueError, match=match):
        call()
