"""docs/design.md's module index is the one generated from the tree (one line per module)."""

from __future__ import annotations

import pytest

from formation_ctrl.cli.module_index import BEGIN, END, index, replace_block
from formation_ctrl.core.paths import repository_root

ROOT = repository_root()


def test_the_module_index_of_the_design_doc_is_current():
    text = (ROOT / 'docs' / 'design.md').read_text()
    assert replace_block(text, index(ROOT), 'design.md') == text, (
        'docs/design.md is out of date: run python -m formation_ctrl.cli.module_index --write'
    )


def test_every_module_of_the_tree_has_a_docstring_line_in_the_index():
    lines = [line for line in index(ROOT).splitlines() if line.startswith('- `')]
    assert len(lines) > 60
    assert all(not line.endswith(': ') for line in lines), 'a module without a docstring'


def test_a_doc_without_the_markers_is_refused_naming_it():
    with pytest.raises(SystemExit, match='x.md: the module index markers are missing'):
        replace_block(f'no markers here\n{END}', 'block', 'x.md')
    assert BEGIN in replace_block(f'a\n{BEGIN}\nold\n{END}\nb', 'new\n', 'x.md')
