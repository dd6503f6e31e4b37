"""Theorem 3.1 where the desired velocity points backwards in the virtual-centre frame.

The desired heading is the angle of the desired velocity continued along time, so the law runs
on cases the old centre-relative heading refused: a centre driving backwards, a formation
rotating relative to its figure-eight path, a formation spinning in place, a very slow line.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from formation_ctrl.core.reference import max_tracking_error, simulate_sampled
from formation_ctrl.core.scenario import parse_scenario

from .conftest import paper_mapping

CENTRES: dict[str, dict[str, Any]] = {
    'backwards': {'x': '5 - 0.3*t', 'y': 0.5, 'theta': 0},
    'figure-eight, rotating formation': {
        'x': '4*sin(0.1*t)',
        'y': '2*sin(0.2*t)',
        'theta': '0.25*t',
    },
    'spinning in place': {'x': 1.0, 'y': 1.0, 'theta': '0.2*t'},
    '0.03 m/s line': {'x': '0.03*t', 'y': 0, 'theta': 0},
}
FAST = ('backwards', 'figure-eight, rotating formation')


@pytest.mark.parametrize('centre', CENTRES)
def test_theorem_3_1_runs_on_trajectories_that_point_backwards_in_the_centre_frame(
    centre: str,
) -> None:
    """V never increases (eq. (10)) and the desired heading stays continuous; the fast cases
    track within 30 s (the slow ones converge at a rate that scales with v^d)."""
    data = paper_mapping('paper_tracking_connected')
    data.update(duration=30.0, perturbations=[], virtual_centre=dict(CENTRES[centre]))
    run = simulate_sampled(parse_scenario(data, centre))
    assert not run.diverged
    assert np.all(np.diff(run.V) <= 1e-9 * run.V[0])
    assert run.V[-1] < 0.1 * run.V[0]
    assert np.all(np.abs(np.diff(run.heading_errors + run.poses[:, 2, :], axis=0)) < 0.05)
    if centre in FAST:
        err = max_tracking_error(run)
        assert err[-1] < 1e-3 * err[0]
        assert np.max(np.abs(run.heading_errors[-1])) < 0.05
