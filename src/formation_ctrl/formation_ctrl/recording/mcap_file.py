"""Verified reading of MCAP files: every checksum the file carries is checked (no rclpy).

The ``mcap`` library reads fast but trusts the file: it checks chunk CRCs only when asked and
only in the chunks it reads, never the summary or the data section, and its record parsers
accept short reads. This module reads a complete MCAP file (through ``mmap``) with parsers that
refuse any record that does not fit, and checks

* the data-section CRC of the DataEnd record (magic, header, chunks, message indexes, metadata
  and attachment records), once, when the file is opened;
* the summary CRC of the footer (schemas, channels, statistics, chunk and metadata indexes and
  the footer's own fields), when the file is opened;
* the CRC of each chunk's uncompressed records, each time a chunk is read (also the size its
  record states, and that its messages lie in the time range the index gives it).

MCAP writes 0 for a CRC that was not computed. This project's writer (header library
``formation_ctrl...``, :data:`OUR_LIBRARY`) computes every CRC, so in its files a stored 0 is
accepted only where the computed CRC is 0 as well (one chance in 2**32), and a chunk is never
unchecked. In files of other writers a missing CRC is read unchecked and said in
:attr:`McapIndex.notes` (rosbags' writer stores no chunk CRCs; rosbag2's MCAP plugin stores
chunk and summary CRCs but, by default, no data-section CRC, so there the records between
chunks, metadata for one, are unchecked).

A damaged summary is redundant when the data-section CRC proves the data section intact: the
index is then rebuilt from a scan of the data section and :attr:`McapIndex.notes` says so.
Every other damage raises :class:`~formation_ctrl.recording.errors.BagError` naming the file and
the record (chunk number and byte offset). Messages outside chunks are not supported (no writer
of ROS bags produces them).
"""

from __future__ import annotations

import heapq
import io
import mmap
import os
import struct
import zlib
from collections.abc import Callable, Container, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from formation_ctrl.recording.errors import BagError

__all__ = [
    'MAGIC',
    'OUR_LIBRARY',
    'ChunkRef',
    'DamageError',
    'McapIndex',
    'McapView',
    'chunk_contents',
    'is_complete',
    'load_index',
    'parse_chunk',
    'parse_record',
    'read_frame',
]

#: The 8 bytes an MCAP file starts and ends with.
MAGIC = b'\x89MCAP0\r\n'
#: Header ``library`` prefix of this project's writer, which computes every CRC.
OUR_LIBRARY = 'formation_ctrl'
_PREFIX = 9  # opcode (1 byte) + record length (8 bytes)
_FOOTER = _PREFIX + 20
_DATA_END = _PREFIX + 4
#: Largest chunk this reader decompresses [bytes] (the recorder's are 1 MiB).
MAX_CHUNK = 1 << 32
_CRC_BLOCK = 1 << 20

_PARSERS: Mapping[int, Callable[[ReadDataStream], McapRecord]] = {
    Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.CHUNK_INDEX: ChunkIndex.read,
    Opcode.DATA_END: DataEnd.read,
    Opcode.FOOTER: Footer.read,
    Opcode.HEADER: Header.read,
    Opcode.MESSAGE_INDEX: MessageIndex.read,
    Opcode.METADATA: Metadata.read,
    Opcode.METADATA_INDEX: MetadataIndex.read,
    Opcode.SCHEMA: Schema.read,
    Opcode.STATISTICS: Statistics.read,
    Opcode.SUMMARY_OFFSET: SummaryOffset.read,
}
_IN_CHUNKS = (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE)
#: Records a scan of the data section need not parse (rebuilt, never read).
_INDEXES = frozenset({Opcode.MESSAGE_INDEX})
#: A message record's fixed fields: channel id, sequence, log time, publish time.
_MESSAGE = struct.Struct('<HIQQ')
#: What a damaged record makes the mcap record parsers (and the decompressors) raise.
_PARSE_ERRORS = (
    McapError,
    struct.error,
    UnicodeDecodeError,
    ValueError,
    zstandard.ZstdError,
    RuntimeError,  # lz4.frame
    OverflowError,
    MemoryError,
)


class DamageError(Exception):
    """Internal: a record at byte ``offset`` is damaged (``what`` says how)."""

    def __init__(self, offset: int, what: str) -> None:
        super().__init__(f'byte offset {offset}: {what}')
        self.offset = offset
        self.what = what


class _Exact(ReadDataStream):
    """A record's body as a stream that refuses to read past its end (the library's stream
    returns what is left instead)."""

    def read(self, length: int) -> bytes:
        if length < 0:
            raise EndOfFile()
        data = super().read(length)
        if len(data) != length:
            raise EndOfFile()
        return data


def read_frame(buf: bytes | mmap.mmap, pos: int, end: int) -> tuple[int, int, int]:
    """``(opcode, body start, record end)`` of the record at ``pos``; it must end by ``end``."""
    if pos + _PREFIX > end:
        raise DamageError(pos, f'a record header runs past the end ({end - pos} bytes left)')
    opcode = buf[pos]
    (length,) = struct.unpack('<Q', buf[pos + 1 : pos + _PREFIX])
    if opcode == 0:
        raise DamageError(pos, 'opcode 0 is not a record')
    if length > end - pos - _PREFIX:
        raise DamageError(pos, f'a record of {length} bytes runs past the end ({end - pos} left)')
    return opcode, pos + _PREFIX, pos + _PREFIX + length


def parse_chunk(body: bytes, offset: int) -> Chunk:
    """A Chunk record from its body, every length checked (``offset``: for messages)."""
    try:
        start, end, size, crc, name_length = struct.unpack_from('<QQQII', body, 0)
        pos = 32 + name_length
        compression = body[32:pos].decode()
        (data_length,) = struct.unpack_from('<Q', body, pos)
    except (struct.error, UnicodeDecodeError) as exc:
        raise DamageError(offset, f'a chunk record that cannot be parsed ({exc})') from None
    data = body[pos + 8 : pos + 8 + data_length]
    if len(body) < 32 + name_length or len(data) != data_length:
        raise DamageError(offset, 'a chunk record whose data runs past its end')
    return Chunk(
        compression=compression,
        data=data,
        message_end_time=end,
        message_start_time=start,
        uncompressed_crc=crc,
        uncompressed_size=size,
    )


def parse_record(opcode: int, body: bytes, offset: int) -> McapRecord | None:
    """The record of ``opcode`` from its body (None: an opcode this reader does not know)."""
    if opcode == Opcode.CHUNK:
        return parse_chunk(body, offset)
    stream = _Exact(io.BytesIO(body))
    try:
        if opcode == Opcode.MESSAGE:
            return Message.read(stream, len(body))
        if opcode == Opcode.ATTACHMENT:
            record = Attachment.read(stream)
            (stored,) = struct.unpack('<I', body[-4:])
            if stored and zlib.crc32(body[:-4]) != stored:
                raise DamageError(offset, 'an attachment that fails its CRC')
            return record
        parser = _PARSERS.get(opcode)
        return parser(stream) if parser is not None else None
    except _PARSE_ERRORS as exc:
        raise DamageError(offset, f'{_kind(opcode)} that cannot be parsed ({exc})') from None


def _kind(opcode: int) -> str:
    """'a chunk record', 'a record of opcode 0x42', ..."""
    try:
        return f'a {Opcode(opcode).name.lower().replace("_", " ")} record'
    except ValueError:
        return f'a record of opcode {opcode:#04x}'


def _crcs(stored: int, computed: int) -> str:
    return f'stored {stored:#010x}, computed {computed:#010x}'


def _decompress(chunk: Chunk, offset: int) -> bytes:
    size = chunk.uncompressed_size
    if chunk.compression == '':
        return chunk.data
    if size > MAX_CHUNK:
        raise DamageError(offset, f'a chunk claiming {size} uncompressed bytes')
    try:
        if chunk.compression == 'zstd':
            data: bytes = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=size)
        elif chunk.compression == 'lz4':
            data = lz4.frame.decompress(chunk.data)
        else:
            raise DamageError(offset, f'a chunk with unknown compression {chunk.compression!r}')
    except (zstandard.ZstdError, RuntimeError, ValueError, MemoryError) as exc:
        raise DamageError(
            offset, f'a {chunk.compression} chunk that does not decompress ({exc})'
        ) from None
    if len(data) != size:
        raise DamageError(offset, f'a chunk of {len(data)} bytes claiming {size}')
    return data


def chunk_contents(chunk: Chunk, offset: int, strict: bool) -> tuple[list[McapRecord], bool]:
    """The records of a chunk and whether its CRC was checked.

    Raises :class:`DamageError` if the CRC fails, if ``strict`` (a writer that computes every CRC)
    and the CRC is missing, or if a record inside does not parse.
    """
    data = _decompress(chunk, offset)
    stored = chunk.uncompressed_crc
    computed = zlib.crc32(data)
    if stored and computed != stored:
        raise DamageError(offset, f'fails its CRC ({_crcs(stored, computed)})')
    if not stored and strict and computed:
        raise DamageError(offset, 'has no CRC although its writer computes every CRC')
    records: list[McapRecord] = []
    pos = 0
    while pos < len(data):
        try:
            opcode, body, nxt = read_frame(data, pos, len(data))
        except DamageError as exc:
            raise DamageError(offset, f'holds {exc.what} at byte {pos} of its records') from None
        if opcode == Opcode.MESSAGE:
            if nxt - body < _MESSAGE.size:
                raise DamageError(offset, f'holds a message record of {nxt - body} bytes')
            channel_id, sequence, log_time, publish_time = _MESSAGE.unpack_from(data, body)
            payload = data[body + _MESSAGE.size : nxt]
            records.append(Message(channel_id, log_time, payload, publish_time, sequence))
        elif opcode in _IN_CHUNKS:
            record = parse_record(opcode, data[body:nxt], offset)
            if record is not None:
                records.append(record)
        elif opcode < 0x80:
            raise DamageError(offset, f'holds {_kind(opcode)}')
        pos = nxt
    return records, bool(stored) or strict


@dataclass(frozen=True)
class ChunkRef:
    """A chunk of the data section: ``number`` (0-based, file order), record ``offset`` and
    ``end`` [bytes], log-time range ``[start_ns, end_ns]``, and the channels it holds (empty:
    not known)."""

    number: int
    offset: int
    end: int
    start_ns: int
    end_ns: int
    channel_ids: frozenset[int] = frozenset()


@dataclass(frozen=True)
class McapIndex:
    """What a complete MCAP file holds, verified (see the module docstring).

    ``summary_rebuilt``: the summary was damaged and the index comes from a scan of the intact
    data section (said in ``notes``).
    """

    path: Path
    profile: str
    library: str
    schemas: Mapping[int, Schema]
    channels: Mapping[int, Channel]
    chunks: tuple[ChunkRef, ...]
    channel_counts: Mapping[int, int]
    message_count: int
    start_ns: int
    end_ns: int
    metadata: Mapping[str, Mapping[str, str]]
    data_crc_checked: bool
    notes: tuple[str, ...] = ()
    summary_rebuilt: bool = False

    @property
    def strict(self) -> bool:
        """True for this project's writer, which computes every CRC."""
        return self.library.startswith(OUR_LIBRARY)

    def chunk_name(self, ref: ChunkRef) -> str:
        return f'chunk {ref.number + 1} of {len(self.chunks)}'


def is_complete(path: Path) -> bool:
    """True if the file ends with a footer record and the closing magic."""
    with open(path, 'rb') as f:
        size = f.seek(0, os.SEEK_END)
        if size < 2 * len(MAGIC) + _FOOTER:
            return False
        f.seek(size - len(MAGIC) - _FOOTER)
        tail = f.read(_FOOTER + len(MAGIC))
    return (
        tail[-len(MAGIC) :] == MAGIC
        and tail[0] == Opcode.FOOTER
        and struct.unpack('<Q', tail[1:_PREFIX])[0] == 20
    )


class McapView:
    """A read-only ``mmap`` of an MCAP file (a context manager); ``label`` starts messages."""

    def __init__(self, path: Path, label: str) -> None:
        self.path = path
        self.label = label
        try:
            with open(path, 'rb') as f:
                self.size = os.fstat(f.fileno()).st_size
                self.buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if self.size else None
        except (OSError, ValueError) as exc:
            raise BagError(f'{label}: cannot read {path}: {exc}') from exc

    def __enter__(self) -> McapView:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.buf is not None:
            self.buf.close()

    def data(self) -> mmap.mmap:
        if self.buf is None:
            raise BagError(f'{self.label}: {self.path} is empty')
        return self.buf

    def error(self, damage: DamageError, what: str = '') -> BagError:
        """The BagError of a damaged record: names the file, the record and the remedy."""
        where = (
            f'{what} at byte offset {damage.offset}' if what else f'byte offset {damage.offset}'
        )
        return BagError(
            f'{self.label}: {self.path} is damaged: {where}: {damage.what}; '
            'scripts/bag_repair.sh keeps every intact chunk'
        )

    def crc(self, start: int, end: int) -> int:
        buf = self.data()
        value = 0
        for pos in range(start, end, _CRC_BLOCK):
            value = zlib.crc32(buf[pos : min(end, pos + _CRC_BLOCK)], value)
        return value

    def record(
        self, pos: int, end: int, skip: Container[int] = ()
    ) -> tuple[int, McapRecord | None, int]:
        """``(opcode, record, record end)`` at ``pos`` (raises :class:`DamageError`); a record
        whose opcode is in ``skip`` is framed but not parsed (None)."""
        buf = self.data()
        opcode, body, nxt = read_frame(buf, pos, end)
        if opcode in skip:
            return opcode, None, nxt
        return opcode, parse_record(opcode, buf[body:nxt], pos), nxt


@dataclass
class _Scan:
    """An index rebuilt from the data section."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunks: list[ChunkRef] = field(default_factory=list)
    counts: dict[int, int] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None


def _scan_data(view: McapView, end: int, strict: bool) -> _Scan:
    """Index the data section ``[8, end)`` record by record (every chunk read and checked)."""
    scan = _Scan()
    pos = len(MAGIC)
    while pos < end:
        opcode, record, nxt = view.record(pos, end, _INDEXES)
        if isinstance(record, Chunk):
            items, _ = chunk_contents(record, pos, strict)
            times = []
            ids = set()
            for item in items:
                if isinstance(item, Schema):
                    scan.schemas[item.id] = item
                elif isinstance(item, Channel):
                    scan.channels[item.id] = item
                elif isinstance(item, Message):
                    times.append(item.log_time)
                    ids.add(item.channel_id)
                    scan.counts[item.channel_id] = scan.counts.get(item.channel_id, 0) + 1
            if times:
                ref = ChunkRef(len(scan.chunks), pos, nxt, min(times), max(times), frozenset(ids))
                scan.chunks.append(ref)
                scan.start_ns = min(ref.start_ns, scan.start_ns or ref.start_ns)
                scan.end_ns = max(ref.end_ns, scan.end_ns or ref.end_ns)
        elif isinstance(record, Schema):
            scan.schemas[record.id] = record
        elif isinstance(record, Channel):
            scan.channels[record.id] = record
        elif isinstance(record, Metadata):
            scan.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Message):
            raise DamageError(pos, 'a message outside any chunk (not supported)')
        elif opcode == Opcode.DATA_END:
            break
        pos = nxt
    return scan


def _find_data_end(view: McapView, end: int) -> int:
    """Offset of the DataEnd record, found by walking the records from the header."""
    pos = len(MAGIC)
    buf = view.data()
    while pos < end:
        opcode, _, nxt = read_frame(buf, pos, end)
        if opcode == Opcode.DATA_END:
            return pos
        pos = nxt
    raise DamageError(end, 'no DataEnd record ends the data section')


def _check_chunk(view: McapView, pos: int, end: int, strict: bool) -> int:
    """Check the chunk record at ``pos`` in full, its header fields too; returns its end."""
    _, record, nxt = view.record(pos, end)
    if not isinstance(record, Chunk):
        raise DamageError(pos, 'the index points to a record that is not a chunk')
    items, _ = chunk_contents(record, pos, strict)
    times = [m.log_time for m in items if isinstance(m, Message)]
    span = (record.message_start_time, record.message_end_time)
    if times and span != (min(times), max(times)):
        raise DamageError(pos, f'its header gives the log times {span}, its messages differ')
    if not record.compression and record.uncompressed_size != len(record.data):
        raise DamageError(pos, f'its header gives {record.uncompressed_size} bytes of records')
    return nxt


def _locate_damage(
    view: McapView, end: int, strict: bool, indexes: Iterable[ChunkIndex]
) -> BagError:
    """The first damaged record of a data section whose CRC failed: the chunks the (verified)
    summary lists first, then every record from the header on."""
    ordered = sorted(indexes, key=lambda c: c.chunk_start_offset)
    for number, index in enumerate(ordered):
        offset = index.chunk_start_offset
        try:
            if _check_chunk(view, offset, end, strict) != offset + index.chunk_length:
                raise DamageError(offset, 'its length disagrees with the chunk index')
        except DamageError as exc:
            return view.error(exc, f'chunk {number + 1} of {len(ordered)}')
    pos = len(MAGIC)
    number = 0
    while pos < end:
        opcode = 0
        try:
            opcode, _, nxt = read_frame(view.data(), pos, end)
            if opcode == Opcode.CHUNK:
                number += 1
                _check_chunk(view, pos, end, strict)
            else:
                view.record(pos, end, _INDEXES)
        except DamageError as exc:
            name = f'chunk {number} (counted from the start)' if opcode == Opcode.CHUNK else ''
            return view.error(exc, name)
        pos = nxt
    return BagError(
        f'{view.label}: {view.path} is damaged: its data section fails its CRC although every '
        'chunk holds its own: a record between the chunks (header, message index, metadata or '
        'attachment) was changed; scripts/bag_repair.sh --force rewrites the file'
    )


def _summary(view: McapView, start: int, end: int) -> dict[str, Any]:
    """The records of a summary section ``[start, end)`` by kind (raises :class:`DamageError`)."""
    out: dict[str, Any] = {'schemas': {}, 'channels': {}, 'chunks': [], 'metadata': []}
    pos = start
    while pos < end:
        _, record, pos = view.record(pos, end)
        if isinstance(record, Schema):
            out['schemas'][record.id] = record
        elif isinstance(record, Channel):
            out['channels'][record.id] = record
        elif isinstance(record, Statistics):
            out['statistics'] = record
        elif isinstance(record, ChunkIndex):
            out['chunks'].append(record)
        elif isinstance(record, MetadataIndex):
            out['metadata'].append(record)
    return out


def load_index(path: Path, label: str) -> McapIndex:
    """Open and verify a complete MCAP file (see the module docstring)."""
    with McapView(path, label) as view:
        try:
            return _load(view)
        except DamageError as exc:
            raise view.error(exc) from None


def _load(view: McapView) -> McapIndex:
    buf = view.data()
    size = view.size
    if size < 2 * len(MAGIC) + _FOOTER + _DATA_END or buf[-len(MAGIC) :] != MAGIC:
        raise DamageError(size, 'the file does not end with a footer and the MCAP magic')
    if buf[: len(MAGIC)] != MAGIC:
        raise DamageError(0, 'the file does not start with the MCAP magic')
    footer_at = size - len(MAGIC) - _FOOTER
    _, footer, _ = view.record(footer_at, size - len(MAGIC))
    _, header, _ = view.record(len(MAGIC), footer_at)
    if not isinstance(footer, Footer) or not isinstance(header, Header):
        raise DamageError(len(MAGIC), 'no header record after the magic')
    strict = header.library.startswith(OUR_LIBRARY)
    notes: list[str] = []

    summary_start = footer.summary_start or footer_at
    problem = ''
    if not len(MAGIC) + _DATA_END <= summary_start <= footer_at:
        problem = f'the footer places the summary at byte {footer.summary_start}'
    else:
        computed = view.crc(summary_start, footer_at + _PREFIX + 16)
        stored = footer.summary_crc
        if stored and computed != stored:
            problem = f'the summary fails its CRC ({_crcs(stored, computed)})'
        elif not stored and strict and computed:
            problem = 'the summary has no CRC although its writer computes every CRC'
        elif not stored:
            notes.append('the summary carries no CRC: its indexes are not checked')
    parts: dict[str, Any] = {}
    if not problem and footer.summary_start:
        try:
            parts = _summary(view, summary_start, footer_at)
        except DamageError as exc:
            problem = f'the summary does not parse ({exc})'
        if not problem and 'statistics' not in parts:
            problem = 'the summary has no statistics record'
    data_end = summary_start - _DATA_END
    if problem or buf[data_end] != Opcode.DATA_END:
        data_end = _find_data_end(view, summary_start if not problem else footer_at)
    _, data_end_record, _ = view.record(data_end, footer_at)
    if not isinstance(data_end_record, DataEnd):
        raise DamageError(data_end, 'no DataEnd record before the summary')
    stored = data_end_record.data_section_crc
    data_checked = bool(stored)
    if stored:
        computed = view.crc(0, data_end)
        if computed != stored:
            verified = parts.get('chunks', []) if not problem else []
            raise _locate_damage(view, data_end, strict, verified)
    else:
        notes.append(
            'no data-section CRC: the records between chunks (metadata, message indexes) are '
            'not checked'
        )
    if problem and not data_checked:
        raise DamageError(summary_start, f'{problem}; no data-section CRC proves the data intact')
    if problem or not footer.summary_start:
        if problem:
            notes.append(f'{problem}: the index was rebuilt from the intact data section')
        scan = _scan_data(view, data_end, strict)
        return _from_scan(view, header, scan, data_checked, notes, bool(problem))
    return _from_summary(view, header, parts, data_end, data_checked, notes)


def _stored_chunk_crc(view: McapView, offset: int) -> int:
    """The CRC a chunk record at ``offset`` stores (0: none)."""
    field_at = offset + _PREFIX + 24
    (crc,) = struct.unpack('<I', view.data()[field_at : field_at + 4])
    return int(crc)


def _from_scan(
    view: McapView,
    header: Header,
    scan: _Scan,
    data_checked: bool,
    notes: list[str],
    rebuilt: bool,
) -> McapIndex:
    return McapIndex(
        path=view.path,
        profile=header.profile,
        library=header.library,
        schemas=scan.schemas,
        channels=scan.channels,
        chunks=tuple(scan.chunks),
        channel_counts=scan.counts,
        message_count=sum(scan.counts.values()),
        start_ns=scan.start_ns or 0,
        end_ns=scan.end_ns or 0,
        metadata=scan.metadata,
        data_crc_checked=data_checked,
        notes=tuple(notes),
        summary_rebuilt=rebuilt,
    )


def _from_summary(
    view: McapView,
    header: Header,
    parts: dict[str, Any],
    data_end: int,
    data_checked: bool,
    notes: list[str],
) -> McapIndex:
    stats: Statistics = parts['statistics']
    channels: dict[int, Channel] = parts['channels']
    schemas: dict[int, Schema] = parts['schemas']
    for channel in channels.values():
        if channel.schema_id and channel.schema_id not in schemas:
            raise DamageError(data_end, f'channel {channel.topic} names a missing schema')
    indexes = sorted(parts['chunks'], key=lambda c: c.chunk_start_offset)
    refs = []
    for number, index in enumerate(indexes):
        offset = index.chunk_start_offset
        end = offset + index.chunk_length
        if not len(MAGIC) <= offset < end <= data_end:
            raise DamageError(offset, f'chunk index {number + 1} points outside the data section')
        unknown = set(index.message_index_offsets) - set(channels)
        if unknown:
            raise DamageError(offset, f'chunk index {number + 1} names unknown channels {unknown}')
        refs.append(
            ChunkRef(
                number,
                offset,
                end,
                index.message_start_time,
                index.message_end_time,
                frozenset(index.message_index_offsets),
            )
        )
    unchecked = sum(1 for ref in refs if not _stored_chunk_crc(view, ref.offset))
    if unchecked and not header.library.startswith(OUR_LIBRARY):
        notes.append(
            f'{unchecked} of {len(refs)} chunks carry no CRC (writer {header.library!r}): '
            'their messages are read unchecked'
        )
    metadata: dict[str, dict[str, str]] = {}
    for entry in parts['metadata']:
        if not len(MAGIC) <= entry.offset < data_end:
            raise DamageError(entry.offset, f'metadata index {entry.name!r} points outside')
        opcode, record, _ = view.record(entry.offset, data_end)
        if not isinstance(record, Metadata) or record.name != entry.name:
            raise DamageError(entry.offset, f'metadata index {entry.name!r} points elsewhere')
        metadata[record.name] = dict(record.metadata)
    return McapIndex(
        path=view.path,
        profile=header.profile,
        library=header.library,
        schemas=schemas,
        channels=channels,
        chunks=tuple(refs),
        channel_counts=dict(stats.channel_message_counts),
        message_count=stats.message_count,
        start_ns=stats.message_start_time,
        end_ns=stats.message_end_time,
        metadata=metadata,
        data_crc_checked=data_checked,
        notes=tuple(notes),
    )


def iter_messages(
    index: McapIndex,
    label: str,
    topics: Iterable[str] | None = None,
    start_ns: int | None = None,
    end_ns: int | None = None,
) -> Iterator[tuple[Channel, Message]]:
    """The messages of a verified file in log-time order (ties in file order), optionally only
    ``topics`` and log times in ``[start_ns, end_ns)``; every chunk's CRC is checked as it is
    read (a damaged chunk raises :class:`BagError` naming it)."""
    wanted = None if topics is None else set(topics)
    ids = {i for i, c in index.channels.items() if wanted is None or c.topic in wanted}
    heap: list[tuple[int, int, int, Any]] = []
    for ref in index.chunks:
        if start_ns is not None and ref.end_ns < start_ns:
            continue
        if end_ns is not None and ref.start_ns >= end_ns:
            continue
        if ref.channel_ids and not ref.channel_ids & ids:
            continue
        heap.append((ref.start_ns, ref.offset, -1, ref))
    heapq.heapify(heap)
    with McapView(index.path, label) as view:
        while heap:
            _, offset, position, item = heapq.heappop(heap)
            if position >= 0:
                yield index.channels[item.channel_id], item
                continue
            try:
                for number, message in enumerate(_chunk_messages(view, index, item)):
                    if message.channel_id not in ids:
                        continue
                    if start_ns is not None and message.log_time < start_ns:
                        continue
                    if end_ns is not None and message.log_time >= end_ns:
                        continue
                    heapq.heappush(heap, (message.log_time, offset, number, message))
            except DamageError as exc:
                raise view.error(exc, index.chunk_name(item)) from None


def _chunk_messages(view: McapView, index: McapIndex, ref: ChunkRef) -> list[Message]:
    opcode, record, _ = view.record(ref.offset, ref.end)
    if not isinstance(record, Chunk):
        raise DamageError(ref.offset, 'the index points to a record that is not a chunk')
    items, _ = chunk_contents(record, ref.offset, index.strict)
    messages = [m for m in items if isinstance(m, Message)]
    for message in messages:
        if message.channel_id not in index.channels:
            raise DamageError(ref.offset, f'a message of unknown channel {message.channel_id}')
        if not ref.start_ns <= message.log_time <= ref.end_ns:
            raise DamageError(ref.offset, 'a message outside the time range the index gives')
    return messages
