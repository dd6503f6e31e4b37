"""Progress lines for long jobs, with an estimate of the time left (pure: no I/O of its own).

A :class:`Progress` is told how much work there is and how much is done; it hands out a line
such as ``reference: 42 % (25.2 / 60 s), 3.1 s elapsed, about 4.3 s left`` at most every
``every`` seconds (and always at 0 % and at the end), to a sink the caller chooses (stderr for
the CLIs). The clock is passed in, so tests drive it exactly.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

__all__ = ['Progress', 'format_duration', 'stderr_sink']

Sink = Callable[[str], None]


def stderr_sink(line: str) -> None:
    """Write one progress line to stderr (flushed, so it shows when piped)."""
    print(line, file=sys.stderr, flush=True)


def format_duration(seconds: float) -> str:
    """``seconds`` as ``4.3 s``, ``2 min 05 s`` or ``1 h 02 min``."""
    if seconds < 60:
        return f'{seconds:.1f} s'
    minutes, secs = divmod(int(round(seconds)), 60)
    if minutes < 60:
        return f'{minutes} min {secs:02d} s'
    hours, minutes = divmod(minutes, 60)
    return f'{hours} h {minutes:02d} min'


@dataclass
class Progress:
    """Reports the progress of one job of ``total`` units (``unit`` names them, e.g. 's')."""

    label: str
    total: float
    unit: str = ''
    every: float = 2.0
    sink: Sink = stderr_sink
    clock: Callable[[], float] = time.monotonic
    _start: float = field(init=False)
    _last: float | None = field(init=False, default=None)
    _done: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        self._start = self.clock()

    def line(self, done: float) -> str:
        """The progress line for ``done`` units done (nothing is sent)."""
        elapsed = self.clock() - self._start
        share = min(max(done / self.total, 0.0), 1.0) if self.total > 0 else 1.0
        unit = f' {self.unit}' if self.unit else ''
        text = (
            f'{self.label}: {100 * share:.0f} % ({done:g} / {self.total:g}{unit}), '
            f'{format_duration(elapsed)} elapsed'
        )
        if 0.0 < share < 1.0:
            text += f', about {format_duration(elapsed * (1.0 - share) / share)} left'
        return text

    def update(self, done: float) -> None:
        """Record ``done``; send a line if ``every`` seconds passed since the last one."""
        self._done = done
        now = self.clock()
        if self._last is None or now - self._last >= self.every:
            self._last = now
            self.sink(self.line(done))

    def finish(self) -> None:
        """Send the final line (100 % and the total time)."""
        self.sink(self.line(self.total))
