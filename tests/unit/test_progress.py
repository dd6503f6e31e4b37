"""Progress lines with a time-left estimate (formation_ctrl.core.progress), on a fake clock."""

from __future__ import annotations

import pytest

from formation_ctrl.core.progress import Progress, format_duration


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.mark.parametrize(
    ('seconds', 'text'),
    [(0.04, '0.0 s'), (4.26, '4.3 s'), (125.0, '2 min 05 s'), (3725.0, '1 h 02 min')],
)
def test_a_duration_reads_in_the_largest_sensible_unit(seconds: float, text: str) -> None:
    assert format_duration(seconds) == text


def test_the_estimate_of_the_time_left_scales_the_elapsed_time_by_the_work_left() -> None:
    clock = Clock()
    lines: list[str] = []
    job = Progress('reference', 60.0, 's', every=2.0, sink=lines.append, clock=clock)
    job.update(0.0)
    clock.now += 3.0
    job.update(15.0)  # a quarter done in 3 s: 9 s left
    assert lines == [
        'reference: 0 % (0 / 60 s), 0.0 s elapsed',
        'reference: 25 % (15 / 60 s), 3.0 s elapsed, about 9.0 s left',
    ]


def test_lines_are_sent_at_most_every_period_and_always_at_the_end() -> None:
    clock = Clock()
    lines: list[str] = []
    job = Progress('plot', 10, every=1.0, sink=lines.append, clock=clock)
    for k in range(10):
        job.update(k)
        clock.now += 0.25
    job.finish()
    assert len(lines) == 4  # at 0, 1 s, 2 s, then the end
    assert lines[-1] == 'plot: 100 % (10 / 10), 2.5 s elapsed'
