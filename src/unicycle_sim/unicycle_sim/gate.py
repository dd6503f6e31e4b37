"""The simulator's start-up gate, without ROS: when may sim time start at t = 0?

The node polls the ROS graph and hands the gate what it saw: the nodes present, for each of
its publishers how many subscriptions it has matched against how many the graph shows (and
whether the recorder is among them), for each command subscription how many publishers it has
matched, whether the recorder said it is ready, and for each topic the recorder records how
many publishers it has matched against how many publishers of the waited-for nodes the graph
shows. The run starts once every node waited for is present and everything is matched, so
that no subscriber misses the first messages and no recorded topic is missing from the bag;
after ``timeout_ns`` of waiting the gate gives up with a message naming what is missing.
"""

from __future__ import annotations

import enum
from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass

from formation_ctrl.ros.interfaces import (
    RECORDER_NODE,
    VIRTUAL_CENTER_NODE,
    controller_node_name,
    stack_node_name,
)

__all__ = [
    'CommandLink',
    'GateDecision',
    'Gate',
    'MATCHED_TOPIC',
    'PublisherLink',
    'READY_TOPIC',
    'RecordedLink',
    'RECORDER',
    'StartupGate',
    'wait_list',
]

#: The recorder's fully qualified node name and its one-shot "ready" topic.
RECORDER = stack_node_name(RECORDER_NODE)
READY_TOPIC = f'{RECORDER}/ready'
#: The recorder's latched report of the publishers each recorded topic has matched
#: (std_msgs/String, JSON ``{topic: count}``, republished on every change).
MATCHED_TOPIC = f'{RECORDER}/matched'


def wait_list(
    extra: Iterable[str], robot_ids: Iterable[int], *, stack: bool, stack_ns: str = '/'
) -> list[str]:
    """The nodes to wait for: ``extra`` (empty names dropped), then, with ``stack``, every
    robot's controller and the virtual centre of the stack namespace ``stack_ns`` (the
    simulator's own: a stack pushed into ``/fleet_a`` waits for ``/fleet_a/robot1/controller``);
    each name once, in that order."""
    names = [n for n in extra if n]
    if stack:
        names += [controller_node_name(i, stack_ns) for i in robot_ids]
        names.append(stack_node_name(VIRTUAL_CENTER_NODE, stack_ns))
    return list(dict.fromkeys(names))


@dataclass(frozen=True)
class PublisherLink:
    """One of the simulator's publishers: subscriptions ``matched`` by it, ``subscribers`` the
    graph shows on its topic, and whether the recorder is one of them."""

    topic: str
    matched: int
    subscribers: int
    recorder: bool = False


@dataclass(frozen=True)
class CommandLink:
    """One command subscription: publishers ``matched``, and the node that should publish."""

    topic: str
    publisher: str
    matched: int


@dataclass(frozen=True)
class RecordedLink:
    """A topic the recorder records: publishers the recorder has ``matched``, and
    ``publishers`` of waited-for nodes the simulator's graph shows on it."""

    topic: str
    matched: int
    publishers: int


class Gate(enum.Enum):
    START = 'start'
    WAIT = 'wait'
    GIVE_UP = 'give up'


@dataclass(frozen=True)
class GateDecision:
    """Start, keep waiting or give up; ``missing`` nodes, ``unmatched`` topics, ``message``."""

    action: Gate
    missing: tuple[str, ...] = ()
    unmatched: tuple[str, ...] = ()
    message: str = ''


class StartupGate:
    """Waits for the nodes ``wait_nodes`` and for every link to be matched.

    Rules: every node of ``wait_nodes`` must be in the graph; then, if the recorder is
    waited for, it must have said it is ready; each publisher must have matched every
    subscriber the graph shows (and, if the recorder is waited for, the recorder must be one
    of them); a command subscription must have matched a publisher if its controller is
    waited for; if the recorder is waited for, it must have reported its matches (``recorded``
    None: not yet) and have matched, on every topic it records, every publisher of a waited-for
    node the graph shows (a publisher of the stack it never matched would be missing from the
    bag). Links are only judged once no node is missing.
    """

    def __init__(self, wait_nodes: Sequence[str], timeout_ns: int) -> None:
        self.wait_nodes = tuple(wait_nodes)
        self.timeout_ns = int(timeout_ns)

    @property
    def needs_recorder(self) -> bool:
        """Whether the recorder is waited for (its ready signal and its subscriptions)."""
        return RECORDER in self.wait_nodes

    def missing(self, present: Collection[str]) -> list[str]:
        """The nodes waited for that are not in ``present`` (fully qualified names)."""
        return [n for n in self.wait_nodes if n not in present]

    def unmatched(
        self,
        publishers: Iterable[PublisherLink],
        commands: Iterable[CommandLink],
        recorder_ready: bool,
        recorded: Iterable[RecordedLink] | None = (),
    ) -> list[str]:
        """What is not matched yet: the ready and matched topics, topics, ``topic (recorder)``,
        ``topic (recorder: m of n publishers)``."""
        out = [] if recorder_ready or not self.needs_recorder else [READY_TOPIC]
        if self.needs_recorder:
            if recorded is None:
                out.append(MATCHED_TOPIC)
            else:
                out += [
                    f'{link.topic} (recorder: {link.matched} of {link.publishers} publishers)'
                    for link in recorded
                    if link.matched < link.publishers
                ]
        for pub in publishers:
            if pub.matched < pub.subscribers:
                out.append(pub.topic)
            elif self.needs_recorder and not pub.recorder:
                out.append(f'{pub.topic} (recorder)')
        for sub in commands:
            if sub.publisher in self.wait_nodes and sub.matched < 1:
                out.append(sub.topic)
        return out

    def decide(
        self,
        waited_ns: int,
        present: Collection[str],
        publishers: Iterable[PublisherLink],
        commands: Iterable[CommandLink],
        recorder_ready: bool,
        recorded: Iterable[RecordedLink] | None = (),
    ) -> GateDecision:
        """The decision after waiting ``waited_ns`` [wall ns] with the graph as given."""
        missing = self.missing(present)
        unmatched = (
            [] if missing else self.unmatched(publishers, commands, recorder_ready, recorded)
        )
        if not missing and not unmatched:
            return GateDecision(Gate.START)
        if waited_ns > self.timeout_ns:
            return GateDecision(
                Gate.GIVE_UP,
                tuple(missing),
                tuple(unmatched),
                f'start-up: gave up after {waited_ns * 1e-9:.0f} s; not in the graph: '
                f'{", ".join(missing) or "-"}; not matched yet: {", ".join(unmatched) or "-"}',
            )
        return GateDecision(Gate.WAIT, tuple(missing), tuple(unmatched))
