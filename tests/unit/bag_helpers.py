"""Bags without ROS for the unit and fuzz tests: messages serialized with rosbags, small bags.

Messages are built and serialized with rosbags' typestore (no rclpy) from the .msg files of
formation_msgs, the standard Jazzy types, and any type the recorder finds (MessageTypes).
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.stream_reader import StreamReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

from formation_ctrl.recording.reader import BagMessage
from formation_ctrl.recording.types import MessageTypes, stamp_ns
from formation_ctrl.recording.writer import BagWriter
from formation_ctrl.ros.interfaces import LATEST, STACK, stack_topic_table

ROOT = Path(__file__).resolve().parents[2]
MSG_DIR = ROOT / 'src' / 'formation_msgs' / 'msg'
_DTYPES = {
    'bool': np.bool_,
    'byte': np.uint8,
    'char': np.uint8,
    'float32': np.float32,
    'float64': np.float64,
    'int8': np.int8,
    'int16': np.int16,
    'int32': np.int32,
    'int64': np.int64,
    'uint8': np.uint8,
    'uint16': np.uint16,
    'uint32': np.uint32,
    'uint64': np.uint64,
}


def typestore() -> Any:
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for path in sorted(MSG_DIR.glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'formation_msgs/msg/{path.stem}'))
    store.register(types)
    return store


STORE = typestore()


def build(type_name: str, **values: Any) -> Any:
    """A rosbags message of ``type_name`` with default (zero) fields, overridden by ``values``."""
    kwargs: dict[str, Any] = {}
    for name, (kind, arg) in STORE.fielddefs[type_name][1]:
        if name in values:
            kwargs[name] = values[name]
        elif kind == Nodetype.NAME:
            kwargs[name] = build(arg)
        elif kind == Nodetype.BASE:
            base = arg[0]
            kwargs[name] = '' if base == 'string' else False if base == 'bool' else 0
        else:
            (_, (base, _)), count = arg
            kwargs[name] = np.zeros(count if kind == Nodetype.ARRAY else 0, dtype=_DTYPES[base])
    return STORE.types[type_name](**kwargs)


def header(t_ns: int, frame: str = 'world') -> Any:
    stamp = build('builtin_interfaces/msg/Time', sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    return build('std_msgs/msg/Header', stamp=stamp, frame_id=frame)


def cdr(msg: Any, type_name: str) -> bytes:
    return bytes(STORE.serialize_cdr(msg, type_name))


def tracking_error(i: int, k: int, t_ns: int, ex: float, ey: float, theta_e: float) -> bytes:
    msg = build(
        'formation_msgs/msg/TrackingError',
        header=header(t_ns),
        robot_id=i,
        step=k,
        ex=ex,
        ey=ey,
        theta_e=theta_e,
    )
    return cdr(msg, 'formation_msgs/msg/TrackingError')


def odometry(i: int, t_ns: int, pose: np.ndarray) -> bytes:
    point = build('geometry_msgs/msg/Point', x=float(pose[0]), y=float(pose[1]))
    half = 0.5 * float(pose[2])
    quat = build('geometry_msgs/msg/Quaternion', z=math.sin(half), w=math.cos(half))
    pose_msg = build(
        'geometry_msgs/msg/PoseWithCovariance',
        pose=build('geometry_msgs/msg/Pose', position=point, orientation=quat),
    )
    msg = build(
        'nav_msgs/msg/Odometry',
        header=header(t_ns),
        child_frame_id=f'robot{i}/base_link',
        pose=pose_msg,
    )
    return cdr(msg, 'nav_msgs/msg/Odometry')


def status(i: int, k: int, t_ns: int, v: float, omega: float, share: float) -> bytes:
    msg = build(
        'formation_msgs/msg/ControllerStatus',
        header=header(t_ns),
        robot_id=i,
        step=k,
        v=v,
        omega=omega,
        lyapunov_share=share,
    )
    return cdr(msg, 'formation_msgs/msg/ControllerStatus')


def clock(t_ns: int) -> bytes:
    stamp = build('builtin_interfaces/msg/Time', sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    return cdr(build('rosgraph_msgs/msg/Clock', clock=stamp), 'rosgraph_msgs/msg/Clock')


def twist(v: float) -> bytes:
    msg = build('geometry_msgs/msg/Twist', linear=build('geometry_msgs/msg/Vector3', x=v))
    return cdr(msg, 'geometry_msgs/msg/Twist')


def perturbation_event(i: int, k: int, t_ns: int, dx: float, dy: float) -> bytes:
    msg = build(
        'formation_msgs/msg/PerturbationEvent',
        header=header(t_ns),
        robot_id=i,
        step=k,
        dx=dx,
        dy=dy,
        source='scheduled',
    )
    return cdr(msg, 'formation_msgs/msg/PerturbationEvent')


def small_bag(path: Path, steps: int = 50, flush_every: int = 0, **kwargs: Any) -> dict[str, int]:
    """A bag with /clock, /robot1/tracking_error and /robot1/cmd_vel; returns the counts."""
    with BagWriter(path, MessageTypes(), {'scenario_name': 'unit'}, **kwargs) as writer:
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', [LATEST])
        writer.add_topic('/robot1/tracking_error', 'formation_msgs/msg/TrackingError')
        writer.add_topic('/robot1/cmd_vel', 'geometry_msgs/msg/Twist', [STACK])
        writer.add_topic('/robot1/status', 'formation_msgs/msg/ControllerStatus')
        for k in range(steps):
            t_ns = k * 5_000_000
            writer.write('/clock', clock(t_ns), t_ns, 10 + k)
            data = tracking_error(1, k, t_ns, 0.1, 0.2, 0.3)
            writer.write('/robot1/tracking_error', data, t_ns, k)
            writer.write('/robot1/cmd_vel', twist(0.5), t_ns, k)
            if flush_every and k % flush_every == flush_every - 1:
                writer.flush()
    return writer.counts


def killed_bag(path: Path, steps: int, flush_every: int) -> BagWriter:
    """A bag whose writer flushed every ``flush_every`` steps and was then never closed."""
    writer = BagWriter(path, MessageTypes(), {'code_version': 'abc123'})
    writer.add_topic('/robot1/tracking_error', 'formation_msgs/msg/TrackingError')
    writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    for k in range(steps):
        writer.write('/robot1/tracking_error', tracking_error(1, k, k, 0.0, 0.0, 0.0), k, k)
        writer.write('/clock', clock(k), k, k)
        if k % flush_every == flush_every - 1:
            writer.flush()
    return writer


def ensure(type_name: str) -> None:
    """Make ``type_name`` known to :data:`STORE` (from the definition the recorder finds)."""
    if type_name not in STORE.fielddefs:
        definition = MessageTypes().definition(type_name)
        types = get_types_from_msg(definition, type_name)
        STORE.register({k: v for k, v in types.items() if k not in STORE.fielddefs})


def _value(base: str, k: int, n: int) -> Any:
    if base in ('string', 'wstring'):
        return f'v{k}.{n}'
    if base == 'bool':
        return (k + n) % 2 == 1
    if base.startswith('float'):
        return k * 0.25 + n * 0.125 - 3.0
    return (k * 7 + n) % 100


def sample(type_name: str, k: int, n: int = 0) -> Any:
    """A message of ``type_name`` whose every field depends on ``k`` (headers stamped at
    ``k`` * 5 ms), so that two samples differ wherever a byte could be misread."""
    ensure(type_name)
    if type_name == 'builtin_interfaces/msg/Time':
        t_ns = k * 5_000_000
        return build(type_name, sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    kwargs: dict[str, Any] = {}
    for m, (name, (kind, arg)) in enumerate(STORE.fielddefs[type_name][1]):
        if kind == Nodetype.NAME:
            kwargs[name] = sample(arg, k, n + m)
        elif kind == Nodetype.BASE:
            kwargs[name] = _value(arg[0], k, n + m)
        else:
            (inner, inner_arg), count = arg
            size = count if kind == Nodetype.ARRAY else (k + m) % 3
            if inner == Nodetype.NAME:
                kwargs[name] = [sample(inner_arg, k, n + m + j) for j in range(size)]
            elif inner_arg[0] in ('string', 'wstring'):
                kwargs[name] = [_value('string', k, n + m + j) for j in range(size)]
            else:
                values = [_value(inner_arg[0], k, n + m + j) for j in range(size)]
                kwargs[name] = np.array(values, dtype=_DTYPES[inner_arg[0]])
    return STORE.types[type_name](**kwargs)


#: The robots of :func:`stack_bag`.
ROBOTS = (1, 2, 3)


def stack_bag(path: Path, steps: int, **kwargs: Any) -> list[BagMessage]:
    """A bag of every topic of the stack's table (robots 1..3): ``steps`` samples each, filed
    at their stamp (or t_k = k * 5 ms); returns the messages in log-time, then write order."""
    table = stack_topic_table(ROBOTS)
    types = MessageTypes()
    written: list[BagMessage] = []
    with BagWriter(path, types, {'scenario_name': 'fuzz', 'note': 'ü'}, **kwargs) as writer:
        for topic, spec in table.items():
            writer.add_topic(topic, spec.type_name, [spec.qos])
        for k in range(steps):
            for topic, spec in table.items():
                data = cdr(sample(spec.type_name, k), spec.type_name)
                stamped = types.has_stamp(spec.type_name)
                log_time = stamp_ns(data) if stamped else k * 5_000_000
                writer.write(topic, data, log_time, 1000 + k)
                written.append(BagMessage(topic, spec.type_name, log_time, 1000 + k, data))
    return sorted(written, key=lambda m: m.log_time)


def record_spans(data: bytes) -> list[tuple[str, int, int]]:
    """``(kind, start, end)`` of every record of an intact MCAP file (cut off or not), chunks
    not opened; the magic at either end as kind ``Magic``."""
    spans = [('Magic', 0, 8)]
    stream = io.BytesIO(data)
    pos = 8
    try:
        for record in StreamReader(stream, skip_magic=False, emit_chunks=True).records:
            spans.append((type(record).__name__, pos, stream.tell()))
            pos = stream.tell()
    except McapError:  # the end of a cut-off file
        return spans
    spans.append(('Magic', len(data) - 8, len(data)))
    return spans
