"""The control-step grid of a scenario as the validation walks it (steps, times, chunks)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

from formation_ctrl.core.scenario.bounds import CHUNK_STEPS
from formation_ctrl.core.timebase import step_time

__all__ = ['chunks', 'grid', 'grid_count', 'step_at_or_after']


def grid_count(duration: float, period_ns: int) -> int:
    """The first step K with step_time(K) >= duration."""
    k = max(0, math.ceil(duration * 1e9 / period_ns - 1e-6))
    while step_time(k, period_ns) < duration:
        k += 1
    while k > 0 and step_time(k - 1, period_ns) >= duration:
        k -= 1
    return max(k, 1)


def step_at_or_after(time: float, period_ns: int) -> int:
    """The first control step k >= 0 with step_time(k, period_ns) >= ``time`` [s]."""
    k = max(0, math.ceil(time * 1e9 / period_ns) - 1)
    while step_time(k, period_ns) < time:
        k += 1
    return k


def grid(first: int, last: int, period_ns: int) -> NDArray[np.float64]:
    """step_time(k, period_ns) for k = first..last, exactly as the scalar function."""
    steps = np.arange(first, last + 1, dtype=np.int64) * np.int64(period_ns)
    return np.asarray(steps * 1e-9, dtype=np.float64)


def chunks(last: int, first: int = 0) -> Iterator[tuple[int, int]]:
    """Grid steps [a, b] (inclusive) covering first..last, consecutive chunks sharing one step
    (a single chunk [first, first] when first == last)."""
    start = first
    while True:
        stop = min(start + CHUNK_STEPS, last)
        yield start, stop
        if stop >= last:
            return
        start = stop
