"""The repository stands alone: no tracked file points into a machine's file system or at
material outside the repository (copies live in docs/sources/ and are cited from there)."""

from __future__ import annotations

import re
import subprocess

import pytest

from formation_ctrl.core.paths import repository_root

ROOT = repository_root()
#: An absolute path into a home, a work area or a CI checkout, or a reference to the shared
#: folder beside the repository (``../shared/...``).
MACHINE_PATH = re.compile(r'(?<![\w.~-])(/(?:work|home|check|root|Users|mnt)/\w|\.\./shared/)')
#: Example paths in docs and tests under /tmp are fine; this file names the patterns.
EXEMPT = {'tests/unit/test_repository.py'}


def tracked_text_files() -> list[str]:
    try:
        out = subprocess.run(
            ['git', 'ls-files', '-z'], cwd=ROOT, check=True, capture_output=True
        ).stdout
    except (OSError, subprocess.CalledProcessError) as err:
        pytest.skip(f'not a git checkout: {err}')
    return [name for name in out.decode().split('\0') if name and name not in EXEMPT]


def test_no_tracked_file_holds_an_absolute_machine_path_or_points_outside_the_repository():
    found = []
    for name in tracked_text_files():
        path = ROOT / name
        if not path.is_file():
            continue
        data = path.read_bytes()
        if b'\0' in data[:8192]:
            continue  # binary (figures, bags)
        for number, line in enumerate(data.decode(errors='replace').splitlines(), 1):
            if MACHINE_PATH.search(line):
                found.append(f'{name}:{number}: {line.strip()[:120]}')
    assert not found, 'machine paths or outside references:\n' + '\n'.join(found)


def test_the_copied_sources_say_where_they_came_from():
    sources = sorted((ROOT / 'docs' / 'sources').glob('*.md'))
    assert sources, 'docs/sources/ holds the copied notes'
    for path in sources:
        assert path.read_text().startswith('<!-- Copied verbatim'), path.name
