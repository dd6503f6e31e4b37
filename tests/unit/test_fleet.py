"""The simulated fleet without ROS: perturbation requests, steps along exact arcs, displacing."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from formation_ctrl.core.kinematics import arc_step
from unicycle_sim.errors import PerturbationError, SimError
from unicycle_sim.fleet import Fleet, check_perturbation

IDS = (1, 2, 3)
POSES = np.array([[4.65, -2.24, -2.43], [-1.28, -3.73, 0.97], [0.43, 0.62, 0.52]])


def _fleet() -> Fleet:
    return Fleet(IDS, POSES)


def _integrate(pose: np.ndarray, pieces: list[tuple[float, float, float, float]]) -> np.ndarray:
    """solve_ivp of eq. (1) under the piecewise-constant input ``(v, omega)`` on [t_a, t_b]."""
    q = np.array(pose, dtype=np.float64)
    for v, omega, t_a, t_b in pieces:
        if t_b <= t_a:
            continue
        sol = solve_ivp(
            lambda _t, s, v=v, omega=omega: [v * np.cos(s[2]), v * np.sin(s[2]), omega],
            (t_a, t_b),
            q,
            method='DOP853',
            rtol=1e-12,
            atol=1e-13,
        )
        q = sol.y[:, -1]
    return q


# --- check_perturbation -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('robot_id', 'dx', 'dy', 'dtheta', 'expected'),
    [
        (1, 1.0, -0.5, 0.0, (1, 1.0, -0.5, 0.0)),
        (3, 0, 2, -1, (3, 0.0, 2.0, -1.0)),
        (np.int64(2), np.float64(0.25), np.float32(0.5), np.int32(3), (2, 0.25, 0.5, 3.0)),
        (np.uint8(1), np.float16(-1.5), 1e3, -1e-300, (1, -1.5, 1e3, -1e-300)),
        (2, -0.0, 0.0, 2.5, (2, -0.0, 0.0, 2.5)),
        (3, -1e3, 1e3, -3.0, (3, -1e3, 1e3, -3.0)),
    ],
)
def test_a_valid_perturbation_is_returned_as_plain_python_numbers(
    robot_id: object,
    dx: object,
    dy: object,
    dtheta: object,
    expected: tuple[int, float, float, float],
) -> None:
    got = check_perturbation(IDS, robot_id, dx, dy, dtheta)
    assert got == expected
    assert [type(value) for value in got] == [int, float, float, float]


@pytest.mark.parametrize('robot_id', [4, 99, np.int64(7), np.uint32(2**32 - 1)])
def test_an_unknown_robot_is_rejected_with_the_robots_that_exist(robot_id: object) -> None:
    with pytest.raises(
        PerturbationError,
        match=re.escape(f'unknown robot {robot_id} (this simulation has robots 1, 2, 3)'),
    ):
        check_perturbation(IDS, robot_id, 0.0, 0.0, 0.0)


@pytest.mark.parametrize('robot_id', [0, -1, 2**32, 2**32 + 1, 2**64 + 1])
def test_a_robot_id_outside_the_unsigned_32_bit_range_is_refused_never_wrapped(
    robot_id: int,
) -> None:
    """2**32 + 1 wrapped to 32 bits would be robot 1."""
    with pytest.raises(
        PerturbationError,
        match=re.escape(f'robot_id={robot_id} is not a robot id: ids are unsigned 32-bit'),
    ):
        check_perturbation(IDS, robot_id, 0.0, 0.0, 0.0)


@pytest.mark.parametrize('robot_id', [True, False, np.True_, 1.0, '1', None, 2.5, [1]])
def test_a_robot_id_that_is_not_an_integer_is_rejected_by_value(robot_id: object) -> None:
    with pytest.raises(
        PerturbationError, match=re.escape(f'robot_id={robot_id!r} is not an integer')
    ):
        check_perturbation(IDS, robot_id, 0.0, 0.0, 0.0)


@pytest.mark.parametrize('name', ['dx', 'dy', 'dtheta'])
@pytest.mark.parametrize(
    'value', [math.nan, math.inf, -math.inf, np.float64(np.nan), np.float32(np.inf)]
)
def test_a_displacement_that_is_not_finite_is_rejected_by_name_and_value(
    name: str, value: float
) -> None:
    args = {'dx': 0.0, 'dy': 0.0, 'dtheta': 0.0, name: value}
    with pytest.raises(
        PerturbationError, match=re.escape(f'{name}={float(value)!r} is not a finite number')
    ):
        check_perturbation(IDS, 1, **args)


@pytest.mark.parametrize(
    ('name', 'value', 'bound'),
    [
        ('dx', math.nextafter(1e3, math.inf), '1000 m'),
        ('dy', -1e300, '1000 m'),
        ('dx', 1.7976931348623157e308, '1000 m'),
        ('dtheta', math.nextafter(3.0, math.inf), '3 rad'),
        ('dtheta', -1e4, '3 rad'),
    ],
)
def test_a_displacement_beyond_the_range_is_rejected_by_name_and_bound(
    name: str, value: float, bound: str
) -> None:
    args = {'dx': 0.0, 'dy': 0.0, 'dtheta': 0.0, name: value}
    with pytest.raises(
        PerturbationError,
        match=re.escape(f'{name}={value:g} is out of range: |{name}| <= {bound}'),
    ):
        check_perturbation(IDS, 1, **args)


@pytest.mark.parametrize('name', ['dx', 'dy', 'dtheta'])
@pytest.mark.parametrize('value', ['1.0', 'nan', '', None, True, np.False_, 1j, [0.5], b'1'])
def test_a_displacement_that_is_not_a_number_is_rejected_by_name_and_value(
    name: str, value: object
) -> None:
    args = {'dx': 0.0, 'dy': 0.0, 'dtheta': 0.0, name: value}
    with pytest.raises(PerturbationError, match=re.escape(f'{name}={value!r} is not a number')):
        check_perturbation(IDS, 2, **args)


def test_an_integer_displacement_too_large_for_a_float_is_a_perturbation_error() -> None:
    with pytest.raises(PerturbationError, match='dx='):
        check_perturbation(IDS, 1, 10**400, 0.0, 0.0)


def test_the_robot_is_checked_before_the_displacement() -> None:
    with pytest.raises(PerturbationError, match='unknown robot 8'):
        check_perturbation(IDS, 8, math.nan, 'x', None)


def test_a_perturbation_error_is_a_sim_error_and_a_value_error() -> None:
    with pytest.raises(PerturbationError) as info:
        check_perturbation(IDS, 1, math.nan, 0.0, 0.0)
    assert isinstance(info.value, SimError) and isinstance(info.value, ValueError)


# --- Fleet: construction ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('ids', 'poses', 'shape'),
    [
        ((1, 2, 3), np.zeros((3, 2)), (3, 2)),
        ((1, 2), np.zeros((2, 3)), (2, 3)),
        ((1,), np.zeros(3), (3,)),
        ((1, 2, 3), np.zeros((3, 3, 1)), (3, 3, 1)),
        ((), np.zeros((3, 1)), (3, 1)),
    ],
)
def test_initial_poses_of_the_wrong_shape_are_rejected_with_both_shapes(
    ids: tuple[int, ...], poses: np.ndarray, shape: tuple[int, ...]
) -> None:
    with pytest.raises(
        ValueError, match=re.escape(f'initial_poses has shape {shape}, need (3, {len(ids)})')
    ):
        Fleet(ids, poses)


def test_a_new_fleet_holds_copies_of_its_poses_and_zero_commands() -> None:
    source = POSES.copy()
    ids: list[Any] = [np.int64(1), 2, 3]  # numpy integers are accepted as ids
    fleet = Fleet(ids, source)
    source[:] = 0.0
    assert fleet.robot_ids == IDS and all(type(i) is int for i in fleet.robot_ids)
    assert [fleet.column(i) for i in IDS] == [0, 1, 2]
    np.testing.assert_array_equal(fleet.poses, POSES)
    assert fleet.poses.dtype == np.float64
    np.testing.assert_array_equal(fleet.commands, np.zeros((2, 3)))
    np.testing.assert_array_equal(fleet.pose(2), POSES[:, 1])


def test_the_poses_and_commands_properties_return_copies() -> None:
    fleet = _fleet()
    fleet.step([[0.4, 0.0, 0.0], [0.1, 0.0, 0.0]], 0.0)
    poses, commands, pose = fleet.poses, fleet.commands, fleet.pose(3)
    poses[:] = 99.0
    commands[:] = 99.0
    pose[:] = 99.0
    np.testing.assert_array_equal(fleet.poses, POSES)
    np.testing.assert_array_equal(fleet.commands, [[0.4, 0.0, 0.0], [0.1, 0.0, 0.0]])
    assert fleet.poses is not fleet.poses


# --- Fleet: lockstep ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('v', 'omega', 'dt'), [(0.4, 0.13, 0.005), (-0.7, 2.5, 0.3), (1.0, 0.0, 2.0), (0.2, 6.0, 3.0)]
)
def test_a_step_of_one_moving_robot_is_its_exact_arc_and_leaves_the_others(
    v: float, omega: float, dt: float
) -> None:
    fleet = _fleet()
    fleet.step([[0.0, v, 0.0], [0.0, omega, 0.0]], dt)
    np.testing.assert_allclose(
        fleet.pose(2), arc_step(POSES[:, 1], v, omega, dt), rtol=0, atol=1e-15
    )
    np.testing.assert_allclose(
        fleet.pose(2), _integrate(POSES[:, 1], [(v, omega, 0.0, dt)]), atol=1e-9
    )
    np.testing.assert_array_equal(fleet.poses[:, [0, 2]], POSES[:, [0, 2]])


def test_steps_along_the_same_command_equal_one_arc_of_their_total_length() -> None:
    fleet = _fleet()
    u = [[0.0, 0.0, 0.6], [0.0, 0.0, -1.1]]
    for _ in range(20):
        fleet.step(u, 0.1)
    np.testing.assert_allclose(fleet.pose(3), arc_step(POSES[:, 2], 0.6, -1.1, 2.0), atol=1e-12)


def test_a_lockstep_step_moves_every_robot_along_its_own_arc() -> None:
    fleet = _fleet()
    u = np.array([[0.4, -0.7, 1e-3], [0.13, 2.5, 0.0]])
    dt = 0.005
    fleet.step(u, dt)
    for col, rid in enumerate(IDS):
        expected = arc_step(POSES[:, col], u[0, col], u[1, col], dt)
        np.testing.assert_allclose(fleet.pose(rid), expected, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(fleet.poses, arc_step(POSES, u[0], u[1], dt))
    np.testing.assert_array_equal(fleet.commands, u)


def test_a_lockstep_step_keeps_a_copy_of_the_commands() -> None:
    fleet = _fleet()
    u = np.array([[0.4, 0.5, 0.6], [0.1, 0.2, 0.3]])
    fleet.step(u, 0.01)
    u[:] = 0.0
    np.testing.assert_array_equal(fleet.commands, [[0.4, 0.5, 0.6], [0.1, 0.2, 0.3]])


def test_many_lockstep_steps_equal_the_integral_of_the_sampled_input() -> None:
    fleet = _fleet()
    rng = np.random.default_rng(5)
    dt = 0.05
    schedule = rng.uniform((-1.0, -2.0), (1.0, 2.0), (40, 3, 2))  # (step, robot, (v, omega))
    for k in range(40):
        fleet.step(schedule[k].T, dt)
    for col, rid in enumerate(IDS):
        pieces = [(*schedule[k, col].tolist(), k * dt, (k + 1) * dt) for k in range(40)]
        expected = _integrate(POSES[:, col], pieces)
        np.testing.assert_allclose(fleet.pose(rid), expected, rtol=0, atol=1e-9)


# --- Fleet: displacements -----------------------------------------------------------------------


def test_displacing_a_robot_returns_its_new_pose_and_changes_only_that_robot() -> None:
    fleet = _fleet()
    fleet.step([[0.0, 0.5, 0.0], [0.0, 0.5, 0.0]], 0.0)
    new = fleet.displace(2, 1.0, -0.5, 0.25)
    expected = POSES[:, 1] + (1.0, -0.5, 0.25)
    np.testing.assert_array_equal(new, expected)
    np.testing.assert_array_equal(fleet.pose(2), expected)
    np.testing.assert_array_equal(fleet.poses[:, [0, 2]], POSES[:, [0, 2]])
    np.testing.assert_array_equal(fleet.commands[:, 1], [0.5, 0.5])


def test_the_pose_returned_by_a_displacement_is_a_copy() -> None:
    fleet = _fleet()
    new = fleet.displace(1, 0.1, 0.2, 0.3)
    new[:] = 0.0
    np.testing.assert_allclose(fleet.pose(1), POSES[:, 0] + (0.1, 0.2, 0.3), atol=0)


def test_a_heading_displacement_is_not_wrapped() -> None:
    fleet = _fleet()
    assert fleet.displace(3, 0.0, 0.0, 3 * math.pi)[2] == pytest.approx(0.52 + 3 * math.pi)
