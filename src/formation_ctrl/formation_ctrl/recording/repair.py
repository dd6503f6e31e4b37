"""Repairing a bag: a killed writer's or a damaged one's (no rclpy; behind scripts/bag_repair.sh).

The Python mcap library has no ``recover`` (only the Go CLI has), so this module scans the MCAP
file record by record with the strict parsers of :mod:`.mcap_file` and copies every intact
chunk (its CRC checked) into a new, complete MCAP file, in file order:

* a damaged or cut-off record does not end the scan: it resumes at the next chunk whose CRC
  holds (searched byte by byte from just after the last record that was not CRC-checked), so
  every intact chunk after a bad one is kept;
* schemas and channels come from the chunks and, when its CRC holds, from the old summary, so
  the messages of a channel whose defining chunk was lost are kept too;
* the report says what was kept and dropped: chunks, bytes, messages per topic (dropped counts
  from the old summary's statistics when its CRC holds, else from the message indexes the
  dropped chunks left behind, else unknown).

The new file is written beside the old one as ``<file>.repairing``, checked (it must open and
hold exactly the kept messages), then moved into place; the old file is kept as
``<file>.truncated`` (cut off), ``<file>.damaged`` (damaged) or ``<file>.orig`` (rewritten by
``force``) unless ``backup=False``, never over an earlier backup. Nothing else is left behind,
also when the repair fails.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    Schema,
    Statistics,
)
from mcap.writer import Writer
from rosbags.interfaces import Qos

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.mcap_file import (
    MAGIC,
    OUR_LIBRARY,
    DamageError,
    McapView,
    chunk_contents,
    is_complete,
    parse_chunk,
    read_frame,
)
from formation_ctrl.recording.qos_spec import channel_qos
from formation_ctrl.recording.reader import (
    BagInfo,
    find_mcap,
    load_metadata_yaml,
    open_bag,
    parse_serialized_metadata,
    read_messages,
)
from formation_ctrl.recording.writer import (
    METADATA_RECORD,
    ROSBAG2_RECORD,
    TopicRecord,
    bag_metadata,
    check_custom_record,
    custom_record,
    metadata_yaml,
    new_writer,
    serialized_metadata,
    write_atomically,
    write_counts,
)

__all__ = ['RepairReport', 'repair_bag']

#: ``RepairReport.status``: nothing done; only metadata.yaml and counts.json rewritten; the
#: MCAP file rewritten.
INTACT, METADATA_ONLY, REWRITTEN = 'intact', 'metadata', 'rewritten'
_COMPRESSION_NAMES = {'': 'none', 'lz4': 'lz4', 'zstd': 'zstd'}


@dataclass(frozen=True)
class RepairReport:
    """What :func:`repair_bag` did.

    ``status``: :data:`INTACT`, :data:`METADATA_ONLY` or :data:`REWRITTEN`; ``was_complete``:
    the old file had a footer. ``messages``/``chunks``/``counts``: what the bag holds now
    (per topic); ``chunks_dropped``, ``dropped_bytes`` and ``dropped`` (messages per topic, as
    far as ``dropped_basis`` tells): what was lost; ``damage``: what the scan found, one line
    per damaged region; ``backup``: where the old file is.
    """

    path: Path
    status: str
    was_complete: bool
    messages: int
    chunks: int
    counts: Mapping[str, int]
    chunks_dropped: int = 0
    dropped_bytes: int = 0
    dropped: Mapping[str, int] = field(default_factory=dict)
    dropped_basis: str = ''
    damage: tuple[str, ...] = ()
    backup: Path | None = None


@dataclass
class _Scan:
    """What :func:`_scan` found in a possibly damaged MCAP file."""

    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunks: list[tuple[int, list[McapRecord], str]] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[int, Attachment] = field(default_factory=dict)
    damage: list[str] = field(default_factory=list)
    chunks_dropped: int = 0
    dropped_bytes: int = 0
    index_counts: dict[int, int] = field(default_factory=dict)
    summary_channels: dict[int, Channel] = field(default_factory=dict)
    summary_schemas: dict[int, Schema] = field(default_factory=dict)
    summary_counts: dict[int, int] | None = None

    @property
    def intact(self) -> bool:
        return not self.damage and not self.chunks_dropped and not self.dropped_bytes


def _next_chunk(view: McapView, start: int, strict: bool) -> int | None:
    """Offset of the first chunk at or after ``start`` whose stored CRC holds."""
    buf = view.data()
    pos = start
    while True:
        pos = buf.find(bytes([Opcode.CHUNK]), pos)
        if pos < 0:
            return None
        try:
            _, record, _ = view.record(pos, view.size)
            if isinstance(record, Chunk) and record.uncompressed_crc:
                chunk_contents(record, pos, strict)
                return pos
        except DamageError:
            pass
        pos += 1


def _read_summary(view: McapView, scan: _Scan) -> None:
    """Take the old summary's schemas, channels and counts if its CRC holds."""
    size = view.size
    if not is_complete(view.path):
        return
    footer_at = size - len(MAGIC) - 29
    try:
        _, footer, _ = view.record(footer_at, size - len(MAGIC))
        if not isinstance(footer, Footer) or not footer.summary_crc or not footer.summary_start:
            return
        start = footer.summary_start
        if not len(MAGIC) <= start <= footer_at or view.crc(start, footer_at + 25) != (
            footer.summary_crc
        ):
            return
        pos = start
        while pos < footer_at:
            _, record, pos = view.record(pos, footer_at)
            if isinstance(record, Schema):
                scan.summary_schemas[record.id] = record
            elif isinstance(record, Channel):
                scan.summary_channels[record.id] = record
            elif isinstance(record, Statistics):
                scan.summary_counts = dict(record.channel_message_counts)
    except DamageError:
        scan.summary_channels.clear()
        scan.summary_schemas.clear()
        scan.summary_counts = None


def _scan(view: McapView) -> _Scan:
    """Every readable record of the data section, resuming after damage (module docstring)."""
    scan = _Scan()
    _read_summary(view, scan)
    buf = view.data()
    size = view.size
    if buf[: len(MAGIC)] != MAGIC:
        scan.damage.append('byte offset 0: the file does not start with the MCAP magic')
    strict = True  # until the header says otherwise: resynchronise on checked chunks only
    pos = len(MAGIC)
    unchecked_from: int | None = None  # first record since the last chunk whose CRC held
    after_dropped = False  # message indexes now describe a dropped chunk
    while pos < size:
        start = pos
        try:
            opcode, body, nxt = read_frame(buf, pos, size)
            if opcode == Opcode.CHUNK:
                chunk = parse_chunk(buf[body:nxt], pos)
                items, checked = chunk_contents(chunk, pos, strict)
                scan.chunks.append((pos, items, chunk.compression))
                for item in items:
                    if isinstance(item, Schema):
                        scan.schemas.setdefault(item.id, item)
                    elif isinstance(item, Channel):
                        scan.channels.setdefault(item.id, item)
                unchecked_from = None if checked else (unchecked_from or pos)
                after_dropped = False
            else:
                skip = () if after_dropped else (Opcode.MESSAGE_INDEX,)
                record = view.record(pos, size, skip)[1]
                unchecked_from = pos if unchecked_from is None else unchecked_from
                if opcode == Opcode.DATA_END:
                    break
                _take(scan, record, pos, after_dropped)
                if isinstance(record, Header):
                    strict = record.library.startswith(OUR_LIBRARY)
            pos = nxt
        except DamageError as exc:
            scan.damage.append(f'byte offset {exc.offset}: {exc.what}')
            framed = _framed_chunk(view, start, size)
            if framed is not None:
                scan.chunks_dropped += 1
                after_dropped = True
            restart = (unchecked_from if unchecked_from is not None else start) + 1
            found = _next_chunk(view, restart, strict)
            if framed is not None and (found is None or found >= framed):
                pos = framed  # the chunk's frame holds: go on after it (its message indexes)
                scan.dropped_bytes += framed - start
                unchecked_from = start
                continue
            if found is None:
                scan.dropped_bytes += size - start
                break
            scan.dropped_bytes += max(0, found - start)
            pos = found
            unchecked_from = None
    return scan


def _framed_chunk(view: McapView, pos: int, size: int) -> int | None:
    """End of the record at ``pos`` if it is a chunk whose frame fits the file."""
    try:
        opcode, _, nxt = read_frame(view.data(), pos, size)
    except DamageError:
        return None
    return nxt if opcode == Opcode.CHUNK else None


def _take(scan: _Scan, record: McapRecord | None, pos: int, after_dropped: bool) -> None:
    """Keep a record found between chunks."""
    if isinstance(record, Header):
        scan.header = scan.header or record
    elif isinstance(record, Schema):
        scan.schemas.setdefault(record.id, record)
    elif isinstance(record, Channel):
        scan.channels.setdefault(record.id, record)
    elif isinstance(record, Metadata):
        scan.metadata[record.name] = dict(record.metadata)
    elif isinstance(record, Attachment):
        scan.attachments[pos] = record
    elif isinstance(record, MessageIndex) and after_dropped:
        scan.index_counts[record.channel_id] = scan.index_counts.get(record.channel_id, 0) + len(
            record.records
        )
    elif isinstance(record, Message):
        raise DamageError(pos, 'a message outside any chunk (not supported)')


def _storage(path: Path) -> tuple[Path, Path]:
    """``(bag directory, MCAP file)``, also when metadata.yaml is damaged or names no file."""
    if path.is_file():
        return path.parent, path
    try:
        mcap_path = find_mcap(path)
    except BagError:
        candidates = sorted(path.glob('*.mcap')) if path.is_dir() else []
        if len(candidates) != 1:
            raise
        mcap_path = candidates[0]
    if not mcap_path.is_file():
        candidates = sorted(path.glob('*.mcap'))
        if len(candidates) != 1:
            raise BagError(f'bag {path}: storage file {mcap_path} is missing')
        mcap_path = candidates[0]
    return path, mcap_path


def _check(path: Path) -> BagInfo | str:
    """``path`` (a bag directory or MCAP file) opened, if it reads back completely and its
    summary is intact; else why not."""
    try:
        info = open_bag(path)
        for _ in read_messages(info):
            pass
    except BagError as exc:
        return str(exc)
    if info.index is not None and info.index.summary_rebuilt:
        return '; '.join(info.notes)
    return info


def _old_metadata(meta_path: Path) -> dict[str, Any]:
    try:
        return load_metadata_yaml(meta_path) if meta_path.is_file() else {}
    except BagError:
        return {}


def _declared(scan: _Scan, old: Mapping[str, Any], where: str) -> Mapping[str, Any]:
    """The old bag metadata: the MCAP rosbag2 record's if it parses, else metadata.yaml's
    (for the topics declared without messages, and their QoS)."""
    text = scan.metadata.get(ROSBAG2_RECORD, {}).get('serialized_metadata')
    if text is not None:
        try:
            return parse_serialized_metadata(text, f'{where}: MCAP record {ROSBAG2_RECORD}')
        except BagError:
            pass
    return old


class _Copy:
    """Copies the kept messages of a scan into a new writer (None: only counts them),
    registering the schema and channel of each kept message's channel once."""

    def __init__(self, scan: _Scan, writer: Writer | None) -> None:
        self.scan = scan
        self.writer = writer
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int | None] = {}
        self.kept: dict[int, int] = {}
        self.unknown: dict[int, int] = {}

    def _schema(self, schema: Schema) -> int:
        if schema.id not in self.schema_ids:
            self.schema_ids[schema.id] = (
                self.writer.register_schema(schema.name, schema.encoding, schema.data)
                if self.writer is not None
                else schema.id
            )
        return self.schema_ids[schema.id]

    def channel(self, channel_id: int) -> int | None:
        """The new id of an old channel; None if no intact record defines it (or its schema)."""
        if channel_id not in self.channel_ids:
            scan = self.scan
            channel = scan.channels.get(channel_id) or scan.summary_channels.get(channel_id)
            new_id = None
            if channel is not None:
                sid = channel.schema_id
                schema = scan.schemas.get(sid) or scan.summary_schemas.get(sid)
                if not sid or schema is not None:
                    schema_id = self._schema(schema) if schema is not None else 0
                    new_id = (
                        self.writer.register_channel(
                            channel.topic,
                            channel.message_encoding,
                            schema_id,
                            dict(channel.metadata),
                        )
                        if self.writer is not None
                        else channel.id
                    )
            self.channel_ids[channel_id] = new_id
        return self.channel_ids[channel_id]

    def messages(self) -> None:
        """Copy (or count) every message of the kept chunks, in file order."""
        for _, items, _ in self.scan.chunks:
            for item in items:
                if not isinstance(item, Message):
                    continue
                new_id = self.channel(item.channel_id)
                if new_id is None:
                    self.unknown[item.channel_id] = self.unknown.get(item.channel_id, 0) + 1
                    continue
                if self.writer is not None:
                    self.writer.add_message(
                        new_id, item.log_time, item.data, item.publish_time, item.sequence
                    )
                self.kept[item.channel_id] = self.kept.get(item.channel_id, 0) + 1

    def log_times(self) -> list[int]:
        return [
            m.log_time
            for _, items, _ in self.scan.chunks
            for m in items
            if isinstance(m, Message) and self.channel_ids.get(m.channel_id) is not None
        ]


def _topic_name(scan: _Scan, channel_id: int) -> str:
    channel = scan.channels.get(channel_id) or scan.summary_channels.get(channel_id)
    return channel.topic if channel is not None else f'(unknown channel {channel_id})'


def _topic_records(
    scan: _Scan, kept: Mapping[int, int], old: Mapping[str, Any], where: str
) -> list[TopicRecord]:
    """metadata.yaml's topics: every channel found (with the messages kept), then the topics
    the old metadata declared without any channel."""
    records: dict[str, TopicRecord] = {}
    channels = {**scan.summary_channels, **scan.channels}
    schemas = {**scan.summary_schemas, **scan.schemas}
    for channel in channels.values():
        schema = schemas.get(channel.schema_id)
        qos = channel.metadata.get('offered_qos_profiles', '')
        previous = records.get(channel.topic)
        count = kept.get(channel.id, 0) + (previous.count if previous else 0)
        records[channel.topic] = TopicRecord(
            channel.topic,
            schema.name if schema is not None else '',
            count,
            channel_qos(qos, f'{where}: topic {channel.topic}'),
            channel.metadata.get('topic_type_hash', ''),
        )
    for entry in old.get('topics_with_message_count', []):
        meta = entry['topic_metadata']
        if meta['name'] in records:
            continue
        offered: list[Qos] = channel_qos(meta.get('offered_qos_profiles', []), where)
        records[meta['name']] = TopicRecord(
            meta['name'], meta['type'], 0, offered, str(meta.get('type_description_hash', ''))
        )
    return list(records.values())


def _backup_path(mcap_path: Path, suffix: str) -> Path:
    candidate = mcap_path.with_name(f'{mcap_path.name}.{suffix}')
    n = 2
    while candidate.exists():
        candidate = mcap_path.with_name(f'{mcap_path.name}.{suffix}.{n}')
        n += 1
    return candidate


def _dropped(
    scan: _Scan, kept: Mapping[int, int], unknown: Mapping[int, int]
) -> tuple[dict[str, int], str]:
    """Messages dropped per topic, and what the numbers rest on."""
    dropped: dict[str, int] = {}

    def add(channel_id: int, count: int) -> None:
        if count > 0:
            name = _topic_name(scan, channel_id)
            dropped[name] = dropped.get(name, 0) + count

    if scan.summary_counts is not None:
        for channel_id, total in scan.summary_counts.items():
            add(channel_id, total - kept.get(channel_id, 0))
        return dropped, 'the old summary (its CRC holds)'
    for channel_id, count in {**scan.index_counts}.items():
        add(channel_id, count)
    for channel_id, count in unknown.items():
        add(channel_id, count)
    if scan.dropped_bytes and not scan.index_counts:
        basis = 'the messages of channels no intact record defines; the dropped bytes had no index'
    else:
        basis = 'the message indexes the dropped chunks left (a cut-off tail has none)'
    return dropped, basis


def _write(
    tmp: Path,
    mcap_name: str,
    scan: _Scan,
    custom: Mapping[str, str],
    old: Mapping[str, Any],
    where: str,
) -> tuple[_Copy, list[TopicRecord], str]:
    """Write the new MCAP file ``tmp`` (to be renamed ``mcap_name``) from a scan; returns the
    copy, the topics and the bag metadata's text (the MCAP rosbag2 record)."""
    compression = next((_COMPRESSION_NAMES.get(c, 'none') for _, _, c in scan.chunks), 'none')
    header = scan.header or Header('ros2', f'{OUR_LIBRARY} repair')
    with open(tmp, 'xb') as out:
        writer = new_writer(out, compression)
        writer.start(profile=header.profile or 'ros2', library=header.library)
        copy = _Copy(scan, writer)
        copy.messages()
        for name, data in scan.metadata.items():
            if name not in (ROSBAG2_RECORD, METADATA_RECORD):
                writer.add_metadata(name, data)
        if custom:
            writer.add_metadata(METADATA_RECORD, custom_record(custom))
        for record in scan.attachments.values():
            writer.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
        topics = _topic_records(scan, copy.kept, old, where)
        times = copy.log_times()
        info = bag_metadata(
            mcap_name, topics, min(times, default=0), max(times, default=0), custom
        )
        text = serialized_metadata(info)
        writer.add_metadata(ROSBAG2_RECORD, {'serialized_metadata': text})
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    return copy, topics, text


def repair_bag(path: Path | str, backup: bool = True, force: bool = False) -> RepairReport:
    """Make a bag whose writer was killed, or whose files are damaged, open again.

    A bag that reads back completely (every CRC holds, metadata.yaml agrees) is left alone
    unless ``force``; if only metadata.yaml (or counts.json) is missing or wrong, those are
    rebuilt from the MCAP file; otherwise the MCAP file is rewritten from every intact chunk
    (see the module docstring) and metadata.yaml and counts.json with it (custom_data from the
    MCAP ``formation_ctrl`` record, else the old metadata.yaml, plus ``repaired: 'true'``).
    Raises :class:`BagError` if nothing can be recovered.
    """
    path = Path(path)
    bag_dir, mcap_path = _storage(path)
    label = f'bag {path}'
    complete = is_complete(mcap_path)
    meta_path = bag_dir / 'metadata.yaml'
    mcap_check = _check(mcap_path) if complete else 'not closed cleanly'
    if isinstance(mcap_check, BagInfo) and not force and meta_path.is_file():
        try:
            intact = open_bag(bag_dir)  # its messages were read back through mcap_check
        except BagError:
            pass  # metadata.yaml is wrong: rebuilt below
        else:
            counts = {name: topic.count for name, topic in intact.topics.items()}
            chunks = len(intact.index.chunks) if intact.index is not None else 0
            return RepairReport(bag_dir, INTACT, True, intact.message_count, chunks, counts)
    old = _old_metadata(meta_path)
    with McapView(mcap_path, label) as view:
        if view.size < len(MAGIC):
            raise BagError(f'{label}: {mcap_path} holds {view.size} bytes: nothing to repair')
        scan = _scan(view)
    if not scan.chunks and scan.header is None:
        raise BagError(
            f'{label}: {mcap_path} has no readable MCAP header or chunk: nothing to repair'
        )
    record = scan.metadata.get(METADATA_RECORD)
    checked = check_custom_record(record) if record is not None else None
    if record is not None and checked is None:
        scan.damage.append(
            f'the MCAP {METADATA_RECORD} record fails its CRC: custom data from metadata.yaml'
        )
    declared = _declared(scan, old, f'{label}: {mcap_path}')
    custom = dict(checked or old.get('custom_data') or declared.get('custom_data') or {})
    damaged = not isinstance(mcap_check, BagInfo)
    if damaged:
        custom['repaired'] = 'true'
    where = f'{label}: {mcap_path}'
    if isinstance(mcap_check, BagInfo) and not force:
        copy = _Copy(scan, None)
        copy.messages()
        topics = _topic_records(scan, copy.kept, declared, where)
        start, end = mcap_check.start_ns, mcap_check.end_ns
        write_atomically(
            meta_path, metadata_yaml(bag_metadata(mcap_path.name, topics, start, end, custom))
        )
        counts = {t.name: t.count for t in topics}
        write_counts(bag_dir, counts, clean=True)
        return RepairReport(
            bag_dir, METADATA_ONLY, True, sum(counts.values()), len(scan.chunks), counts
        )

    tmp = mcap_path.with_name(mcap_path.name + '.repairing')
    tmp.unlink(missing_ok=True)
    done = False
    try:
        copy, topics, text = _write(tmp, mcap_path.name, scan, custom, declared, where)
        kept = sum(copy.kept.values())
        written = open_bag(tmp)
        if sum(1 for _ in read_messages(written)) != kept:
            raise BagError(f'{label}: the repaired file does not hold the {kept} kept messages')
        backup_path: Path | None = None
        if backup:
            suffix = 'truncated' if not complete else 'damaged' if damaged else 'orig'
            backup_path = _backup_path(mcap_path, suffix)
            os.replace(mcap_path, backup_path)
        os.replace(tmp, mcap_path)
        done = True
    finally:
        if not done:
            tmp.unlink(missing_ok=True)
    write_atomically(meta_path, metadata_yaml(text))
    counts = {t.name: t.count for t in topics}
    write_counts(bag_dir, counts, clean=not damaged)
    dropped, basis = _dropped(scan, copy.kept, copy.unknown)
    return RepairReport(
        bag_dir,
        REWRITTEN,
        complete,
        kept,
        len(scan.chunks),
        counts,
        chunks_dropped=scan.chunks_dropped,
        dropped_bytes=scan.dropped_bytes,
        dropped=dropped,
        dropped_basis=basis if dropped or scan.dropped_bytes else '',
        damage=tuple(scan.damage),
        backup=backup_path,
    )
