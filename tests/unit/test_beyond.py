"""The reference-only sections of the reproduction: splicing, the sweep's set-up and finding."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from formation_ctrl.analysis.beyond import (
    BEGIN,
    END,
    SWEEP_PUSH,
    SweepRow,
    _sweep_finding,
    splice,
    sweep_scenario,
)
from formation_ctrl.core.control_law import tracking_error


def test_splicing_appends_the_block_with_its_markers_to_a_file_without_them(
    tmp_path: Path,
) -> None:
    path = tmp_path / 'doc.md'
    path.write_text('# Title\n\nhand-written\n', encoding='utf-8')
    splice(path, 'generated one')
    assert path.read_text(encoding='utf-8') == (
        f'# Title\n\nhand-written\n\n{BEGIN}\n\ngenerated one\n\n{END}\n'
    )


def test_splicing_again_replaces_only_the_block(tmp_path: Path) -> None:
    path = tmp_path / 'doc.md'
    path.write_text(f'head\n\n{BEGIN}\n\nold\n\n{END}\n\ntail\n', encoding='utf-8')
    splice(path, 'new')
    assert path.read_text(encoding='utf-8') == f'head\n\n{BEGIN}\n\nnew\n\n{END}\n\ntail\n'
    splice(tmp_path / 'fresh.md', 'only')
    assert (tmp_path / 'fresh.md').read_text(encoding='utf-8') == f'{BEGIN}\n\nonly\n\n{END}\n'


@pytest.mark.parametrize('scale', [0.0, 0.5, 10.0])
def test_the_sweep_starts_on_the_desired_trajectory_with_scaled_couplings(scale: float) -> None:
    sc = sweep_scenario(scale, after=1.0)
    assert [(e.c_x, e.c_y) for e in sc.edges] == [
        (50.0 * scale, 120.0 * scale),
        (45.0 * scale, 110.0 * scale),
    ]
    assert [(p.time, p.robot, p.dx, p.dy) for p in sc.perturbations] == [
        (SWEEP_PUSH, 1, 1.0, -0.5)
    ]
    assert sc.duration == SWEEP_PUSH + 1.0
    for r in sc.robots:
        e, theta_e = tracking_error(r.initial_pose, sc.desired_state(r.id, 0.0), False)
        assert np.linalg.norm(e) < 1e-12 and abs(theta_e) < 1e-12


def _row(scale: float, sigma: float | None, tracking: float | None) -> SweepRow:
    return SweepRow(scale, sigma, None, tracking, None, 1.0, 1.0)


def test_the_finding_names_the_scales_where_the_formation_recovers_first() -> None:
    rows = [_row(0.0, 12.0, 12.0), _row(0.1, 14.0, 12.0), _row(1.0, 6.0, 11.0), _row(10, 5, 13)]
    assert [r.formation_first for r in rows] == [False, False, True, True]
    assert _sweep_finding(rows).startswith(
        'Finding: the formation is back below 1 cm before tracking for coupling scales >= 1 '
        'and after it for scales <= 0.1 (at 1: 6.00 s against 11.00 s).'
    )
    mixed = [_row(0.1, 5.0, 12.0), _row(1.0, 14.0, 11.0), _row(2.0, None, 3.0)]
    assert _sweep_finding(mixed) == (
        'Finding: formation first at scales 0.1; tracking first at scales 1: no single '
        'threshold of the coupling decides the order.'
    )
    assert mixed[2].formation_first is None
