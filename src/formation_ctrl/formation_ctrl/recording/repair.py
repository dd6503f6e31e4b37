"""Repairing the bag of a killed writer (no rclpy; behind scripts/bag_repair.sh).

The Python mcap library has no ``recover`` (only the Go CLI has), so this is glue over its
primitives: a stream reader that yields chunks, ``breakup_chunk`` with CRC validation, and a
new writer that takes every readable record in file order.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import yaml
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

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.qos_spec import channel_qos
from formation_ctrl.recording.reader import READ_ERRORS, find_mcap, is_complete, open_bag
from formation_ctrl.recording.writer import (
    METADATA_RECORD,
    TopicRecord,
    metadata_yaml,
    write_atomically,
    write_counts,
)

__all__ = ['RepairReport', 'repair_bag']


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
        except READ_ERRORS:
            pass
        if out is not None:
            if writer is None:
                raise BagError(f'{source} has no complete MCAP header: nothing to repair')
            writer.finish()
    return result


def _old_custom_data(meta_path: Path) -> dict[str, str]:
    try:
        old = yaml.safe_load(meta_path.read_text())['rosbag2_bagfile_information']
        return dict(old.get('custom_data') or {})
    except (yaml.YAMLError, KeyError, TypeError):
        return {}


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
    complete = is_complete(mcap_path)
    meta_path = bag_dir / 'metadata.yaml'
    old_custom: dict[str, str] = {}
    if meta_path.is_file():
        if complete and not force:
            info = open_bag(bag_dir)
            counts = {name: topic.count for name, topic in info.topics.items()}
            return RepairReport(bag_dir, True, info.message_count, 0, 0, counts, None)
        old_custom = _old_custom_data(meta_path)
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
    custom = result.metadata.get(METADATA_RECORD) or old_custom
    if not result.complete:
        custom['repaired'] = 'true'
    records = []
    for ch in result.channels:
        schema = result.schemas.get(ch.schema_id)
        qos = ch.metadata.get('offered_qos_profiles', '')
        records.append(
            TopicRecord(
                ch.topic,
                schema.name if schema else '',
                result.counts.get(ch.id, 0),
                channel_qos(qos, f'bag {path}: topic {ch.topic}'),
                ch.metadata.get('topic_type_hash', ''),
            )
        )
    metadata = metadata_yaml(
        mcap_path.name, records, result.start_ns or 0, result.end_ns or 0, custom
    )
    write_atomically(meta_path, metadata)
    counts = {r.name: r.count for r in records}
    write_counts(bag_dir, counts, clean=result.complete)
    return RepairReport(
        bag_dir, result.complete, result.messages, result.chunks, dropped, counts, backup_path
    )
