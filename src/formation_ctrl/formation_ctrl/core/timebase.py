"""The time grid every node and the reference simulator share (integer nanoseconds).

Control step k happens at t_k = k * period_ns [ns of ROS time; t = 0 is the start of the run].
Times travel as integers; ``step_time`` is the one place they become seconds, so
``(k * period_ns) * 1e-9`` is the same float in every process, and ``step_of`` is its inverse.
"""

from __future__ import annotations

__all__ = ['NS_PER_S', 'period_ns_of_rate', 'step_of', 'step_time']

NS_PER_S = 1_000_000_000


def step_time(k: int, period_ns: int) -> float:
    """Time of control step k [s]: ``(k * period_ns) * 1e-9`` (integer ns, then one rounding)."""
    return (k * period_ns) * 1e-9


def step_of(t_ns: int, period_ns: int) -> int:
    """The control step whose grid time t_k = k * period is the last at or before t_ns [ns]."""
    return int(t_ns) // int(period_ns)


def period_ns_of_rate(rate: float) -> int:
    """The control period [ns] of a rate [Hz] (rounded to whole nanoseconds)."""
    return round(NS_PER_S / rate)
