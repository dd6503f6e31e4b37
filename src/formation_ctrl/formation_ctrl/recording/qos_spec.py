"""QoS as a bag records it: rosbag2's ``offered_qos_profiles`` for the stack's specs (no rclpy).

The profiles themselves are never stated here: a topic of the stack offers its
:attr:`formation_ctrl.ros.interfaces.Topic.qos` (:data:`~formation_ctrl.ros.interfaces.STACK` or
:data:`~formation_ctrl.ros.interfaces.LATEST`), and a recorder records what it sees offered
(:func:`formation_ctrl.ros.qos.spec_of`). This module converts those
:class:`~formation_ctrl.ros.interfaces.QosSpec` values to and from rosbags' typed
:class:`rosbags.interfaces.Qos`, whose rosbag2 spelling (format version 9 names; version 8
numbers when reading) rosbags' ``dump_qos_v9`` and ``parse_qos`` write and read. Deadline,
lifespan and lease duration are infinite and liveliness automatic, as rclpy's defaults are.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from enum import Enum
from typing import TYPE_CHECKING, Any, TypeVar, cast

import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

from formation_ctrl.recording.errors import BagError
from formation_ctrl.ros.interfaces import QosSpec

if TYPE_CHECKING:
    from rosbags.rosbag2.metadata import QosDict

__all__ = ['as_rosbags', 'channel_qos', 'from_rosbags', 'parse_qos_profiles', 'qos_yaml']

#: rosbag2's spelling of an infinite QoS duration.
_INFINITE = QosTime(9223372036, 854775807)
E = TypeVar('E', bound=Enum)


def _member(kind: type[E], name: str) -> E:
    return kind.__members__.get(name.upper(), kind.__members__['UNKNOWN'])


def as_rosbags(spec: QosSpec) -> Qos:
    """The rosbags profile of a spec (unknown policy names become ``UNKNOWN``)."""
    return Qos(
        history=_member(QosHistory, spec.history),
        depth=int(spec.depth),
        reliability=_member(QosReliability, spec.reliability),
        durability=_member(QosDurability, spec.durability),
        deadline=_INFINITE,
        lifespan=_INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_INFINITE,
        avoid_ros_namespace_conventions=False,
    )


def from_rosbags(qos: Qos) -> QosSpec:
    """The spec of a rosbags profile (the fields a recording keeps, lower-case names)."""
    return QosSpec(
        reliability=qos.reliability.name.lower(),
        durability=qos.durability.name.lower(),
        history=qos.history.name.lower(),
        depth=int(qos.depth),
    )


def qos_yaml(profiles: Iterable[Qos]) -> str:
    """rosbag2's ``offered_qos_profiles`` string (MCAP channel metadata); '' for none."""
    items: list[QosDict] = dump_qos_v9(list(profiles))
    return yaml.safe_dump(items, sort_keys=False).strip() if items else ''


def channel_qos(text: str | Sequence[Any], where: str) -> list[Qos]:
    """Profiles from rosbag2's ``offered_qos_profiles`` (a YAML string or a loaded list).

    Raises :class:`BagError` naming ``where`` if it is not a list of complete profiles.
    """
    try:
        if isinstance(text, str):
            return list(_parse_text(text))
        return parse_qos(list(cast('Sequence[QosDict]', text)))
    except (ReaderError, KeyError, TypeError, ValueError, yaml.YAMLError) as exc:
        raise BagError(f'{where}: offered_qos_profiles is not a list of profiles: {exc}') from exc


@functools.lru_cache(maxsize=256)
def _parse_text(text: str) -> tuple[Qos, ...]:
    """Profiles of a YAML string, parsed once per distinct string (rosbags would parse it with
    ruamel.yaml in pure Python: a bag of 20 topics took 0.1 s to open)."""
    if not text:
        return ()
    return tuple(parse_qos(yaml.load(text, Loader=_LOADER)))  # noqa: S506 (a safe loader)


_LOADER: Any = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


def parse_qos_profiles(text: str | Sequence[Any], where: str) -> list[QosSpec]:
    """:func:`channel_qos` as specs."""
    return [from_rosbags(q) for q in channel_qos(text, where)]
