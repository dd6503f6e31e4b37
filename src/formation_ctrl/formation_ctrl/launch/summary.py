"""The simulator's end-of-run summary (JSON, its ``summary`` parameter), read back, and the
launcher's own record of a run (``run.json``).

The launcher passes ``-p summary:=<logs>/summary.json``; the benchmarks read the file rather
than the simulator's log lines. :func:`write_run_record` writes ``<logs>/run.json`` (and, after
a recorded run, a copy into the bag folder): the run id, the scenario, the mode, the bag, the
command line and, once the run is over, the launcher's exit code.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from formation_ctrl.core.errors import FormationError

if TYPE_CHECKING:
    from .spec import StackSpec

__all__ = ['RUN_RECORD', 'SUMMARY_KEYS', 'read_summary', 'run_record', 'write_run_record']

#: The launcher's record of a run, in the logs folder (and the bag folder after a recorded run).
RUN_RECORD = 'run.json'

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


def run_record(spec: StackSpec, argv: Sequence[str], code: int | None = None) -> dict[str, Any]:
    """What ``run.json`` holds (``exit_code`` None while the run is under way)."""
    return {
        'format': 1,
        'run_id': spec.run_id,
        'scenario': spec.scenario.name,
        'scenario_path': str(spec.scenario_path),
        'mode': spec.mode,
        'bag': None if spec.bag is None else str(spec.bag),
        'argv': list(argv),
        'exit_code': code,
    }


def write_run_record(spec: StackSpec, argv: Sequence[str], code: int | None = None) -> None:
    """Write ``run.json`` into the logs folder; once the run is over (``code`` given) also
    into the bag folder, if the recorder made one. An unwritable folder is not an error of the
    run (the run id is on the terminal too)."""
    text = json.dumps(run_record(spec, argv, code), indent=2) + '\n'
    folders = [spec.logs]
    if code is not None and spec.bag is not None and spec.bag.is_dir():
        folders.append(spec.bag)
    for folder in folders:
        if folder is not None:
            try:
                (folder / RUN_RECORD).write_text(text, encoding='utf-8')
            except OSError as err:
                print(
                    f'run.sh: cannot write {folder / RUN_RECORD} ({err.strerror})',
                    file=sys.stderr,
                    flush=True,
                )
