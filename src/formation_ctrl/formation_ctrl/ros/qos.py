"""rclpy QoS profiles of the stack, built from the one table in :mod:`.interfaces`.

Nothing here states a number: every profile is :func:`profile` of a
:class:`~formation_ctrl.ros.interfaces.QosSpec`, and :func:`spec_of` is its inverse (what a
recorder writes into a bag for the profiles it saw offered).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .interfaces import LATEST, STACK, QosSpec, Topic

__all__ = ['CLOCK_QOS', 'LATCHED_QOS', 'LATEST_QOS', 'STACK_QOS', 'profile', 'spec_of']

_RELIABILITY = {
    'reliable': ReliabilityPolicy.RELIABLE,
    'best_effort': ReliabilityPolicy.BEST_EFFORT,
    'system_default': ReliabilityPolicy.SYSTEM_DEFAULT,
}
_DURABILITY = {
    'transient_local': DurabilityPolicy.TRANSIENT_LOCAL,
    'volatile': DurabilityPolicy.VOLATILE,
    'system_default': DurabilityPolicy.SYSTEM_DEFAULT,
}
_HISTORY = {
    'keep_last': HistoryPolicy.KEEP_LAST,
    'keep_all': HistoryPolicy.KEEP_ALL,
    'system_default': HistoryPolicy.SYSTEM_DEFAULT,
}


def profile(spec: QosSpec | Topic) -> QoSProfile:
    """The rclpy profile of a spec (or of a topic's spec)."""
    s = spec.qos if isinstance(spec, Topic) else spec
    return QoSProfile(
        history=_HISTORY[s.history],
        depth=max(int(s.depth), 1) if s.history == 'keep_last' else max(int(s.depth), 0),
        reliability=_RELIABILITY[s.reliability],
        durability=_DURABILITY[s.durability],
    )


def _name(table: dict[str, object], value: object, default: str) -> str:
    for key, policy in table.items():
        if policy == value:
            return key
    return default


def spec_of(qos: QoSProfile) -> QosSpec:
    """The :class:`QosSpec` of an rclpy profile (unknown policies read as system_default)."""
    return QosSpec(
        reliability=_name(dict(_RELIABILITY), qos.reliability, 'system_default'),
        durability=_name(dict(_DURABILITY), qos.durability, 'system_default'),
        history=_name(dict(_HISTORY), qos.history, 'system_default'),
        depth=int(qos.depth),
    )


#: Every stack topic (see interfaces.STACK).
STACK_QOS = profile(STACK)
#: The newest sample only (see interfaces.LATEST). One profile, three uses, named for the
#: call sites: /clock, real-time inputs, one-shot state.
LATEST_QOS = profile(LATEST)
CLOCK_QOS = LATEST_QOS
LATCHED_QOS = LATEST_QOS
