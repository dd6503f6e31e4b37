"""Writing a rosbag2 bag from serialized messages (no rclpy).

A bag is a rosbag2 directory ``<name>/`` holding ``metadata.yaml`` (rosbag2 format version 9)
and one MCAP file ``<name>_0.mcap`` (profile ``ros2``; schemas ``ros2msg`` with the full message
definitions; messages ``cdr``, stored exactly as received), so rosbag2, rosbags, the ``mcap`` CLI
and library, and Foxglove open it. It also holds ``counts.json`` (messages written per topic);
``custom_data`` in metadata.yaml and an MCAP metadata record named ``formation_ctrl`` carry the
scenario text and the code version (the recorder adds ``scenario.yaml``). At close the MCAP
metadata record ``rosbag2`` gets ``serialized_metadata``: the bag metadata mapping itself
(top-level ``version``), as rosbag2's MCAP storage plugin writes it and reads it back before
playing; metadata.yaml holds the same mapping under ``rosbag2_bagfile_information:``.

Every CRC MCAP offers is computed (chunks, summary, and the data section in the DataEnd
record), so :mod:`.mcap_file` can verify every byte a message depends on. Chunks are
uncompressed, or compressed with lz4 or zstd.

The MCAP file is written with ``mcap.writer.Writer`` (rosbags' writer takes no separate
``publish_time`` and cannot close a chunk on demand). Crash safety: :meth:`BagWriter.flush`
closes the chunk in progress and hands it to the operating system (the recorder does so every
0.25 s by default), so a writer killed with SIGKILL leaves complete chunks plus at most one
partial record, without summary, footer or metadata.yaml; :mod:`.repair` rebuilds the rest.

Times are integers in nanoseconds: ``log_time`` is the time a message is filed under (the
recorder's policy is in docs/recording.md), ``publish_time`` the sender's source timestamp.
"""

from __future__ import annotations

import json
import os
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import yaml
from mcap.writer import CompressionType, Writer
from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import Metadata, dump_qos_v9

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.qos_spec import as_rosbags, qos_yaml
from formation_ctrl.recording.types import MessageTypes
from formation_ctrl.ros.interfaces import QosSpec, topic_of

__all__ = [
    'COMPRESSIONS',
    'CUSTOM_CRC_KEY',
    'METADATA_RECORD',
    'ROSBAG2_RECORD',
    'BagWriter',
    'TopicRecord',
    'bag_metadata',
    'check_custom_record',
    'custom_record',
    'metadata_yaml',
    'new_writer',
    'serialized_metadata',
    'write_atomically',
    'write_counts',
]

#: Name of the MCAP metadata record that holds the bag's custom data.
METADATA_RECORD = 'formation_ctrl'
#: Name of the MCAP metadata record rosbag2 reads (key ``serialized_metadata``).
ROSBAG2_RECORD = 'rosbag2'
#: Key of the ``formation_ctrl`` record holding the CRC-32 of the other entries, so that the
#: custom data can be trusted without the data-section CRC (after damage, in a repair).
CUSTOM_CRC_KEY = 'custom_data_crc32'


def _custom_crc(custom: Mapping[str, str]) -> str:
    text = json.dumps(sorted(custom.items()), ensure_ascii=False)
    return f'{zlib.crc32(text.encode("utf-8", "surrogatepass")):08x}'


def custom_record(custom: Mapping[str, str]) -> dict[str, str]:
    """The ``formation_ctrl`` MCAP record of a bag's custom data: the entries and their CRC."""
    return {**custom, CUSTOM_CRC_KEY: _custom_crc(custom)}


def check_custom_record(record: Mapping[str, str]) -> dict[str, str] | None:
    """The custom data of a ``formation_ctrl`` record; None if its CRC fails (a record without
    one, from an older version, is taken as it is)."""
    custom = {k: v for k, v in record.items() if k != CUSTOM_CRC_KEY}
    stored = record.get(CUSTOM_CRC_KEY)
    if stored is not None and stored != _custom_crc(custom):
        return None
    return custom


#: Chunk compressions: option value -> the mcap library's type.
COMPRESSIONS = {
    'none': CompressionType.NONE,
    'lz4': CompressionType.LZ4,
    'zstd': CompressionType.ZSTD,
}


@dataclass(frozen=True)
class TopicRecord:
    """One topic as metadata.yaml lists it."""

    name: str
    type_name: str
    count: int
    offered_qos: Sequence[Qos]
    type_hash: str


def new_writer(out: IO[bytes], compression: str, chunk_size: int = 1 << 20) -> Writer:
    """An mcap writer that computes every CRC (chunks, summary, data section)."""
    return Writer(
        out,
        chunk_size=chunk_size,
        compression=COMPRESSIONS[compression],
        enable_crcs=True,
        enable_data_crcs=True,
    )


def write_atomically(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` in one step (a reader never sees half a file)."""
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(text)
    os.replace(tmp, path)


def bag_metadata(
    mcap_name: str,
    topics: Sequence[TopicRecord],
    start_ns: int,
    end_ns: int,
    custom_data: Mapping[str, str],
) -> Metadata:
    """The rosbag2 bag metadata (format version 9) of a bag with one MCAP file, keys in the
    order rosbag2 writes them."""
    count = sum(t.count for t in topics)
    start = start_ns if count else 0
    duration = end_ns - start_ns if count else 0
    return {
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
                    'offered_qos_profiles': dump_qos_v9(list(t.offered_qos)),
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


#: PyYAML's safe dumper, in C when libyaml is there.
_DUMPER: Any = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)


def metadata_yaml(info: Metadata | str) -> str:
    """The text of metadata.yaml: the mapping under ``rosbag2_bagfile_information`` (from the
    mapping, or from its :func:`serialized_metadata` text, indented: block YAML nests by
    indentation alone, so the text need not be dumped twice)."""
    text = serialized_metadata(info) if not isinstance(info, str) else info
    nested = ''.join(f'  {line}' if line.strip() else line for line in text.splitlines(True))
    return 'rosbag2_bagfile_information:\n' + nested


def serialized_metadata(info: Metadata) -> str:
    """``serialized_metadata`` of the MCAP ``rosbag2`` record: the mapping itself, unwrapped
    (rosbag2_storage_mcap's ``update_metadata`` and ``read_metadata``)."""
    return yaml.dump(info, Dumper=_DUMPER, sort_keys=False, allow_unicode=True)


def write_counts(bag_dir: Path, counts: Mapping[str, int], clean: bool) -> Path:
    """Write ``counts.json`` (messages per topic, whether the bag was closed cleanly)."""
    path = bag_dir / 'counts.json'
    report = {
        'bag': str(bag_dir),
        'closed_cleanly': clean,
        'total': sum(counts.values()),
        'topics': dict(sorted(counts.items())),
    }
    write_atomically(path, json.dumps(report, indent=2) + '\n')
    return path


@dataclass
class _TopicState:
    name: str
    type_name: str
    qos: list[Qos]
    channel_id: int | None = None
    count: int = 0


class BagWriter:
    """Writes one rosbag2 directory with a single MCAP file from serialized messages.

    ``path`` must not exist or be a directory without a bag in it (other files, such as logs,
    are left alone). ``custom_data`` (string -> string) goes to
    metadata.yaml's ``custom_data`` and to the MCAP metadata record ``formation_ctrl``.
    ``compression`` is ``'none'``, ``'lz4'`` or ``'zstd'`` (per chunk); ``chunk_size``
    [bytes] closes a chunk early when it grows past it. Declare topics with :meth:`add_topic`;
    the MCAP schema and channel of a topic are written with its first message, so
    :meth:`set_offered_qos` may still refine the QoS until then. As a context manager it
    closes the bag on leaving.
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
        if compression not in COMPRESSIONS:
            raise BagError(
                f'compression {compression!r} is not supported: choose one of {list(COMPRESSIONS)}'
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
        self._writer = new_writer(self._file, compression, chunk_size)
        self._writer.start(profile='ros2', library=library)
        self._writer.add_metadata(METADATA_RECORD, custom_record(self.custom_data))
        self._writer.flush()
        self._topics: dict[str, _TopicState] = {}
        self._schemas: dict[str, int] = {}
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.closed = False

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    def add_topic(self, topic: str, type_name: str, qos: Sequence[QosSpec] = ()) -> None:
        """Declare a topic (listed in metadata.yaml even if no message arrives).

        ``qos``: the profiles its publishers offer (default for a stack topic: its
        :attr:`formation_ctrl.ros.interfaces.Topic.qos`).
        """
        if topic in self._topics:
            raise BagError(f'topic {topic} was already added to bag {self.path}')
        self._types.definition(type_name)
        known = topic_of(topic)
        if not qos and known is not None:
            qos = [known.qos]
        self._topics[topic] = _TopicState(topic, type_name, [as_rosbags(s) for s in qos])

    def set_offered_qos(self, topic: str, qos: Sequence[QosSpec]) -> None:
        """Replace the recorded QoS of a topic that has had no message yet."""
        state = self._topics[topic]
        if state.channel_id is None:
            state.qos = [as_rosbags(s) for s in qos]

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
            TopicRecord(s.name, s.type_name, s.count, s.qos, self._types.type_hash(s.type_name))
            for s in self._topics.values()
        ]
        info = bag_metadata(
            self.mcap_path.name, records, self.start_ns or 0, self.end_ns or 0, self.custom_data
        )
        text = serialized_metadata(info)
        self._writer.add_metadata(ROSBAG2_RECORD, {'serialized_metadata': text})
        self._writer.finish()
        self._file.close()
        write_atomically(self.path / 'metadata.yaml', metadata_yaml(text))
        write_counts(self.path, self.counts, clean=True)
        return self.counts
