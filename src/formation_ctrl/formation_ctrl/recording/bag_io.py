"""Rosbag2 bags of formation-control runs: writing, reading and repairing (no rclpy here).

A bag is a rosbag2 directory ``<name>/`` holding ``metadata.yaml`` (rosbag2 format version 9)
and one MCAP file ``<name>_0.mcap`` (profile ``ros2``; schemas ``ros2msg`` with the full message
definitions; messages ``cdr``, stored exactly as received), so rosbags, the ``mcap`` CLI and
library, and Foxglove open it. The bag also holds ``scenario.yaml`` (a copy of the scenario file)
and ``counts.json`` (messages written per topic); ``custom_data`` in metadata.yaml and an MCAP
metadata record named ``formation_ctrl`` carry the scenario text and the code version.

Crash safety: :class:`BagWriter` closes the MCAP chunk in progress and hands it to the operating
system every time :meth:`BagWriter.flush` is called (the recorder does so every 0.25 s by
default). A writer killed with SIGKILL therefore leaves an MCAP file of complete chunks plus at
most one partial record, without summary, footer or metadata.yaml; :func:`repair_bag` (behind
``scripts/bag_repair.sh``) rebuilds a complete file and metadata.yaml from what is readable.

Times are integers in nanoseconds. ``log_time`` is the time a message is filed under (the
recorder's policy is in docs/recording.md); ``publish_time`` is the sender's source timestamp.
"""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

import yaml
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype
from rosbags.typesys.store import Typestore

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.paths import repository_root
from formation_ctrl.recording.errors import BagError

__all__ = [
    'CLOCK_QOS_SPEC',
    'STACK_QOS_SPEC',
    'BagInfo',
    'BagMessage',
    'BagTopic',
    'BagWriter',
    'MessageDecoder',
    'MessageTypes',
    'QosSpec',
    'RepairReport',
    'code_version',
    'find_mcap',
    'open_bag',
    'parse_qos_yaml',
    'qos_yaml',
    'read_messages',
    'repair_bag',
    'stack_qos',
    'stack_topics',
    'stack_type',
    'stamp_ns',
]

#: Types of the topics every run of the stack has (see docs/design.md).
GLOBAL_TOPIC_TYPES: Mapping[str, str] = {
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/virtual_center': 'formation_msgs/msg/VirtualCenter',
    '/perturbations': 'formation_msgs/msg/PerturbationEvent',
}
#: Types of the per-robot topics ``/robot{i}/<name>``.
ROBOT_TOPIC_TYPES: Mapping[str, str] = {
    'odom': 'nav_msgs/msg/Odometry',
    'cmd_vel': 'geometry_msgs/msg/Twist',
    'step_cmd': 'formation_msgs/msg/StepCommand',
    'tracking_error': 'formation_msgs/msg/TrackingError',
    'status': 'formation_msgs/msg/ControllerStatus',
}
_ROBOT_TOPIC = re.compile(r'^/robot(\d+)/(\w+)$')
_MAGIC = b'\x89MCAP0\r\n'
_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4
_STAMP_LE = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')
#: rosbag2's spelling of an infinite QoS duration.
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
_METADATA_RECORD = 'formation_ctrl'
_SCAN_ERRORS = (McapError, ValueError, struct.error, RuntimeError, EOFError)


def stack_topics(robot_ids: Iterable[int]) -> dict[str, str]:
    """Topic name -> type name of every topic of a stack with these robot ids."""
    topics = dict(GLOBAL_TOPIC_TYPES)
    for i in robot_ids:
        for name, type_name in ROBOT_TOPIC_TYPES.items():
            topics[f'/robot{i}/{name}'] = type_name
    return topics


def stack_type(topic: str) -> str | None:
    """The type of a stack topic (``/clock``, ``/robot3/odom``, ...), or None if it is not one."""
    if topic in GLOBAL_TOPIC_TYPES:
        return GLOBAL_TOPIC_TYPES[topic]
    match = _ROBOT_TOPIC.match(topic)
    if match is None:
        return None
    return ROBOT_TOPIC_TYPES.get(match.group(2))


# --- QoS -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class QosSpec:
    """The QoS fields a recording keeps (rosbag2 v9 spelling: lower case, underscores)."""

    reliability: str = 'reliable'
    durability: str = 'volatile'
    history: str = 'keep_last'
    depth: int = 10

    def as_rosbag2(self) -> dict[str, Any]:
        """This profile as one entry of rosbag2's ``offered_qos_profiles`` (format version 9)."""
        return {
            'history': self.history,
            'depth': self.depth,
            'reliability': self.reliability,
            'durability': self.durability,
            'deadline': dict(_INFINITE),
            'lifespan': dict(_INFINITE),
            'liveliness': 'automatic',
            'liveliness_lease_duration': dict(_INFINITE),
            'avoid_ros_namespace_conventions': False,
        }


#: formation_ctrl.ros.qos.STACK_QOS and CLOCK_QOS, as recorded.
STACK_QOS_SPEC = QosSpec('reliable', 'transient_local', 'keep_last', 100)
CLOCK_QOS_SPEC = QosSpec('reliable', 'volatile', 'keep_last', 10)


def stack_qos(topic: str) -> QosSpec:
    """The QoS the stack's publishers offer on ``topic`` (design.md)."""
    return CLOCK_QOS_SPEC if topic == '/clock' else STACK_QOS_SPEC


def qos_yaml(profiles: Sequence[QosSpec]) -> str:
    """rosbag2's ``offered_qos_profiles`` string (MCAP channel metadata) for these profiles."""
    if not profiles:
        return ''
    return yaml.safe_dump([p.as_rosbag2() for p in profiles], sort_keys=False).strip()


def parse_qos_yaml(text: str | Sequence[Mapping[str, Any]]) -> list[QosSpec]:
    """Profiles from rosbag2's ``offered_qos_profiles`` (a YAML string or an already loaded list).

    Numeric enums (format version 8 and older) are mapped to the names; unknown values are kept
    as text. Raises :class:`BagError` if the text is not a YAML list of mappings.
    """
    items = yaml.safe_load(text) if isinstance(text, str) else text
    if not items:
        return []
    if not isinstance(items, list):
        raise BagError(f'offered_qos_profiles is not a list: {text!r}')
    numeric = {
        'history': {1: 'keep_last', 2: 'keep_all'},
        'reliability': {1: 'reliable', 2: 'best_effort'},
        'durability': {1: 'transient_local', 2: 'volatile'},
    }
    profiles = []
    for item in items:
        if not isinstance(item, Mapping):
            raise BagError(f'offered_qos_profiles entry is not a mapping: {item!r}')
        values = {}
        for key in ('history', 'reliability', 'durability'):
            value = item.get(key, '')
            values[key] = numeric[key].get(value, str(value)) if isinstance(value, int) else value
        profiles.append(
            QosSpec(
                reliability=str(values['reliability']).lower(),
                durability=str(values['durability']).lower(),
                history=str(values['history']).lower(),
                depth=int(item.get('depth', 0)),
            )
        )
    return profiles


# --- Provenance ---


def code_version(root: Path) -> str:
    """``git describe --always --dirty`` of ``root``, or 'unknown'."""
    try:
        done = subprocess.run(
            ['git', '-C', str(root), 'describe', '--always', '--dirty'],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return done.stdout.strip() if done.returncode == 0 and done.stdout.strip() else 'unknown'


# --- Message types ---------------------------------------------------------------------------


def stamp_ns(data: bytes | memoryview) -> int:
    """The first field of a CDR message whose first field is a Header or a Time [ns].

    Reads ``int32 sec`` and ``uint32 nanosec`` right after the 4-byte encapsulation header, in
    the byte order that header names; the message is not otherwise deserialized.
    """
    if len(data) < 12:
        raise BagError(f'a {len(data)}-byte message is too short to hold a stamp')
    sec, nanosec = (_STAMP_LE if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


def _dependencies(fields: Sequence[tuple[str, Any]]) -> list[str]:
    """Type names referenced by a rosbags field list."""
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
                types = get_types_from_msg(path.read_text(), name)
                self._store.register(types)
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
        return kind == Nodetype.NAME and arg in (
            'std_msgs/msg/Header',
            'builtin_interfaces/msg/Time',
        )


# --- Writing ---------------------------------------------------------------------------------


@dataclass
class _TopicState:
    name: str
    type_name: str
    qos: list[QosSpec]
    channel_id: int | None = None
    count: int = 0


@dataclass(frozen=True)
class _TopicRecord:
    """One topic as metadata.yaml lists it."""

    name: str
    type_name: str
    count: int
    offered_qos: str
    type_hash: str


def _write_atomically(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(text)
    os.replace(tmp, path)


def _metadata_yaml(
    mcap_name: str,
    topics: Sequence[_TopicRecord],
    start_ns: int,
    end_ns: int,
    custom_data: Mapping[str, str],
) -> str:
    count = sum(t.count for t in topics)
    start = start_ns if count else 0
    duration = end_ns - start_ns if count else 0
    info = {
        'version': 9,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': t.name,
                    'type': t.type_name,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': yaml.safe_load(t.offered_qos) or [],
                    'type_description_hash': t.type_hash,
                },
                'message_count': t.count,
            }
            for t in topics
        ],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [mcap_name],
        'files': [
            {
                'path': mcap_name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': count,
            }
        ],
        'custom_data': dict(custom_data),
        'ros_distro': 'jazzy',
    }
    return yaml.safe_dump({'rosbag2_bagfile_information': info}, sort_keys=False)


def _write_counts(bag_dir: Path, counts: Mapping[str, int], clean: bool) -> Path:
    path = bag_dir / 'counts.json'
    report = {
        'bag': str(bag_dir),
        'closed_cleanly': clean,
        'total': sum(counts.values()),
        'topics': dict(sorted(counts.items())),
    }
    _write_atomically(path, json.dumps(report, indent=2) + '\n')
    return path


_COMPRESSION = {'none': CompressionType.NONE, 'lz4': CompressionType.LZ4}


class BagWriter:
    """Writes one rosbag2 directory with a single MCAP file from serialized messages.

    ``path`` must not exist or be a directory without a bag in it (other files, such as logs,
    are left alone). ``custom_data`` (string -> string) goes to
    metadata.yaml's ``custom_data`` and to the MCAP metadata record ``formation_ctrl``.
    ``compression`` is ``'none'`` or ``'lz4'`` (per chunk); ``chunk_size`` [bytes] closes a
    chunk early when it grows past it. Declare topics with :meth:`add_topic`; the MCAP schema
    and channel of a topic are written with its first message, so :meth:`set_offered_qos` may
    still refine the QoS until then.
    """

    def __init__(
        self,
        path: Path,
        types: MessageTypes,
        custom_data: Mapping[str, str] | None = None,
        compression: str = 'none',
        chunk_size: int = 1 << 20,
        library: str = 'formation_ctrl',
    ) -> None:
        if compression not in _COMPRESSION:
            raise BagError(
                f'compression {compression!r} is not supported: choose one of {list(_COMPRESSION)}'
            )
        path = Path(path)
        if path.exists() and (
            not path.is_dir() or (path / 'metadata.yaml').exists() or any(path.glob('*.mcap'))
        ):
            raise BagError(f'bag output {path} already exists and holds a bag')
        path.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.mcap_path = path / f'{path.name}_0.mcap'
        self.custom_data = dict(custom_data or {})
        self._types = types
        self._file: IO[bytes] = open(self.mcap_path, 'xb')  # noqa: SIM115 (closed in close())
        self._writer = Writer(
            self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression]
        )
        self._writer.start(profile='ros2', library=library)
        self._writer.add_metadata(_METADATA_RECORD, self.custom_data)
        self._writer.flush()
        self._topics: dict[str, _TopicState] = {}
        self._schemas: dict[str, int] = {}
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.closed = False

    def add_topic(self, topic: str, type_name: str, qos: Sequence[QosSpec] = ()) -> None:
        """Declare a topic (listed in metadata.yaml even if no message arrives).

        ``qos``: the profiles its publishers offer (default for a stack topic: the stack's).
        """
        if topic in self._topics:
            raise BagError(f'topic {topic} was already added to bag {self.path}')
        self._types.definition(type_name)
        if not qos and stack_type(topic) is not None:
            qos = [stack_qos(topic)]
        self._topics[topic] = _TopicState(topic, type_name, list(qos))

    def set_offered_qos(self, topic: str, qos: Sequence[QosSpec]) -> None:
        """Replace the recorded QoS of a topic that has had no message yet."""
        state = self._topics[topic]
        if state.channel_id is None:
            state.qos = list(qos)

    def has_topic(self, topic: str) -> bool:
        return topic in self._topics

    def _register(self, state: _TopicState) -> int:
        schema_id = self._schemas.get(state.type_name)
        if schema_id is None:
            definition = self._types.definition(state.type_name).encode()
            schema_id = self._writer.register_schema(state.type_name, 'ros2msg', definition)
            self._schemas[state.type_name] = schema_id
        return self._writer.register_channel(
            state.name,
            'cdr',
            schema_id,
            {
                'offered_qos_profiles': qos_yaml(state.qos),
                'topic_type_hash': self._types.type_hash(state.type_name),
            },
        )

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int) -> None:
        """Append one serialized message of a declared topic (times in ns)."""
        state = self._topics[topic]
        if state.channel_id is None:
            state.channel_id = self._register(state)
        self._writer.add_message(
            state.channel_id, log_time, data, publish_time, state.count & 0xFFFFFFFF
        )
        state.count += 1
        if self.start_ns is None or log_time < self.start_ns:
            self.start_ns = log_time
        if self.end_ns is None or log_time > self.end_ns:
            self.end_ns = log_time

    def flush(self) -> None:
        """Close the chunk in progress and pass everything written to the operating system."""
        self._writer.flush()

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per declared topic."""
        return {name: state.count for name, state in self._topics.items()}

    def close(self) -> dict[str, int]:
        """Finish the MCAP file (summary, indexes), write metadata.yaml and counts.json.

        Returns the per-topic counts. Closing twice does nothing the second time.
        """
        if self.closed:
            return self.counts
        self.closed = True
        records = [
            _TopicRecord(
                s.name,
                s.type_name,
                s.count,
                qos_yaml(s.qos),
                self._types.type_hash(s.type_name),
            )
            for s in self._topics.values()
        ]
        metadata = _metadata_yaml(
            self.mcap_path.name,
            records,
            self.start_ns or 0,
            self.end_ns or 0,
            self.custom_data,
        )
        self._writer.add_metadata('rosbag2', {'serialized_metadata': metadata})
        self._writer.finish()
        self._file.close()
        _write_atomically(self.path / 'metadata.yaml', metadata)
        _write_counts(self.path, self.counts, clean=True)
        return self.counts


# --- Reading ---------------------------------------------------------------------------------


class BagMessage(NamedTuple):
    """One recorded message: ``log_time`` and ``publish_time`` [ns], ``data`` the CDR bytes."""

    topic: str
    type_name: str
    log_time: int
    publish_time: int
    data: bytes


@dataclass(frozen=True)
class BagTopic:
    """A topic of a bag: type, message count, recorded QoS and message definition."""

    name: str
    type_name: str
    count: int
    offered_qos: tuple[QosSpec, ...]
    definition: str


@dataclass(frozen=True)
class BagInfo:
    """What a complete bag holds. ``start_ns``/``end_ns``: first and last log time [ns]."""

    path: Path
    mcap_path: Path
    topics: Mapping[str, BagTopic]
    custom_data: Mapping[str, str]
    start_ns: int
    end_ns: int
    message_count: int
    metadata: Mapping[str, Any] = field(default_factory=dict)


def find_mcap(path: Path) -> Path:
    """The MCAP file of a bag: ``path`` itself, the file metadata.yaml names, or the only
    ``*.mcap`` in the directory."""
    path = Path(path)
    if path.is_file():
        return path
    if not path.is_dir():
        raise BagError(f'no bag at {path}: neither a directory nor an MCAP file')
    meta = path / 'metadata.yaml'
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
            names = info['relative_file_paths']
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagError(f'{meta} is not rosbag2 metadata: {exc}') from exc
        if len(names) != 1:
            raise BagError(f'{meta} lists {len(names)} storage files; only one is supported')
        return path / Path(names[0]).name
    candidates = sorted(path.glob('*.mcap'))
    if len(candidates) != 1:
        raise BagError(f'{path} has no metadata.yaml and {len(candidates)} MCAP files')
    return candidates[0]


def _is_complete(mcap_path: Path) -> bool:
    """True if the MCAP file ends with a footer and the closing magic."""
    size = mcap_path.stat().st_size
    if size < len(_MAGIC) * 2 + _FOOTER_SIZE:
        return False
    with open(mcap_path, 'rb') as f:
        f.seek(-(len(_MAGIC) + _FOOTER_SIZE), os.SEEK_END)
        tail = f.read()
    return tail[0] == 0x02 and tail.endswith(_MAGIC)


def _not_closed(path: Path) -> BagError:
    return BagError(
        f'bag {path} was not closed cleanly (recorder killed?): run scripts/bag_repair.sh {path}'
    )


def open_bag(path: Path | str) -> BagInfo:
    """Read the summary of a complete bag (a rosbag2 directory or a bare MCAP file).

    Raises :class:`BagError` naming the bag if it is missing, not closed (then suggesting
    scripts/bag_repair.sh) or not a rosbag2/MCAP bag.
    """
    path = Path(path)
    mcap_path = find_mcap(path)
    bag_dir = mcap_path.parent if path.is_file() else path
    if not mcap_path.is_file():
        raise BagError(f'bag {path}: storage file {mcap_path} is missing')
    if not _is_complete(mcap_path) or (path.is_dir() and not (path / 'metadata.yaml').exists()):
        raise _not_closed(path)
    metadata: dict[str, Any] = {}
    if (bag_dir / 'metadata.yaml').is_file() and path.is_dir():
        metadata = yaml.safe_load((bag_dir / 'metadata.yaml').read_text())[
            'rosbag2_bagfile_information'
        ]
    with open(mcap_path, 'rb') as f:
        try:
            reader = SeekingReader(f)
            summary = reader.get_summary()
            records = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except _SCAN_ERRORS as exc:
            raise BagError(f'bag {path}: cannot read {mcap_path}: {exc}') from exc
    if summary is None or summary.statistics is None:
        raise BagError(f'bag {path}: {mcap_path} has no summary; run scripts/bag_repair.sh')
    counts = summary.statistics.channel_message_counts
    topics: dict[str, BagTopic] = {}
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        if schema is None:
            raise BagError(f'bag {path}: topic {channel.topic} has no schema')
        topics[channel.topic] = BagTopic(
            channel.topic,
            schema.name,
            counts.get(channel.id, 0),
            tuple(parse_qos_yaml(channel.metadata.get('offered_qos_profiles', ''))),
            schema.data.decode(),
        )
    for entry in metadata.get('topics_with_message_count', []):
        meta = entry['topic_metadata']
        if meta['name'] not in topics:
            topics[meta['name']] = BagTopic(
                meta['name'],
                meta['type'],
                0,
                tuple(parse_qos_yaml(meta.get('offered_qos_profiles', []))),
                '',
            )
    custom = dict(metadata.get('custom_data') or records.get(_METADATA_RECORD, {}))
    stats = summary.statistics
    return BagInfo(
        path=path,
        mcap_path=mcap_path,
        topics=topics,
        custom_data=custom,
        start_ns=stats.message_start_time if stats.message_count else 0,
        end_ns=stats.message_end_time if stats.message_count else 0,
        message_count=stats.message_count,
        metadata=metadata,
    )


def read_messages(
    bag: BagInfo | Path | str,
    topics: Iterable[str] | None = None,
    start_ns: int | None = None,
    end_ns: int | None = None,
) -> Iterator[BagMessage]:
    """The messages of a complete bag in log-time order (ties in the order they were written),
    optionally only ``topics`` and log times in ``[start_ns, end_ns)``."""
    info = bag if isinstance(bag, BagInfo) else open_bag(bag)
    wanted = None if topics is None else list(topics)
    with open(info.mcap_path, 'rb') as f:
        reader = SeekingReader(f)
        try:
            for schema, channel, message in reader.iter_messages(
                topics=wanted,
                starting_at=start_ns,
                ending_before=end_ns,
                log_time_order=True,
            ):
                yield BagMessage(
                    channel.topic,
                    schema.name if schema is not None else '',
                    message.log_time,
                    message.publish_time,
                    message.data,
                )
        except _SCAN_ERRORS as exc:
            raise BagError(f'bag {info.path}: cannot read {info.mcap_path}: {exc}') from exc


class MessageDecoder:
    """Deserializes the CDR messages of a bag with the definitions stored in the bag."""

    def __init__(self, info: BagInfo) -> None:
        self._store: Typestore = get_typestore(Stores.EMPTY)
        for topic in info.topics.values():
            if not topic.definition or topic.type_name in self._store.fielddefs:
                continue
            try:
                types = get_types_from_msg(topic.definition, topic.type_name)
                self._store.register(
                    {k: v for k, v in types.items() if k not in self._store.fielddefs}
                )
            except TypesysError as exc:
                raise BagError(
                    f'bag {info.path}: cannot parse the definition of {topic.type_name}: {exc}'
                ) from exc

    def decode(self, data: bytes, type_name: str) -> Any:
        """The message as a rosbags dataclass (field names as in the .msg file)."""
        return self._store.deserialize_cdr(data, type_name)


# --- Repair ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class RepairReport:
    """What :func:`repair_bag` did. ``dropped_bytes``: unreadable tail of the old file."""

    path: Path
    was_complete: bool
    messages: int
    chunks: int
    dropped_bytes: int
    counts: Mapping[str, int]
    backup: Path | None


@dataclass
class _Salvage:
    """What :func:`_salvage` copied from a possibly truncated MCAP file."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: list[Channel] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    messages: int = 0
    chunks: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    good_end: int = 0
    complete: bool = False


class _Copier:
    """Copies readable records into a new MCAP writer (``writer`` None: only takes stock)."""

    def __init__(self, writer: Writer | None, result: _Salvage) -> None:
        self.writer = writer
        self.result = result
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}

    def copy(self, record: object) -> None:
        out, res = self.writer, self.result
        if isinstance(record, Schema):
            res.schemas[record.id] = record
            if out is not None:
                self.schema_ids[record.id] = out.register_schema(
                    record.name, record.encoding, record.data
                )
        elif isinstance(record, Channel):
            res.channels.append(record)
            if out is not None:
                self.channel_ids[record.id] = out.register_channel(
                    record.topic,
                    record.message_encoding,
                    self.schema_ids.get(record.schema_id, 0),
                    dict(record.metadata),
                )
        elif isinstance(record, Message):
            if out is not None:
                new_id = self.channel_ids.get(record.channel_id)
                if new_id is None:
                    return
                out.add_message(
                    new_id, record.log_time, record.data, record.publish_time, record.sequence
                )
            res.counts[record.channel_id] = res.counts.get(record.channel_id, 0) + 1
            res.messages += 1
            if res.start_ns is None or record.log_time < res.start_ns:
                res.start_ns = record.log_time
            if res.end_ns is None or record.log_time > res.end_ns:
                res.end_ns = record.log_time
        elif isinstance(record, Metadata):
            res.metadata[record.name] = dict(record.metadata)
            if out is not None and record.name != 'rosbag2':
                out.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment) and out is not None:
            out.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )


def _salvage(source: Path, target: Path | None) -> _Salvage:
    """Copy every record that can be read from the start of ``source`` (an MCAP file, maybe
    truncated) to a complete MCAP file ``target`` (or only take stock if ``target`` is None).

    Reading stops at the first record that is incomplete, fails its chunk CRC or cannot be
    parsed; everything before it is kept, in file order.
    """
    result = _Salvage()
    with open(source, 'rb') as f, ExitStack() as stack:
        out = stack.enter_context(open(target, 'wb')) if target is not None else None
        writer: Writer | None = None
        stream = StreamReader(f, emit_chunks=True, validate_crcs=False)
        copier = _Copier(None, result)
        try:
            for record in stream.records:
                if isinstance(record, Header):
                    if out is not None:
                        writer = Writer(out, compression=CompressionType.NONE)
                        writer.start(profile=record.profile or 'ros2', library=record.library)
                        copier.writer = writer
                elif isinstance(record, Chunk):
                    inner = breakup_chunk(record, validate_crc=True)
                    result.chunks += 1
                    for item in inner:
                        copier.copy(item)
                elif isinstance(record, DataEnd | Footer):
                    result.complete = True
                    break
                else:
                    copier.copy(record)
                result.good_end = f.tell()
        except _SCAN_ERRORS:
            pass
        if out is not None:
            if writer is None:
                raise BagError(f'{source} has no complete MCAP header: nothing to repair')
            writer.finish()
    return result


def repair_bag(path: Path | str, backup: bool = True, force: bool = False) -> RepairReport:
    """Make a bag whose writer was killed open again.

    Copies every complete chunk and record of the MCAP file (a truncated or corrupt tail is
    dropped) into a complete MCAP file that takes its place (the old one is kept as
    ``<file>.truncated`` if ``backup``), then rewrites metadata.yaml and counts.json from it
    (custom_data from the MCAP ``formation_ctrl`` metadata record, plus ``repaired: 'true'``).
    A complete bag with metadata.yaml is left alone unless ``force``; if only metadata.yaml is
    missing, it is rebuilt without touching the MCAP file.
    """
    path = Path(path)
    mcap_path = find_mcap(path)
    bag_dir = mcap_path.parent
    if not mcap_path.is_file():
        raise BagError(f'bag {path}: storage file {mcap_path} is missing')
    complete = _is_complete(mcap_path)
    meta_path = bag_dir / 'metadata.yaml'
    old_custom: dict[str, str] = {}
    if meta_path.is_file():
        if complete and not force:
            info = open_bag(bag_dir)
            counts = {name: topic.count for name, topic in info.topics.items()}
            return RepairReport(bag_dir, True, info.message_count, 0, 0, counts, None)
        try:
            old = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
            old_custom = dict(old.get('custom_data') or {})
        except (yaml.YAMLError, KeyError, TypeError):
            old_custom = {}
    size = mcap_path.stat().st_size
    backup_path: Path | None = None
    if complete and not force:
        result = _salvage(mcap_path, None)
    else:
        tmp = mcap_path.with_name(mcap_path.name + '.repairing')
        result = _salvage(mcap_path, tmp)
        if backup:
            backup_path = mcap_path.with_name(mcap_path.name + '.truncated')
            os.replace(mcap_path, backup_path)
        os.replace(tmp, mcap_path)
    dropped = 0 if result.complete else size - result.good_end
    custom = result.metadata.get(_METADATA_RECORD) or old_custom
    if not result.complete:
        custom['repaired'] = 'true'
    records = []
    for ch in result.channels:
        schema = result.schemas.get(ch.schema_id)
        records.append(
            _TopicRecord(
                ch.topic,
                schema.name if schema else '',
                result.counts.get(ch.id, 0),
                ch.metadata.get('offered_qos_profiles', ''),
                ch.metadata.get('topic_type_hash', ''),
            )
        )
    metadata = _metadata_yaml(
        mcap_path.name, records, result.start_ns or 0, result.end_ns or 0, custom
    )
    _write_atomically(meta_path, metadata)
    counts = {r.name: r.count for r in records}
    _write_counts(bag_dir, counts, clean=result.complete)
    return RepairReport(
        bag_dir, result.complete, result.messages, result.chunks, dropped, counts, backup_path
    )
