"""ROS 2 message types of a recording: definitions, type hashes, stamp layout (no rclpy).

:class:`MessageTypes` gives the ``ros2msg`` definition and the RIHS01 hash a bag stores for a
type, and whether its first field is a time (so that :func:`stamp_ns` reads it from the CDR
bytes without deserializing the message).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype
from rosbags.typesys.store import Typestore

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.paths import repository_root
from formation_ctrl.recording.errors import BagError

__all__ = ['MessageTypes', 'stamp_ns']

_STAMP_LE = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')
_STAMP_TYPES = ('std_msgs/msg/Header', 'builtin_interfaces/msg/Time')


def stamp_ns(data: bytes | memoryview) -> int:
    """The first field of a CDR message whose first field is a Header or a Time [ns].

    Reads ``int32 sec`` and ``uint32 nanosec`` right after the 4-byte encapsulation header, in
    the byte order that header names; the message is not otherwise deserialized (for speed).
    """
    if len(data) < 12:
        raise BagError(f'a {len(data)}-byte message is too short to hold a stamp')
    sec, nanosec = (_STAMP_LE if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


def _dependencies(fields: Sequence[tuple[str, Any]]) -> list[str]:
    """Type names referenced by a rosbags field list.

    Relies on the shape of rosbags' field definitions (``(name, (Nodetype, arg))``, arrays and
    sequences as ``((Nodetype, arg), size)``); tests/unit/test_bag_io_types.py checks it.
    """
    names = []
    for _, (kind, arg) in fields:
        if kind == Nodetype.NAME:
            names.append(arg)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (sub_kind, sub_arg), _ = arg
            if sub_kind == Nodetype.NAME:
                names.append(sub_arg)
    return names


def _default_msg_roots() -> list[Path]:
    """``<prefix>/share`` of every AMENT_PREFIX_PATH entry, then this workspace's ``src``."""
    roots = [
        Path(prefix) / 'share'
        for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
        if prefix
    ]
    try:
        roots.append(repository_root() / 'src')
    except FormationError:
        pass  # an installed package without its source tree: the share/ directories suffice
    return roots


class MessageTypes:
    """Message definitions, type hashes and stamp layout of ROS 2 message types, by type name.

    Knows the standard Jazzy types (rosbags' store) and finds any other ``pkg/msg/Name`` as
    ``<root>/pkg/msg/Name.msg`` under ``msg_roots`` (default: the ``share`` directories of
    AMENT_PREFIX_PATH, then this workspace's ``src``, which has formation_msgs), with the
    types it depends on.
    """

    def __init__(self, msg_roots: Sequence[Path] | None = None) -> None:
        self._store: Typestore = get_typestore(Stores.ROS2_JAZZY)
        self._roots = list(msg_roots) if msg_roots is not None else _default_msg_roots()
        self._definitions: dict[str, str] = {}

    def _find(self, type_name: str) -> Path | None:
        parts = type_name.split('/')
        if len(parts) != 3:
            return None
        package, kind, name = parts
        for root in self._roots:
            path = root / package / kind / f'{name}.msg'
            if path.is_file():
                return path
        return None

    def ensure(self, type_name: str) -> None:
        """Make ``type_name`` and all it uses known; raise :class:`BagError` if one is missing."""
        pending = [type_name]
        while pending:
            name = pending.pop()
            if name in self._store.fielddefs:
                continue
            path = self._find(name)
            if path is None:
                raise BagError(
                    f'no message definition for {name!r}: not a standard type and no '
                    f'{name.split("/")[-1]}.msg under {[str(r) for r in self._roots]}'
                )
            try:
                self._store.register(get_types_from_msg(path.read_text(), name))
            except TypesysError as exc:
                raise BagError(f'cannot parse {path} as {name!r}: {exc}') from exc
            pending.extend(_dependencies(self._store.fielddefs[name][1]))

    def definition(self, type_name: str) -> str:
        """The rosbag2 ``ros2msg`` text: the type's fields, then every dependency after a
        ``====...`` line and ``MSG: pkg/Name``."""
        if type_name not in self._definitions:
            self.ensure(type_name)
            self._definitions[type_name] = self._store.generate_msgdef(type_name, ros_version=2)[0]
        return self._definitions[type_name]

    def type_hash(self, type_name: str) -> str:
        """The ``RIHS01_...`` type description hash ROS 2 Jazzy gives the type."""
        self.ensure(type_name)
        return self._store.hash_rihs01(type_name)

    def has_stamp(self, type_name: str) -> bool:
        """True if the first field is a ``std_msgs/msg/Header`` or ``builtin_interfaces/msg/Time``
        (so :func:`stamp_ns` reads its time)."""
        self.ensure(type_name)
        fields = self._store.fielddefs[type_name][1]
        if not fields:
            return False
        kind, arg = fields[0][1]
        return kind == Nodetype.NAME and arg in _STAMP_TYPES
