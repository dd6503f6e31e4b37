"""Where the repository is: the one place that answers it (no rclpy).

Scripts set ``FORMATION_ROOT`` (``scripts/env.sh``); without it the root is found by walking
up from this file to the folder that holds ``config/`` and ``src/formation_msgs/`` (true for a
source checkout and for the workspace's ``--symlink-install`` overlay, whose modules resolve
into ``src/``).
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import FormationError

__all__ = ['relative_to_root', 'repository_root']


def _is_root(path: Path) -> bool:
    return (path / 'config').is_dir() and (path / 'src' / 'formation_msgs').is_dir()


def repository_root() -> Path:
    """The repository root (absolute); a FormationError if it cannot be found."""
    env = os.environ.get('FORMATION_ROOT')
    if env:
        root = Path(env).resolve()
        if not _is_root(root):
            raise FormationError(
                f'FORMATION_ROOT={env!r} is not a formation_ctrl repository '
                '(no config/ and src/formation_msgs/ there)'
            )
        return root
    for parent in Path(__file__).resolve().parents:
        if _is_root(parent):
            return parent
    raise FormationError(
        f'cannot find the repository root above {Path(__file__).resolve()}; '
        'set FORMATION_ROOT (scripts/env.sh does)'
    )


def relative_to_root(path: str | Path) -> str:
    """``path`` relative to the repository root when it lies inside it, else as given.

    Artefacts that are committed (metrics, reports) record paths this way, so that no tracked
    file holds an absolute path of one machine.
    """
    p = Path(path)
    try:
        return str(p.resolve().relative_to(repository_root()))
    except (ValueError, FormationError):
        return str(path)
