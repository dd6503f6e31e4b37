"""Reading a complete bag: its summary, its messages in log-time order, decoded (no rclpy).

A thin layer over the ``mcap`` library's seeking reader (indexes, summary, log-time order with
ties in write order) and rosbags' typestore (messages decoded with the definitions stored in
the bag). A bag whose writer was killed has no footer: every function here then raises
:class:`~formation_ctrl.recording.errors.BagError` saying "run scripts/bag_repair.sh".
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from mcap.exceptions import McapError
from mcap.reader import FOOTER_SIZE, SeekingReader
from mcap.records import Footer
from mcap.stream_reader import MAGIC_SIZE, StreamReader
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.qos_spec import parse_qos_profiles
from formation_ctrl.recording.writer import METADATA_RECORD
from formation_ctrl.ros.interfaces import QosSpec

__all__ = [
    'READ_ERRORS',
    'BagInfo',
    'BagMessage',
    'BagTopic',
    'MessageDecoder',
    'find_mcap',
    'is_complete',
    'open_bag',
    'read_messages',
]

#: What the mcap library raises on a truncated or corrupt file.
READ_ERRORS = (McapError, ValueError, struct.error, RuntimeError, EOFError)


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


def is_complete(mcap_path: Path) -> bool:
    """True if the MCAP file ends with a footer record and the closing magic.

    The footer check of ``SeekingReader.get_summary``, with the library's record sizes; the
    library's stream reader checks the magic after the footer.
    """
    with open(mcap_path, 'rb') as f:
        if f.seek(0, os.SEEK_END) < 2 * MAGIC_SIZE + FOOTER_SIZE:
            return False
        f.seek(-(FOOTER_SIZE + MAGIC_SIZE), os.SEEK_END)
        records = StreamReader(f, skip_magic=True).records
        try:
            if not isinstance(next(records), Footer):
                return False
            next(records, None)  # the stream reader reads the closing magic after a footer
        except (*READ_ERRORS, StopIteration):
            return False
    return True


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
    if not is_complete(mcap_path) or (path.is_dir() and not (path / 'metadata.yaml').exists()):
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
        except READ_ERRORS as exc:
            raise BagError(f'bag {path}: cannot read {mcap_path}: {exc}') from exc
    if summary is None or summary.statistics is None:
        raise BagError(f'bag {path}: {mcap_path} has no summary; run scripts/bag_repair.sh')
    counts = summary.statistics.channel_message_counts
    topics: dict[str, BagTopic] = {}
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        if schema is None:
            raise BagError(f'bag {path}: topic {channel.topic} has no schema')
        qos = channel.metadata.get('offered_qos_profiles', '')
        topics[channel.topic] = BagTopic(
            channel.topic,
            schema.name,
            counts.get(channel.id, 0),
            tuple(parse_qos_profiles(qos, f'bag {path}: topic {channel.topic}')),
            schema.data.decode(),
        )
    for entry in metadata.get('topics_with_message_count', []):
        meta = entry['topic_metadata']
        if meta['name'] not in topics:
            qos = meta.get('offered_qos_profiles', [])
            topics[meta['name']] = BagTopic(
                meta['name'],
                meta['type'],
                0,
                tuple(parse_qos_profiles(qos, f'bag {path}: topic {meta["name"]}')),
                '',
            )
    custom = dict(metadata.get('custom_data') or records.get(METADATA_RECORD, {}))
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
        except READ_ERRORS as exc:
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
