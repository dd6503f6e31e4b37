"""Which messages a controller trusts: the checks on every neighbour error and run-stamped input.

A controller takes robot j's tracking error only from j's topic (``robot{j}/tracking_error``),
and on that topic only a message that says what a message of j of this run can say
(:meth:`NeighbourTrust.check`, in this order; the first failed check is the reason):

* ``robot_id`` (:data:`ROBOT_ID`): the message's ``robot_id`` is not j (someone else's error, or
  a forger claiming another robot on j's topic);
* ``run_id`` (:data:`RUN_ID`, a *stray* message, counted apart from the rejected ones): both
  run ids are non-zero and differ (another run on the same domain, or a leftover node of an
  earlier one; run id 0 means "no run id" and matches any);
* ``non-finite`` (:data:`NON_FINITE`): ex, ey or theta_e is NaN or infinite;
* ``step`` (:data:`STEP`): the step is beyond the window ``[own - window, own + window]``
  around the controller's own progress ``own`` (the newest step of its own odometry; 0 before
  the first): nothing an honest neighbour can have computed yet while this controller keeps up
  (in lockstep a neighbour is at most one step ahead);
* ``old-step`` (:data:`OLD_STEP`): the step is below the window: nothing a selection still
  wants (link delays and loss runs reach back at most
  :attr:`~formation_ctrl.core.controller_core.LinkImpairment.MAX_LAG` steps <
  :data:`~formation_ctrl.core.neighbours.BUFFER_STEPS`). Dropped and counted per neighbour but
  not as rejected (nor logged): a subscription made while running (a neighbour added by a
  formation change) receives the neighbour's transient-local history, thousands of such
  messages, and they are not suspicious.

With both step checks a buffer of ``2 window + 1`` steps (:data:`KEPT_STEPS`) never loses a
step inside the window to messages inside it: a burst of far-future steps can no longer push
out the steps a lockstep run waits for.

What these checks cannot catch: a process that publishes on j's topic with j's id, this run's
id and plausible values (that needs authenticated DDS, SROS2). The node names such a publisher
instead: any publisher of ``robot{j}/tracking_error`` that is not ``<stack>/robot{j}/controller``
is an intruder (:func:`intruders`).

A rejected message is counted per neighbour and reason (:attr:`NeighbourTrust.counts`) and
never stored. The common case costs a few integer and float comparisons and allocates nothing.
Pure: no rclpy, no messages.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

from .neighbours import BUFFER_STEPS

__all__ = [
    'KEPT_STEPS',
    'MALFORMED',
    'NON_FINITE',
    'OLD_STEP',
    'REASONS',
    'ROBOT_ID',
    'RUN_ID',
    'STEP',
    'UNKNOWN_NODE',
    'Endpoint',
    'LogThrottle',
    'NeighbourTrust',
    'intruders',
    'same_run',
]

ROBOT_ID = 'robot_id'
RUN_ID = 'run_id'
NON_FINITE = 'non-finite'
STEP = 'step'
OLD_STEP = 'old-step'
MALFORMED = 'malformed'
#: Every reason, in the order of the checks (malformed: bytes that are no such message at all,
#: found before any check, :meth:`NeighbourTrust.malformed`).
REASONS = (MALFORMED, ROBOT_ID, RUN_ID, NON_FINITE, STEP, OLD_STEP)
#: Steps a neighbour buffer must keep so that the window never loses a step inside it.
KEPT_STEPS = 2 * BUFFER_STEPS + 1


def same_run(own: int, other: int) -> bool:
    """Whether a message of run ``other`` belongs to a node of run ``own`` (0: any)."""
    return own == other or not own or not other


class NeighbourTrust:
    """The checks of the module docstring for the controller of run ``run_id``, with a step
    window of ``window`` steps either side of its own progress, and the counts of what failed.

    ``counts[(j, reason)]``: messages on neighbour j's topic (j = 0: the references) dropped
    for ``reason``;
    :attr:`rejected` and :attr:`stray` the totals (stray: another run's, also of references and
    formation changes, :meth:`count_stray`; old steps are in neither).
    """

    def __init__(self, run_id: int = 0, window: int = BUFFER_STEPS) -> None:
        self.run_id = run_id
        self.window = window
        self.counts: dict[tuple[int, str], int] = {}
        self.rejected = 0
        self.stray = 0

    def check(
        self,
        sender: int,
        own_step: int,
        robot_id: int,
        run_id: int,
        step: int,
        ex: float,
        ey: float,
        theta_e: float,
    ) -> str | None:
        """None if the error of ``step`` on robot ``sender``'s topic is trusted, else the reason
        (counted); ``own_step`` the controller's own progress."""
        if robot_id != sender:
            return self._count(sender, ROBOT_ID)
        if run_id != self.run_id and run_id and self.run_id:
            return self._count(sender, RUN_ID)
        if (ex - ex) + (ey - ey) + (theta_e - theta_e) != 0.0:  # x - x is 0 iff x is finite
            return self._count(sender, NON_FINITE)
        if step > own_step + self.window:
            return self._count(sender, STEP)
        if step < own_step - self.window:
            return self._count(sender, OLD_STEP)
        return None

    def malformed(self, sender: int) -> str:
        """Count bytes on ``sender``'s topic (0: a reference's) that are no message of the
        topic's type (rejected); the reason."""
        return self._count(sender, MALFORMED)

    def reject(self, sender: int, reason: str) -> str:
        """Count a message of ``sender`` (0: a reference) dropped for ``reason`` found
        elsewhere (e.g. a non-finite reference); the reason."""
        return self._count(sender, reason)

    def count_stray(self, source: int = 0) -> int:
        """Count a message of another run from ``source`` (0: not a neighbour's: a reference or
        a formation change); the total of strays."""
        self._count(source, RUN_ID)
        return self.stray

    def _count(self, sender: int, reason: str) -> str:
        key = (sender, reason)
        self.counts[key] = self.counts.get(key, 0) + 1
        if reason == RUN_ID:
            self.stray += 1
        elif reason != OLD_STEP:
            self.rejected += 1
        return reason

    def count(self, sender: int, reason: str) -> int:
        """How many messages on ``sender``'s topic were dropped for ``reason``."""
        return self.counts.get((sender, reason), 0)


class LogThrottle:
    """At most one report per key every ``period`` [s] (of whatever clock ``now`` reads)."""

    def __init__(self, period: float = 5.0) -> None:
        self.period = period
        self._last: dict[object, float] = {}

    def due(self, key: object, now: float) -> bool:
        """Whether a report for ``key`` may go out at ``now`` (it then counts as sent)."""
        last = self._last.get(key)
        if last is not None and now - last < self.period:
            return False
        self._last[key] = now
        return True


class Endpoint(NamedTuple):
    """A publisher seen on a topic: its node's ``namespace`` and ``name``, its ``gid`` (hex)."""

    namespace: str
    name: str
    gid: str

    @property
    def node(self) -> str:
        """The node's fully qualified name."""
        return self.namespace.rstrip('/') + '/' + self.name


#: What the ROS graph shows for an endpoint whose node it has not discovered yet (rmw's
#: placeholders): such a publisher is judged once its node is known, not before.
UNKNOWN_NODE = ('_NODE_NAMESPACE_UNKNOWN_', '_NODE_NAME_UNKNOWN_')


def intruders(publishers: Iterable[Endpoint], expected_node: str) -> tuple[Endpoint, ...]:
    """The publishers whose node is not ``expected_node`` (fully qualified, e.g.
    ``/robot3/controller``), in the order given; publishers whose node the graph does not know
    yet (:data:`UNKNOWN_NODE`) are left for a later look."""
    return tuple(
        p
        for p in publishers
        if p.node != expected_node
        and p.namespace not in UNKNOWN_NODE
        and p.name not in UNKNOWN_NODE
    )
