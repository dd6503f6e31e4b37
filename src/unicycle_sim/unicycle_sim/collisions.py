"""Inter-robot proximity monitoring (the paper's future work names collision avoidance).

The law itself has no collision avoidance; the simulator reports when two robots come closer
than a distance (their size) so that a run's report says whether a formation manoeuvre would
have been safe. Pure: the simulator node feeds it the poses of every step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['Contact', 'ProximityMonitor', 'pairwise_distances']


def pairwise_distances(poses: ArrayLike) -> NDArray[np.float64]:
    """Distances [m] between every two robots, ``(N, N)``, from ``poses (3, N)`` [m; world]."""
    q = np.asarray(poses, dtype=np.float64)
    d = q[:2, :, None] - q[:2, None, :]
    return np.sqrt(np.sum(d * d, axis=0))


@dataclass
class Contact:
    """One pair's record: closest approach [m] and when, and steps spent closer than the limit."""

    pair: tuple[int, int]
    min_distance: float = float('inf')
    min_time: float = 0.0
    steps_in_contact: int = 0
    episodes: int = 0
    in_contact: bool = field(default=False, repr=False)


class ProximityMonitor:
    """Tracks every pair of robots against a contact distance ``limit`` [m] (0 = no limit).

    Distances are computed pair by pair in Python floats with :func:`pairwise_distances`'
    operations (the same values): for the few robots of a run that is several times cheaper
    than numpy's calls. Besides the run's records, the closest approach since the last
    :meth:`take_recent` is kept (a health window's).
    """

    def __init__(self, robot_ids: Sequence[int], limit: float) -> None:
        if not (limit >= 0.0 and np.isfinite(limit)):
            raise ValueError(f'contact distance must be a finite number >= 0, got {limit!r}')
        self.ids = tuple(robot_ids)
        self.limit = float(limit)
        n = len(self.ids)
        rows, cols = np.triu_indices(n, k=1)
        self.contacts = {
            (self.ids[a], self.ids[b]): Contact((self.ids[a], self.ids[b]))
            for a, b in zip(rows, cols, strict=True)
        }
        self._pairs = [
            (int(a), int(b), self.contacts[(self.ids[a], self.ids[b])])
            for a, b in zip(rows, cols, strict=True)
        ]
        #: The closest approach [m] since the last :meth:`take_recent`, and its pair.
        self.recent_min = math.inf
        self.recent_pair: tuple[int, int] | None = None

    def update(self, t: float, poses: ArrayLike | Sequence[Sequence[float]]) -> list[Contact]:
        """Record the poses ``(3, N)`` (an array, or rows of floats) at time t [s]; return the
        pairs that just came closer than the limit (each new episode once)."""
        if isinstance(poses, np.ndarray):
            xs, ys = poses[0].tolist(), poses[1].tolist()
        else:
            xs, ys = poses[0], poses[1]  # type: ignore[index]
        limit = self.limit
        recent = self.recent_min
        started = []
        for a, b, c in self._pairs:
            dx = xs[a] - xs[b]
            dy = ys[a] - ys[b]
            dist = math.sqrt(dx * dx + dy * dy)
            if dist < c.min_distance:
                c.min_distance = dist
                c.min_time = t
            if dist < recent:
                recent = dist
                self.recent_pair = c.pair
            close = dist < limit
            if close:
                c.steps_in_contact += 1
                if not c.in_contact:
                    c.episodes += 1
                    started.append(c)
            c.in_contact = close
        self.recent_min = recent
        return started

    def take_recent(self) -> tuple[float, tuple[int, int] | None]:
        """The closest approach [m] since the previous call (inf: none measured) and its pair;
        starts the next window."""
        out = (self.recent_min, self.recent_pair)
        self.recent_min, self.recent_pair = math.inf, None
        return out

    def closest(self) -> Contact | None:
        """The pair that came closest over the run (None with fewer than two robots)."""
        return min(self.contacts.values(), key=lambda c: c.min_distance, default=None)
