"""Which neighbour errors a controller uses for a step: the buffer and the missing/stale policy.

A controller keeps what its neighbours published (:class:`NeighbourBuffer`: per neighbour the
errors of the newest :data:`BUFFER_STEPS` steps, and the newest error with its stamp) and,
for its own sample of step k, :meth:`NeighbourBuffer.select` decides which neighbour errors
``(2,)`` [m; world] go into mu_i, or that it should keep waiting (docs/nodes.md):

* the step wanted from neighbour j is k, or with an injected link impairment
  (:class:`~formation_ctrl.core.controller_core.LinkImpairment`) the step its delayed or
  lossy link delivers (none yet: j's term drops out);
* lockstep: wait until every wanted error is in (the simulator names whoever is silent);
* real time: a wanted error not yet in is replaced by j's newest one at once, or, with
  ``wait_for_neighbours``, only once the robot's next sample arrives (until then: wait);
* a neighbour with no error newer than ``stale_after`` [s] of the robot's own time (before
  it is first heard: since the robot's first sample) is left out of mu_i, as if the link were
  cut, until it is heard again; the first time a neighbour goes stale is reported once.

With formation changes the neighbours depend on the step: the buffer keeps the errors of every
neighbour of any configuration (``neighbours``, e.g.
:attr:`~formation_ctrl.core.controller_core.ControllerConfig.all_neighbours`) and, for step k,
wants only those of ``neighbours_at(k)``
(:meth:`~formation_ctrl.core.controller_core.ControllerConfig.neighbours_at`); a neighbour
added by a change has its grace period from the first sample that wants it.

Pure and deterministic: the node feeds it messages and samples and logs what it reports.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

import numpy as np

from .controller_core import LinkImpairment
from .errors import FormationError

__all__ = [
    'BUFFER_STEPS',
    'Arrival',
    'NeighbourBuffer',
    'NeighbourPolicy',
    'Selection',
    'Trigger',
]

#: How many steps of neighbour errors are kept per neighbour.
BUFFER_STEPS = 64


class Trigger(Enum):
    """Why a waiting sample is looked at again (this decides whether it may stop waiting)."""

    #: The robot's own error of the step has just been computed.
    OWN_SAMPLE = 'own sample'
    #: A neighbour's error arrived while the sample waits.
    NEIGHBOUR = 'neighbour'
    #: The robot's next sample arrived: the waiting one must be computed now.
    NEXT_SAMPLE = 'next sample'


class Arrival(Enum):
    """What :meth:`NeighbourBuffer.receive` did with a neighbour's error."""

    #: Not a neighbour of this robot, or lost on an impaired link.
    IGNORED = 'ignored'
    STORED = 'stored'
    #: Stored, and the neighbour had been left out as stale until now.
    BACK = 'back'


class Selection(NamedTuple):
    """The outcome of :meth:`NeighbourBuffer.select`.

    ``errors``: neighbour id -> error ``(2,)`` [m; world] to use (neighbours absent from it
    drop out of mu_i), or None to keep waiting; ``dropped``: neighbours found stale for the
    first time in the run (to be reported once), in neighbour order.
    """

    errors: dict[int, np.ndarray] | None
    dropped: tuple[int, ...]


@dataclass(frozen=True)
class NeighbourPolicy:
    """How long a controller waits for its neighbours (see the module docstring).

    ``lockstep``: wait for every wanted error; ``wait_for_neighbours`` (real time): wait for
    the errors of the same step until the next own sample; ``stale_after`` [s] > 0.
    """

    lockstep: bool
    wait_for_neighbours: bool = False
    stale_after: float = 0.25

    def __post_init__(self) -> None:
        if not (self.stale_after > 0 and math.isfinite(self.stale_after)):
            raise FormationError(
                f'NeighbourPolicy.stale_after must be a positive number, got {self.stale_after!r}'
            )

    def may_stop_waiting(self, trigger: Trigger) -> bool:
        """Whether a real-time sample looked at for ``trigger`` uses the newest errors."""
        if trigger is Trigger.NEXT_SAMPLE:
            return True
        if trigger is Trigger.NEIGHBOUR:
            return False
        return not (self.lockstep or self.wait_for_neighbours)


class NeighbourBuffer:
    """The neighbour errors robot ``receiver`` has heard, and the policy that picks from them.

    ``neighbours``: the ids whose errors are kept (in the order mu_i lists them); ``links``:
    the injected impairment of the incoming links; ``policy`` may be replaced while running
    (e.g. a new ``stale_after``); ``neighbours_at``: the neighbours wanted at a step (default:
    all of ``neighbours`` at every step); both can be replaced with :meth:`set_neighbours`.
    """

    def __init__(
        self,
        receiver: int,
        neighbours: Sequence[int],
        links: LinkImpairment,
        policy: NeighbourPolicy,
        buffer_steps: int = BUFFER_STEPS,
        neighbours_at: Callable[[int], Sequence[int]] | None = None,
    ) -> None:
        self.receiver = receiver
        self.links = links
        self.policy = policy
        self.buffer_steps = buffer_steps
        self._steps: dict[int, dict[int, np.ndarray]] = {j: {} for j in neighbours}
        self._latest: dict[int, tuple[float, np.ndarray]] = {}
        self._stale: set[int] = set()
        self._ever_stale: set[int] = set()
        self._wanted_since: dict[int, float] = {}
        self._neighbours_at = neighbours_at

    def set_neighbours(
        self, neighbours: Sequence[int], neighbours_at: Callable[[int], Sequence[int]] | None
    ) -> None:
        """Keep the errors of ``neighbours`` from now on (those kept so far stay) and want
        ``neighbours_at(step)`` at each step (a formation change accepted while running)."""
        for j in neighbours:
            self._steps.setdefault(j, {})
        for j in [j for j in self._steps if j not in neighbours]:
            del self._steps[j]
            self._latest.pop(j, None)
            self._stale.discard(j)
        self._neighbours_at = neighbours_at

    @property
    def stale(self) -> frozenset[int]:
        """The neighbours currently left out as stale."""
        return frozenset(self._stale)

    def receive(self, sender: int, step: int, t: float, e: np.ndarray) -> Arrival:
        """Keep ``sender``'s error ``e (2,)`` [m] of ``step``, stamped ``t`` [s]."""
        steps = self._steps.get(sender)
        if steps is None or self.links.lost(sender, self.receiver, step):
            return Arrival.IGNORED
        error = np.array(e, dtype=float)
        steps[step] = error
        if len(steps) > self.buffer_steps:
            del steps[min(steps)]
        self._latest[sender] = (t, error)
        if sender in self._stale:
            self._stale.discard(sender)
            return Arrival.BACK
        return Arrival.STORED

    def select(self, step: int, t: float, trigger: Trigger) -> Selection:
        """The neighbour errors for the robot's sample of ``step`` at ``t`` [s] (module doc).

        The first call that wants a neighbour starts its grace period (while never heard).
        """
        policy = self.policy
        force = policy.may_stop_waiting(trigger)
        links = self.links
        errors: dict[int, np.ndarray] = {}
        dropped: list[int] = []
        chosen = list(self._steps.items())
        if self._neighbours_at is not None:
            now = set(self._neighbours_at(step))
            chosen = [(j, kept) for j, kept in chosen if j in now]
            self._stale.intersection_update(now)
        for j, _ in chosen:
            self._wanted_since.setdefault(j, t)
        for j, steps in chosen:
            wanted = links.source_step(j, self.receiver, step) if links.active else step
            if wanted is None:
                continue  # injected impairment: nothing from j yet (its term drops out)
            e = steps.get(wanted)
            if e is not None:
                errors[j] = e
                continue
            if policy.lockstep:
                return Selection(None, tuple(dropped))
            latest = self._latest.get(j)
            since = self._wanted_since[j]
            heard_recently = latest is not None and t - latest[0] <= policy.stale_after
            in_grace = latest is None and t - since <= policy.stale_after
            if heard_recently or in_grace:
                if not force:
                    return Selection(None, tuple(dropped))
                if latest is not None:
                    errors[j] = latest[1]
            elif j not in self._stale:
                self._stale.add(j)
                if j not in self._ever_stale:
                    self._ever_stale.add(j)
                    dropped.append(j)
        return Selection(errors, tuple(dropped))
