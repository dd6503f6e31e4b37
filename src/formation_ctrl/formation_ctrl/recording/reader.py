"""Reading a complete bag: its summary, its messages in log-time order, decoded (no rclpy).

Every read is verified by :mod:`.mcap_file`: the data-section and summary CRCs when the bag is
opened, each chunk's CRC when its messages are read, so a damaged byte anywhere a message
depends on raises :class:`~formation_ctrl.recording.errors.BagError` naming the file and the
chunk (number and byte offset), never a traceback and never a changed or missing message. A
summary that is damaged while the data section is proven intact is rebuilt in memory, and
:attr:`BagInfo.notes` says so (``scripts/bag_repair.sh --force`` rewrites the file).

metadata.yaml is read strictly (UTF-8, YAML, the rosbag2 shape) and must agree with the MCAP
file: message counts per topic with the MCAP summary, custom data with the ``formation_ctrl``
record, and both with the MCAP ``rosbag2`` record; a damaged or stale metadata.yaml is a
:class:`BagError` naming it. A bag whose writer was killed has no footer: every function here
then raises a :class:`BagError` saying "run scripts/bag_repair.sh".
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from formation_ctrl.core.errors import shorten
from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.mcap_file import McapIndex, is_complete, iter_messages, load_index
from formation_ctrl.recording.qos_spec import parse_qos_profiles
from formation_ctrl.recording.writer import METADATA_RECORD, ROSBAG2_RECORD, check_custom_record
from formation_ctrl.ros.interfaces import QosSpec

__all__ = [
    'BagInfo',
    'BagMessage',
    'BagTopic',
    'MessageDecoder',
    'check_bag_metadata',
    'find_mcap',
    'is_complete',
    'load_metadata_yaml',
    'open_bag',
    'parse_serialized_metadata',
    'read_messages',
]

#: Largest metadata.yaml read [bytes] (a recorder's is a few kB plus the scenario text).
MAX_METADATA = 16 << 20
#: Custom-data key only metadata.yaml of a bag repaired by an older version carries.
_REPAIRED = 'repaired'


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
    """What a complete bag holds. ``start_ns``/``end_ns``: first and last log time [ns].

    ``notes``: what the checks found worth saying (a summary rebuilt, CRCs another writer did
    not compute); ``index``: the verified MCAP index :func:`read_messages` reads through.
    """

    path: Path
    mcap_path: Path
    topics: Mapping[str, BagTopic]
    custom_data: Mapping[str, str]
    start_ns: int
    end_ns: int
    message_count: int
    metadata: Mapping[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    index: McapIndex | None = field(default=None, repr=False, compare=False)


def _keyed(where: str, key: str, problem: str) -> BagError:
    return BagError(f'{where}: {key} {problem}')


def _is_count(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def check_bag_metadata(info: object, where: str) -> dict[str, Any]:
    """``info`` if it has the rosbag2 bag-metadata shape this package reads, else a
    :class:`BagError` naming ``where`` and the key (the mapping inside metadata.yaml's
    ``rosbag2_bagfile_information``, or the MCAP ``rosbag2`` record)."""
    if not isinstance(info, dict):
        raise BagError(f'{where}: the bag metadata is not a mapping but {shorten(info)}')
    paths = info.get('relative_file_paths')
    if not isinstance(paths, list) or not paths or not all(isinstance(p, str) for p in paths):
        raise _keyed(
            where, 'relative_file_paths', f'is not a list of file names: {shorten(paths)}'
        )
    if not _is_count(info.get('message_count')):
        raise _keyed(
            where, 'message_count', f'is not a count: {shorten(info.get("message_count"))}'
        )
    topics = info.get('topics_with_message_count', [])
    if not isinstance(topics, list):
        raise _keyed(where, 'topics_with_message_count', 'is not a list')
    for n, entry in enumerate(topics):
        key = f'topics_with_message_count[{n}]'
        meta = entry.get('topic_metadata') if isinstance(entry, dict) else None
        if not isinstance(meta, dict):
            raise _keyed(where, key, f'has no topic_metadata mapping: {shorten(entry)}')
        for name in ('name', 'type'):
            if not isinstance(meta.get(name), str):
                raise _keyed(where, f'{key}.topic_metadata.{name}', 'is not a string')
        if not _is_count(entry.get('message_count')):
            raise _keyed(where, f'{key}.message_count', 'is not a count')
    custom = info.get('custom_data')
    if custom is not None and not (
        isinstance(custom, dict)
        and all(isinstance(k, str) and isinstance(v, str) for k, v in custom.items())
    ):
        raise _keyed(where, 'custom_data', 'is not a mapping of strings to strings')
    return info


#: PyYAML's safe loader, in C when libyaml is there (tenfold faster).
_LOADER: Any = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def _parse_yaml(text: str, where: str) -> Any:
    """The YAML document ``text``, parsed once per distinct text (a bag's two copies of its
    metadata are read each time it is opened): shared, so never modified by its readers."""
    parsed = _cached_yaml(text)
    if isinstance(parsed, yaml.YAMLError | RecursionError):
        raise BagError(f'{where}: not valid YAML: {shorten(str(parsed), 200)}')
    return parsed


@functools.lru_cache(maxsize=32)
def _cached_yaml(text: str) -> Any:
    try:
        return yaml.load(text, Loader=_LOADER)  # noqa: S506 (a safe loader)
    except (yaml.YAMLError, RecursionError) as exc:
        return exc


def load_metadata_yaml(path: Path) -> dict[str, Any]:
    """The bag metadata of a metadata.yaml (the mapping under ``rosbag2_bagfile_information``).

    Raises :class:`BagError` naming the file if it cannot be read, is not UTF-8 or YAML, or
    does not have the rosbag2 shape.
    """
    try:
        with open(path, 'rb') as f:
            raw = f.read(MAX_METADATA + 1)
    except OSError as exc:
        raise BagError(f'{path}: cannot read: {exc}') from exc
    if len(raw) > MAX_METADATA:
        raise BagError(f'{path}: larger than {MAX_METADATA} bytes: not a bag metadata file')
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise BagError(f'{path}: not UTF-8 (byte {exc.start}): damaged?') from None
    doc = _parse_yaml(text, str(path))
    if not isinstance(doc, dict) or 'rosbag2_bagfile_information' not in doc:
        raise BagError(f'{path}: no rosbag2_bagfile_information mapping: not rosbag2 metadata')
    return check_bag_metadata(doc['rosbag2_bagfile_information'], str(path))


def parse_serialized_metadata(text: str, where: str) -> dict[str, Any]:
    """The bag metadata of an MCAP ``rosbag2`` record's ``serialized_metadata``: the mapping
    itself, as rosbag2 writes it (older bags of this package wrapped it in
    ``rosbag2_bagfile_information:``, which is accepted)."""
    doc = _parse_yaml(text, where)
    if isinstance(doc, dict) and 'version' not in doc and 'rosbag2_bagfile_information' in doc:
        doc = doc['rosbag2_bagfile_information']
    return check_bag_metadata(doc, where)


def _bag_files(path: Path) -> tuple[Path, dict[str, Any]]:
    """``(MCAP file, metadata.yaml's bag metadata or {})`` of a bag directory or MCAP file."""
    if path.is_file():
        return path, {}
    if not path.is_dir():
        raise BagError(f'no bag at {path}: neither a directory nor an MCAP file')
    meta = path / 'metadata.yaml'
    if meta.is_file():
        metadata = load_metadata_yaml(meta)
        names = metadata['relative_file_paths']
        if len(names) != 1:
            raise BagError(f'{meta} lists {len(names)} storage files; only one is supported')
        return path / Path(names[0]).name, metadata
    candidates = sorted(path.glob('*.mcap'))
    if len(candidates) != 1:
        raise BagError(f'{path} has no metadata.yaml and {len(candidates)} MCAP files')
    return candidates[0], {}


def find_mcap(path: Path) -> Path:
    """The MCAP file of a bag: ``path`` itself, the file metadata.yaml names, or the only
    ``*.mcap`` in the directory."""
    return _bag_files(Path(path))[0]


def _not_closed(path: Path) -> BagError:
    return BagError(
        f'bag {path} was not closed cleanly (recorder killed?): run scripts/bag_repair.sh {path}'
    )


class _Counts(NamedTuple):
    """What metadata.yaml, the rosbag2 record and the MCAP summary must agree on."""

    message_count: int
    topics: Mapping[str, int]


def _counts_of(info: Mapping[str, Any]) -> _Counts:
    topics = {
        e['topic_metadata']['name']: e['message_count']
        for e in info.get('topics_with_message_count', [])
        if e['message_count']
    }
    return _Counts(info['message_count'], topics)


def _without_repaired(custom: Mapping[str, str] | None) -> dict[str, str]:
    return {k: v for k, v in (custom or {}).items() if k != _REPAIRED}


def _agree(label: str, what: str, found: object, expected: object, source: str) -> None:
    if found != expected:
        raise BagError(
            f'{label}: {what} disagrees with {source} ({shorten(found, 200)} != '
            f'{shorten(expected, 200)}): damaged or stale; scripts/bag_repair.sh --force '
            'rewrites the bag from its MCAP file'
        )


def _cross_check(
    label: str,
    index: McapIndex,
    sources: Mapping[str, Mapping[str, Any]],
    custom_record: Mapping[str, str] | None,
) -> None:
    """Every metadata source agrees with the MCAP summary (counts) and the custom-data record."""
    by_topic: dict[str, int] = {}
    for channel_id, count in index.channel_counts.items():
        channel = index.channels.get(channel_id)
        if channel is not None and count:
            by_topic[channel.topic] = by_topic.get(channel.topic, 0) + count
    summary = _Counts(index.message_count, by_topic)
    for what, info in sources.items():
        _agree(
            label, f'the message counts of {what}', _counts_of(info), summary, 'the MCAP summary'
        )
        if custom_record is not None:
            _agree(
                label,
                f'the custom data of {what}',
                _without_repaired(info.get('custom_data')),
                _without_repaired(custom_record),
                f'the MCAP {METADATA_RECORD} record',
            )


def open_bag(path: Path | str) -> BagInfo:
    """Read and verify the summary of a complete bag (a rosbag2 directory or an MCAP file).

    Raises :class:`BagError` naming the bag if it is missing, not closed (then suggesting
    scripts/bag_repair.sh), damaged (naming the file and the record) or not a rosbag2/MCAP
    bag.
    """
    path = Path(path)
    mcap_path, metadata = _bag_files(path)
    label = f'bag {path}'
    if not mcap_path.is_file():
        raise BagError(f'{label}: storage file {mcap_path} is missing')
    if not is_complete(mcap_path) or (path.is_dir() and not metadata):
        raise _not_closed(path)
    index = load_index(mcap_path, label)
    sources: dict[str, Mapping[str, Any]] = {}
    if metadata:
        sources[str(path / 'metadata.yaml')] = metadata
    rosbag2 = index.metadata.get(ROSBAG2_RECORD, {}).get('serialized_metadata')
    if rosbag2 is not None:
        where = f'{mcap_path}: MCAP record {ROSBAG2_RECORD}'
        sources[where] = parse_serialized_metadata(rosbag2, where)
    custom_record = None
    if METADATA_RECORD in index.metadata:
        custom_record = check_custom_record(index.metadata[METADATA_RECORD])
        if custom_record is None:
            raise BagError(
                f'{label}: {mcap_path} is damaged: the MCAP {METADATA_RECORD} record fails its '
                'CRC; scripts/bag_repair.sh --force rewrites it from metadata.yaml'
            )
    _cross_check(label, index, sources, custom_record)
    described = next(iter(sources.values()), {})

    topics: dict[str, BagTopic] = {}
    for channel in index.channels.values():
        schema = index.schemas.get(channel.schema_id)
        qos = channel.metadata.get('offered_qos_profiles', '')
        topics[channel.topic] = BagTopic(
            channel.topic,
            schema.name if schema is not None else '',
            index.channel_counts.get(channel.id, 0),
            tuple(parse_qos_profiles(qos, f'{label}: topic {channel.topic}')),
            schema.data.decode(errors='replace') if schema is not None else '',
        )
    for entry in described.get('topics_with_message_count', []):
        meta = entry['topic_metadata']
        if meta['name'] not in topics:
            qos = meta.get('offered_qos_profiles', [])
            topics[meta['name']] = BagTopic(
                meta['name'],
                meta['type'],
                0,
                tuple(parse_qos_profiles(qos, f'{label}: topic {meta["name"]}')),
                '',
            )
    if custom_record is not None:
        custom = dict(custom_record)
    else:
        custom = dict(described.get('custom_data') or {})
    if _REPAIRED in (metadata.get('custom_data') or {}):
        custom[_REPAIRED] = metadata['custom_data'][_REPAIRED]
    return BagInfo(
        path=path,
        mcap_path=mcap_path,
        topics=topics,
        custom_data=custom,
        start_ns=index.start_ns if index.message_count else 0,
        end_ns=index.end_ns if index.message_count else 0,
        message_count=index.message_count,
        metadata=metadata,
        notes=index.notes,
        index=index,
    )


def read_messages(
    bag: BagInfo | Path | str,
    topics: Iterable[str] | None = None,
    start_ns: int | None = None,
    end_ns: int | None = None,
) -> Iterator[BagMessage]:
    """The messages of a complete bag in log-time order (ties in the order they were written),
    optionally only ``topics`` and log times in ``[start_ns, end_ns)``.

    Each chunk's CRC is checked as it is read: a damaged chunk raises :class:`BagError` naming
    it, after the messages before it in log-time order.
    """
    info = bag if isinstance(bag, BagInfo) else open_bag(bag)
    index = info.index or load_index(info.mcap_path, f'bag {info.path}')
    for channel, message in iter_messages(index, f'bag {info.path}', topics, start_ns, end_ns):
        schema = index.schemas.get(channel.schema_id)
        yield BagMessage(
            channel.topic,
            schema.name if schema is not None else '',
            message.log_time,
            message.publish_time,
            message.data,
        )


#: What rosbags' CDR deserializer raises on bytes that do not fit the type.
_DECODE_ERRORS = (SerdeError, struct.error, IndexError, ValueError, KeyError, TypeError)


@functools.lru_cache(maxsize=16)
def _typestore(definitions: tuple[tuple[str, str], ...]) -> Typestore | str:
    """A typestore of ``(type name, ros2msg definition)`` pairs, built once per distinct set
    (rosbags generates and compiles code for each type: the costly part of decoding a bag);
    what is wrong with a definition if one does not parse."""
    store: Typestore = get_typestore(Stores.EMPTY)
    for type_name, definition in definitions:
        if type_name in store.fielddefs:
            continue
        try:
            types = get_types_from_msg(definition, type_name)
            store.register({k: v for k, v in types.items() if k not in store.fielddefs})
        except TypesysError as exc:
            return f'cannot parse the definition of {type_name}: {exc}'
    return store


class MessageDecoder:
    """Deserializes the CDR messages of a bag with the definitions stored in the bag."""

    def __init__(self, info: BagInfo) -> None:
        self._path = info.path
        definitions = sorted(
            {(t.type_name, t.definition) for t in info.topics.values() if t.definition}
        )
        store = _typestore(tuple(definitions))
        if isinstance(store, str):
            raise BagError(f'bag {info.path}: {store}')
        self._store = store

    def decode(self, data: bytes, type_name: str) -> Any:
        """The message as a rosbags dataclass (field names as in the .msg file)."""
        try:
            return self._store.deserialize_cdr(data, type_name)
        except _DECODE_ERRORS as exc:
            raise BagError(
                f'bag {self._path}: a {type_name} message of {len(data)} bytes does not decode '
                f'with the definition stored in the bag: {shorten(str(exc), 200)}'
            ) from exc
