"""Provenance of a recording: the version of the code that made it (no rclpy)."""

from __future__ import annotations

import subprocess
from pathlib import Path

__all__ = ['code_version']


def code_version(root: Path) -> str:
    """``git describe --always --dirty`` of ``root``, or 'unknown'."""
    try:
        done = subprocess.run(
            ['git', '-C', str(root), 'describe', '--always', '--dirty'],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return done.stdout.strip() if done.returncode == 0 and done.stdout.strip() else 'unknown'
