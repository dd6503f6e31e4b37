"""The simulator's end-of-run summary (JSON, its ``summary`` parameter), read back.

The launcher passes ``-p summary:=<logs>/summary.json``; the benchmarks read the file rather
than the simulator's log lines.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from formation_ctrl.core.errors import FormationError

__all__ = ['SUMMARY_KEYS', 'read_summary']

#: The keys every summary has (``period_ms`` is ``{"mean", "p50", "p99", "max"}`` or null).
SUMMARY_KEYS = frozenset(
    {
        'format', 'scenario', 'mode', 'exit_code', 'reason', 'robots', 'steps', 'sim_time',
        'wall_time', 'steps_per_second', 'real_time_factor', 'deadline_misses', 'robot_steps',
        'period_ms', 'stopped_robots', 'proximity',
    }
)  # fmt: skip


def read_summary(path: Path) -> dict[str, Any] | None:
    """The summary at ``path``; None if the simulator wrote none (it did not get that far, or
    it predates the ``summary`` parameter). A FormationError if the file is not a summary."""
    try:
        text = path.read_text(encoding='utf-8')
    except FileNotFoundError:
        return None
    except OSError as err:
        raise FormationError(f'{path}: cannot read the run summary ({err.strerror})') from err
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise FormationError(f'{path}: the run summary is not JSON ({err})') from err
    missing = SUMMARY_KEYS - set(data) if isinstance(data, dict) else SUMMARY_KEYS
    if missing:
        raise FormationError(f'{path}: not a run summary (no {", ".join(sorted(missing))})')
    return data
