"""formation_ctrl.core.perturbation: the range of a /perturb request, for client and simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_ctrl.core.perturbation import (
    MAX_ROBOT_ID,
    MAX_SHIFT,
    MAX_TURN,
    Displacement,
    PerturbationRangeError,
    check_displacement,
    check_robot_id,
)


@pytest.mark.parametrize(
    ('request_', 'expected'),
    [
        ((1, 0.5, -0.25, 0.1), Displacement(1, 0.5, -0.25, 0.1)),
        ((MAX_ROBOT_ID, MAX_SHIFT, -MAX_SHIFT, -MAX_TURN), (MAX_ROBOT_ID, 1e3, -1e3, -3.0)),
        ((np.uint32(7), np.float64(1.0), 2, np.int64(-3)), (7, 1.0, 2.0, -3.0)),
        ((3, 0, 0), (3, 0.0, 0.0, 0.0)),
    ],
)
def test_a_request_in_range_comes_back_as_plain_numbers(request_, expected):
    got = check_displacement(*request_)
    assert got == expected
    assert all(type(v) is float for v in got[1:]) and type(got.robot_id) is int


@pytest.mark.parametrize(
    ('robot_id', 'match'),
    [
        (0, r'robot_id=0 is not a robot id: ids are unsigned 32-bit integers 1\.\.4294967295'),
        (-1, 'robot_id=-1 is not a robot id'),
        (2**32, 'robot_id=4294967296 is not a robot id'),
        (4294967297, 'robot_id=4294967297 is not a robot id'),  # not wrapped to robot 1
        (12345678901234567890, 'robot_id=12345678901234567890 is not a robot id'),
        (10**400, r'robot_id=\d+\.\.\.\d+ is not a robot id'),
        (1.0, 'robot_id=1.0 is not an integer'),
        (True, 'robot_id=True is not an integer'),
        ('1', "robot_id='1' is not an integer"),
    ],
)
def test_a_robot_id_outside_the_unsigned_32_bit_range_is_refused_never_wrapped(robot_id, match):
    with pytest.raises(PerturbationRangeError, match=match):
        check_robot_id(robot_id)


@pytest.mark.parametrize(
    ('dx', 'dy', 'dtheta', 'match'),
    [
        (1e308, 0.0, 0.0, r'dx=1e\+308 is out of range: \|dx\| <= 1000 m'),
        (0.0, -1000.5, 0.0, r'dy=-1000.5 is out of range: \|dy\| <= 1000 m'),
        (0.0, 0.0, 3.01, r'dtheta=3.01 is out of range: \|dtheta\| <= 3 rad'),
        (math.nan, 0.0, 0.0, 'dx=nan is not a finite number'),
        (0.0, math.inf, 0.0, 'dy=inf is not a finite number'),
        (0.0, 0.0, -math.inf, 'dtheta=-inf is not a finite number'),
        (10**400, 0.0, 0.0, 'is too large for a float'),
        ('1', 0.0, 0.0, "dx='1' is not a number"),
        (0.0, None, 0.0, 'dy=None is not a number'),
        (0.0, 0.0, False, 'dtheta=False is not a number'),
    ],
)
def test_a_displacement_that_is_not_finite_and_bounded_is_refused_naming_it(dx, dy, dtheta, match):
    with pytest.raises(PerturbationRangeError, match=match):
        check_displacement(1, dx, dy, dtheta)


def test_the_bounds_keep_every_request_finite_and_are_errors_of_the_project():
    assert MAX_ROBOT_ID == np.iinfo(np.uint32).max
    assert math.isfinite(MAX_SHIFT * MAX_SHIFT + MAX_TURN * MAX_TURN)
    assert issubclass(PerturbationRangeError, ValueError)
