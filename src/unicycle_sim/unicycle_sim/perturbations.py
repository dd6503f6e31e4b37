"""Displacements of robots: the scenario's schedule and requests, applied at step boundaries.

A displacement acts on the state of a step before anything is published for it (so before any
controller sees that state): scheduled ones on the first step at or after their time, then
requested ones (the /perturb service) on the next step after the request.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

from formation_ctrl.core.scenario import Perturbation

__all__ = ['Displacement', 'PerturbationQueue']


class Displacement(NamedTuple):
    """Robot ``robot`` moved by (dx, dy) [m; world] and turned by dtheta [rad]."""

    robot: int
    dx: float
    dy: float
    dtheta: float
    #: 'scheduled' (the scenario) or 'service' (a request).
    source: str


class PerturbationQueue:
    """The scheduled displacements by step, and the requested ones not applied yet."""

    def __init__(self, scheduled: Mapping[int, Sequence[Perturbation]]) -> None:
        self._scheduled = {
            k: [Displacement(p.robot, p.dx, p.dy, p.dtheta, 'scheduled') for p in ps]
            for k, ps in scheduled.items()
        }
        self._requested: list[Displacement] = []

    def request(self, robot: int, dx: float, dy: float, dtheta: float) -> None:
        """Queue a (validated) displacement for the next step boundary."""
        self._requested.append(Displacement(robot, dx, dy, dtheta, 'service'))

    def turn_at(self, robot: int, k: int) -> float:
        """The heading change [rad] already due for ``robot`` at step ``k``: its scheduled
        displacements of that step and every request not applied yet."""
        due = [*self._scheduled.get(k, ()), *self._requested]
        return sum(d.dtheta for d in due if d.robot == robot)

    @property
    def waiting(self) -> int:
        """How many requested displacements have not taken effect yet."""
        return len(self._requested)

    def due(self, k: int) -> list[Displacement]:
        """What acts on the state of step ``k``: its scheduled displacements, then every request
        (which are then no longer waiting)."""
        requested, self._requested = self._requested, []
        return [*self._scheduled.get(k, ()), *requested]
