"""The hot-path messages as serialized CDR bytes: written from templates, read with one unpack.

Why: per control step the simulator publishes every robot's ``nav_msgs/Odometry`` and takes
every ``StepCommand``; each controller takes its odometry, the reference and its neighbours'
``TrackingError`` and publishes its own error and command. Profiles of a lockstep run showed
a third of a controller's busy time in turning taken messages into Python message objects
(an Odometry is twelve of them, two with a numpy covariance array) and a tenth of the
simulator's in turning Python messages back into C structures to publish them. The nodes
therefore publish ``bytes`` (rclpy's ``Publisher.publish`` of a serialized message) and
subscribe with ``raw=True``, and this module converts between those bytes and the few numbers
the nodes use, with one :class:`struct.Struct` per message layout. On the wire nothing
changes: the bytes are exactly what rclpy would send (same encapsulation, same layout; only
the padding bytes, which rmw_fastrtps leaves uninitialised, are zero here), so any subscriber
of any kind, typed or raw, reads them as before.

The format is XCDR1 ("plain CDR", what rmw_fastrtps and rmw_cyclonedds send for ROS 2
messages): a 4-byte encapsulation header (``00 01 00 00``: little endian), then the fields in
order, each primitive aligned to its size (at most 8) counted from the end of the header; a
string is a uint32 byte count including its terminating NUL, then the bytes. A field's offset
depends on the strings before it, so a reader computes the layout for the string lengths it
finds (and keeps it: frame ids do not change). Bytes in another encapsulation (big endian,
XCDR2) raise :class:`WireError`; the nodes then fall back to rclpy's own deserialization.

Field lists are flattened message definitions (``header.stamp.sec``...), written out below
for the stack's hot messages and checked against rclpy's serialization in the unit tests.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping, Sequence
from typing import Any

__all__ = [
    'CLOCK',
    'ODOMETRY',
    'STEP_COMMAND',
    'TRACKING_ERROR',
    'TWIST',
    'VIRTUAL_CENTER',
    'CdrLayout',
    'OdometryWriter',
    'WireError',
]

#: The encapsulation header of little-endian XCDR1 (what every x86 and ARM host sends).
_LE = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
#: struct code and size of each primitive type of a field list.
_PRIMITIVES = {
    'bool': ('?', 1),
    'int32': ('i', 4),
    'uint32': ('I', 4),
    'int64': ('q', 8),
    'uint64': ('Q', 8),
    'float64': ('d', 8),
}


class WireError(ValueError):
    """Bytes this module cannot read (another encapsulation, or too short for the layout)."""


def _header(prefix: str = 'header') -> tuple[tuple[str, str], ...]:
    return (
        (f'{prefix}.stamp.sec', 'int32'),
        (f'{prefix}.stamp.nanosec', 'uint32'),
        (f'{prefix}.frame_id', 'string'),
    )


def _vector(prefix: str, names: str = 'xyz') -> tuple[tuple[str, str], ...]:
    return tuple((f'{prefix}.{c}', 'float64') for c in names)


class CdrLayout:
    """The XCDR1 layout of one message type, given as ``(field, type)`` in definition order.

    ``type`` is a primitive (``int32``, ``uint32``, ``int64``, ``uint64``, ``float64``,
    ``bool``), ``string``, or ``float64[N]`` (a fixed array). Offsets depend on the byte
    lengths of the strings; :meth:`reader` and :meth:`writer` compute each layout once.
    """

    def __init__(self, name: str, fields: Sequence[tuple[str, str]]) -> None:
        self.name = name
        self.fields = tuple(fields)
        self.kinds = dict(self.fields)
        self.strings = tuple(f for f, kind in self.fields if kind == 'string')
        self._string_at: dict[tuple[int, ...], int] = {}

    def offsets(self, lengths: Sequence[int]) -> tuple[dict[str, int], int]:
        """Offset [bytes, from the end of the encapsulation header] of every field for string
        byte counts ``lengths`` (including the NUL, in field order), and the payload size."""
        offsets: dict[str, int] = {}
        pos = 0
        strings = iter(lengths)
        for field, kind in self.fields:
            if kind == 'string':
                pos += -pos % 4
                offsets[field] = pos
                pos += 4 + next(strings)
            else:
                base, _, count = kind.partition('[')
                size = _PRIMITIVES[base][1]
                pos += -pos % size
                offsets[field] = pos
                pos += size * int(count.rstrip(']') or 1)
        return offsets, pos

    def _format(
        self, lengths: Sequence[int], wanted: Sequence[str], start: int = 0, end: int = -1
    ) -> str:
        """A struct format (no byte order) of the payload bytes from offset ``start`` to ``end``
        (-1: the end): the fields ``wanted`` (numbers, in message order), pad bytes for the
        rest."""
        offsets, size = self.offsets(lengths)
        end = size if end < 0 else end
        fmt, pos = [], start
        for field in wanted:
            kind = self.kinds[field]
            if kind not in _PRIMITIVES:
                raise ValueError(f'{self.name}: {field} ({kind}) is not a number')
            if not start <= offsets[field] < end or offsets[field] < pos:
                raise ValueError(f'{self.name}: {field} is out of order or out of range')
            if offsets[field] > pos:
                fmt.append(f'{offsets[field] - pos}x')
            fmt.append(_PRIMITIVES[kind][0])
            pos = offsets[field] + _PRIMITIVES[kind][1]
        if end > pos:
            fmt.append(f'{end - pos}x')
        return ''.join(fmt)

    def _check(self, names: Sequence[str]) -> tuple[str, ...]:
        unknown = [n for n in names if n not in self.kinds]
        if unknown:
            raise ValueError(f'{self.name} has no field {unknown[0]!r}')
        return tuple(names)

    def _string_offset(self, before: tuple[int, ...]) -> int:
        """Offset of the string after the strings of byte counts ``before``."""
        offset = self._string_at.get(before)
        if offset is None:
            rest = (0,) * (len(self.strings) - len(before))
            offset = self.offsets((*before, *rest))[0][self.strings[len(before)]]
            self._string_at[before] = offset
        return offset

    def reader(self, wanted: Sequence[str]) -> Callable[[bytes], tuple[Any, ...]]:
        """A function from serialized bytes to the values of the number fields ``wanted``
        (in message order). Raises :class:`WireError` for bytes of another encapsulation or
        of a size that does not match the layout."""
        wanted = self._check(wanted)
        count = len(self.strings)
        self._format((0,) * count, wanted)  # refuses strings, arrays and disorder now
        cache: dict[tuple[int, ...], struct.Struct] = {}

        def read(data: bytes) -> tuple[Any, ...]:
            if data[:4] != _LE:
                raise WireError(
                    f'{self.name}: encapsulation {bytes(data[:4]).hex()} is not little-endian '
                    'XCDR1'
                )
            lengths: tuple[int, ...] = ()
            for _ in range(count):
                at = 4 + self._string_offset(lengths)
                if len(data) < at + 4:
                    raise WireError(f'{self.name}: {len(data)} bytes are too few')
                lengths = (*lengths, _U32.unpack_from(data, at)[0])
            layout = cache.get(lengths)
            if layout is None:
                layout = cache[lengths] = struct.Struct('<' + self._format(lengths, wanted))
            if len(data) != 4 + layout.size:
                raise WireError(
                    f'{self.name}: {len(data)} bytes, the layout has {4 + layout.size}'
                )
            return layout.unpack_from(data, 4)

        return read

    def writer(self, strings: Mapping[str, str], written: Sequence[str]) -> Callable[..., bytes]:
        """A function of the values of the number fields ``written`` (in message order, each
        before the first string or after the last) to serialized bytes, little endian; the
        strings are fixed to ``strings`` and every other field is zero."""
        written = self._check(written)
        missing = [s for s in self.strings if s not in strings]
        if missing:
            raise ValueError(f'{self.name}: no value for the string {missing[0]!r}')
        encoded = [strings[s].encode() + b'\x00' for s in self.strings]
        lengths = [len(e) for e in encoded]
        offsets, size = self.offsets(lengths)
        if self.strings:
            first = offsets[self.strings[0]]
            last = offsets[self.strings[-1]] + 4 + lengths[-1]
        else:
            first = last = size
        head = [w for w in written if offsets[w] < first]
        tail = [w for w in written if offsets[w] >= last]
        if len(head) + len(tail) != len(written):
            raise ValueError(f'{self.name}: a written field lies between two strings')
        middle_end = offsets[tail[0]] if tail else size
        template = bytearray(bytes(size))
        for name, data in zip(self.strings, encoded, strict=True):
            at = offsets[name]
            template[at : at + 4 + len(data)] = struct.pack('<I', len(data)) + data
        middle = bytes(template[first:middle_end])
        head_struct = struct.Struct('<' + self._format(lengths, head, 0, first))
        tail_struct = struct.Struct('<' + self._format(lengths, tail, middle_end))
        split = len(head)

        def write(*values: Any) -> bytes:
            return (
                _LE
                + head_struct.pack(*values[:split])
                + middle
                + tail_struct.pack(*values[split:])
            )

        return write


HEADER = _header()
#: nav_msgs/msg/Odometry.
ODOMETRY = CdrLayout(
    'nav_msgs/msg/Odometry',
    (
        *HEADER,
        ('child_frame_id', 'string'),
        *_vector('pose.pose.position'),
        *_vector('pose.pose.orientation', 'xyzw'),
        ('pose.covariance', 'float64[36]'),
        *_vector('twist.twist.linear'),
        *_vector('twist.twist.angular'),
        ('twist.covariance', 'float64[36]'),
    ),
)
#: formation_msgs/msg/TrackingError.
TRACKING_ERROR = CdrLayout(
    'formation_msgs/msg/TrackingError',
    (
        *HEADER,
        ('robot_id', 'uint32'),
        ('run_id', 'uint32'),
        ('step', 'uint64'),
        ('ex', 'float64'),
        ('ey', 'float64'),
        ('theta_e', 'float64'),
    ),
)
#: formation_msgs/msg/StepCommand.
STEP_COMMAND = CdrLayout(
    'formation_msgs/msg/StepCommand',
    (
        *HEADER,
        ('robot_id', 'uint32'),
        ('run_id', 'uint32'),
        ('step', 'uint64'),
        ('v', 'float64'),
        ('omega', 'float64'),
        ('error_sent_ns', 'int64'),
        ('sent_ns', 'int64'),
    ),
)
#: formation_msgs/msg/VirtualCenter.
VIRTUAL_CENTER = CdrLayout(
    'formation_msgs/msg/VirtualCenter',
    (
        *HEADER,
        ('run_id', 'uint32'),
        ('changes', 'uint32'),
        ('step', 'uint64'),
        *((name, 'float64') for name in ('x', 'y', 'theta', 'dx', 'dy', 'dtheta')),
        *((name, 'float64') for name in ('ddx', 'ddy', 'ddtheta')),
    ),
)
#: rosgraph_msgs/msg/Clock.
CLOCK = CdrLayout('rosgraph_msgs/msg/Clock', (('clock.sec', 'int32'), ('clock.nanosec', 'uint32')))
#: geometry_msgs/msg/Twist.
TWIST = CdrLayout('geometry_msgs/msg/Twist', (*_vector('linear'), *_vector('angular')))


class OdometryWriter:
    """One robot's odometry as bytes: frame ids fixed, covariances zero (unknown).

    :meth:`encode` writes what :func:`formation_ctrl.ros.convert.fill_odometry` writes into a
    message: the stamp, the planar pose (x, y [m], the heading theta [rad] as the quaternion
    (0, 0, sin(theta/2), cos(theta/2))) and the body twist (v [m/s], omega [rad/s]).
    """

    def __init__(self, frame_id: str, child_frame_id: str) -> None:
        self._write = ODOMETRY.writer(
            {'header.frame_id': frame_id, 'child_frame_id': child_frame_id},
            (
                'header.stamp.sec',
                'header.stamp.nanosec',
                'pose.pose.position.x',
                'pose.pose.position.y',
                'pose.pose.orientation.z',
                'pose.pose.orientation.w',
                'twist.twist.linear.x',
                'twist.twist.angular.z',
            ),
        )

    def encode(self, t_ns: int, x: float, y: float, theta: float, v: float, omega: float) -> bytes:
        """The message of the state at ``t_ns`` [ns of ROS time] (see the class docstring)."""
        sec, nanosec = divmod(t_ns, 1_000_000_000)
        half = 0.5 * theta
        return self._write(sec, nanosec, x, y, math.sin(half), math.cos(half), v, omega)
