"""The observer's markers (formation_ctrl.ros.markers): what is drawn, and when."""

from __future__ import annotations

import math

import numpy as np
import pytest
from visualization_msgs.msg import Marker

from formation_ctrl.ros.markers import (
    MarkerStyle,
    Snapshot,
    ViewSampler,
    clear_markers,
    formation_markers,
    header_stamp_ns,
    odometry_pose,
    robot_colour,
    sigma_colour,
)

PERIOD = 5_000_000  # 200 Hz


def snapshot(**changes: object) -> Snapshot:
    fields: dict[str, object] = {
        't_ns': 2_500_000_000,
        'robot_ids': (1, 2, 3),
        'poses': np.array([[0.0, 1.0, 2.0], [0.0, 0.5, -0.5], [0.0, math.pi / 2, -1.0]]),
        'errors': np.array([[0.1, 0.1, -0.4], [0.0, 0.2, 0.0]]),
        'centre': (1.0, 0.0, 0.3),
        'edges': ((1, 2), (2, 3)),
        'trails': tuple(np.array([[0.0, 0.1], [0.0, 0.1]]) + c for c in range(3)),
        'lyapunov': 0.125,
    }
    fields.update(changes)
    return Snapshot(**fields)  # type: ignore[arg-type]


def by_ns(markers: list[Marker]) -> dict[str, list[Marker]]:
    out: dict[str, list[Marker]] = {}
    for m in markers:
        out.setdefault(m.ns, []).append(m)
    return out


def yaw(m: Marker) -> float:
    return 2.0 * math.atan2(m.pose.orientation.z, m.pose.orientation.w)


def test_every_robot_is_an_arrow_at_its_pose_in_its_colour_stamped_with_the_step() -> None:
    s = snapshot()
    robots = by_ns(formation_markers(s).markers)['robots']
    assert [m.id for m in robots] == [1, 2, 3]
    for col, m in enumerate(robots):
        assert (m.type, m.action, m.header.frame_id) == (Marker.ARROW, Marker.ADD, 'world')
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (2, 500_000_000)
        assert (m.pose.position.x, m.pose.position.y) == (s.poses[0, col], s.poses[1, col])
        assert yaw(m) == pytest.approx(s.poses[2, col], abs=1e-12)
        assert (m.color.r, m.color.g, m.color.b) == pytest.approx(robot_colour(col))


def test_desired_positions_are_the_pose_plus_the_tracking_error() -> None:
    s = snapshot()
    desired = by_ns(formation_markers(s).markers)['desired']
    got = np.array([(m.pose.position.x, m.pose.position.y) for m in desired]).T
    np.testing.assert_allclose(got, s.poses[:2] + s.errors, atol=1e-15)
    assert all(m.type == Marker.SPHERE and 0 < m.color.a < 1 for m in desired)


def test_edges_join_the_robots_and_are_coloured_by_the_coordination_error() -> None:
    s = snapshot()
    (edges,) = by_ns(formation_markers(s).markers)['edges']
    assert edges.type == Marker.LINE_LIST
    assert [(p.x, p.y) for p in edges.points] == [(0.0, 0.0), (1.0, 0.5), (1.0, 0.5), (2.0, -0.5)]
    sigma_12 = math.hypot(0.0, -0.2)  # e_1 - e_2 = (0, -0.2)
    sigma_23 = math.hypot(0.5, 0.2)
    assert s.sigma(1, 2) == pytest.approx(sigma_12)
    colours = [(c.r, c.g, c.b) for c in edges.colors]
    assert colours == [
        pytest.approx(sigma_colour(v)) for v in (sigma_12, sigma_12, sigma_23, sigma_23)
    ]
    labels = by_ns(formation_markers(s).markers)['edge_labels']
    assert [m.text for m in labels] == [f'{sigma_12:.3g} m', f'{sigma_23:.3g} m']


@pytest.mark.parametrize(
    ('value', 'colour'),
    [
        (0.0, (0.0, 0.8, 0.0)),
        (0.01, (0.0, 0.8, 0.0)),
        (0.1, (1.0, 0.8, 0.0)),  # half way on the log scale: yellow
        (1.0, (1.0, 0.0, 0.0)),
        (50.0, (1.0, 0.0, 0.0)),
        (math.nan, (1.0, 0.0, 0.0)),
    ],
)
def test_the_edge_colour_runs_from_green_to_red_on_a_log_scale(
    value: float, colour: tuple
) -> None:
    assert sigma_colour(value, MarkerStyle(sigma_good=0.01, sigma_bad=1.0)) == pytest.approx(
        colour
    )


def test_trails_pass_through_the_recent_positions_and_the_centre_is_drawn() -> None:
    s = snapshot()
    ns = by_ns(formation_markers(s).markers)
    for col, trail in enumerate(ns['trails']):
        assert trail.type == Marker.LINE_STRIP
        assert [(p.x, p.y) for p in trail.points] == [(col, col), (0.1 + col, 0.1 + col)]
    (centre,) = ns['virtual_centre']
    assert (centre.pose.position.x, centre.pose.position.y) == (1.0, 0.0)
    assert yaw(centre) == pytest.approx(0.3)
    assert ns['info'][0].text == 't = 2.50 s, V = 0.125'


def test_without_a_centre_or_v_the_markers_leave_them_out() -> None:
    ns = by_ns(formation_markers(snapshot(centre=None, lyapunov=None)).markers)
    assert 'virtual_centre' not in ns
    assert ns['info'][0].text == 't = 2.50 s'


def test_clearing_deletes_every_marker() -> None:
    (m,) = clear_markers().markers
    assert m.action == Marker.DELETEALL


def feed(sampler: ViewSampler, k: int, ids: tuple[int, ...] = (1, 2), error: bool = True) -> None:
    for i in ids:
        sampler.add_pose(i, k * PERIOD, float(k), float(i), 0.0)
        if error:
            sampler.add_error(i, k * PERIOD, 0.01 * i, 0.0)


def test_a_snapshot_is_due_once_per_tick_at_the_newest_complete_step() -> None:
    sampler = ViewSampler((1, 2), [(1, 2)], PERIOD, every=10)
    shown = []
    for k in range(35):
        feed(sampler, k)
        snap = sampler.snapshot()
        if snap is not None:
            shown.append(snap.t_ns // PERIOD)
    assert shown == [0, 10, 20, 30]


def test_a_step_is_shown_only_when_every_robot_has_its_pose_and_error() -> None:
    sampler = ViewSampler((1, 2), [], PERIOD, every=10)
    feed(sampler, 0, ids=(1,))
    assert sampler.snapshot() is None
    feed(sampler, 0, ids=(2,), error=False)
    assert sampler.snapshot() is None
    sampler.add_error(2, 0, 0.0, 0.5)
    snap = sampler.snapshot()
    assert snap is not None
    np.testing.assert_array_equal(snap.errors, [[0.01, 0.0], [0.0, 0.5]])


def test_a_lost_tick_step_is_replaced_by_the_next_complete_one() -> None:
    sampler = ViewSampler((1, 2), [], PERIOD, every=10)
    feed(sampler, 0)
    assert sampler.snapshot() is not None
    for k in range(1, 14):
        feed(sampler, k, ids=(1, 2) if k != 10 else (1,))
        snap = sampler.snapshot()
        assert snap is None or snap.t_ns // PERIOD == 11
    assert sampler.last_step == 11


def test_trails_keep_the_last_ticks_and_late_samples_are_ignored() -> None:
    sampler = ViewSampler((1, 2), [], PERIOD, every=1, trail_ticks=3)
    for k in range(6):
        feed(sampler, k)
        sampler.snapshot()
    feed(sampler, 2)  # a late duplicate of a shown step
    assert sampler.snapshot() is None
    feed(sampler, 6)
    snap = sampler.snapshot()
    assert snap is not None
    np.testing.assert_array_equal(snap.trails[0], [[4.0, 5.0, 6.0], [1.0, 1.0, 1.0]])


def test_stamps_between_steps_and_unknown_robots_are_ignored() -> None:
    sampler = ViewSampler((1,), [(1, 9)], PERIOD, every=1)
    assert sampler.edges == ()
    sampler.add_pose(1, PERIOD // 2, 0.0, 0.0, 0.0)
    sampler.add_error(1, PERIOD // 2, 0.0, 0.0)
    sampler.add_pose(9, 0, 0.0, 0.0, 0.0)
    assert sampler.snapshot() is None


def test_v_is_the_sum_of_the_shares_of_the_newest_step_with_all_of_them() -> None:
    sampler = ViewSampler((1, 2), [], PERIOD, every=10)
    sampler.add_share(1, 0, 0.5)
    sampler.add_share(2, 0, 0.25)
    sampler.add_share(1, 10 * PERIOD, 0.125)
    feed(sampler, 0)
    assert sampler.lyapunov() == (0, 0.75)
    snap = sampler.snapshot()
    assert snap is not None and snap.lyapunov == 0.75
    sampler.add_share(2, 10 * PERIOD, 0.125)
    assert sampler.lyapunov() == (10, 0.25)
    assert sampler.lyapunov(up_to=9) == (0, 0.75)


def test_the_centre_published_ahead_waits_for_its_step() -> None:
    sampler = ViewSampler((1,), [], PERIOD, every=1)
    for k in range(5):
        sampler.add_centre(k * PERIOD, float(k), 0.0, 0.0)
    feed(sampler, 3, ids=(1,))
    snap = sampler.snapshot()
    assert snap is not None and snap.centre == (3.0, 0.0, 0.0)
    feed(sampler, 4, ids=(1,))
    later = sampler.snapshot()
    assert later is not None and later.centre == (4.0, 0.0, 0.0)


@pytest.mark.parametrize(('every', 'period'), [(0, PERIOD), (1, 0)])
def test_a_sampler_needs_a_positive_tick_and_period(every: int, period: int) -> None:
    with pytest.raises(ValueError, match='must be >= 1'):
        ViewSampler((1,), [], period, every)


def test_only_samples_a_snapshot_can_still_show_are_wanted() -> None:
    sampler = ViewSampler((1,), [], PERIOD, every=10)
    assert sampler.wants(0) and sampler.wants(3 * PERIOD) and not sampler.wants(PERIOD // 2)
    feed(sampler, 0, ids=(1,))
    assert sampler.snapshot() is not None
    assert [k for k in range(25) if sampler.wants(k * PERIOD)] == list(range(10, 25))
    assert [k for k in range(25) if sampler.wants_centre(k * PERIOD)] == [10, 20]


@pytest.mark.parametrize('little_endian', [True, False])
def test_the_header_stamp_is_read_from_the_serialized_bytes(little_endian: bool) -> None:
    from rclpy.serialization import serialize_message

    from formation_ctrl.ros.convert import time_msg
    from formation_msgs.msg import TrackingError

    msg = TrackingError(robot_id=2, step=7)
    msg.header.stamp = time_msg(12_345_000_000)
    data = serialize_message(msg)
    if not little_endian:  # the same stamp in a big-endian CDR encapsulation
        head = bytes([0, 0, 0, 0]) + (12).to_bytes(4, 'big') + (345_000_000).to_bytes(4, 'big')
        data = head + data[12:]
    assert header_stamp_ns(data) == 12_345_000_000
    with pytest.raises(ValueError, match='too short to hold a stamp'):
        header_stamp_ns(data[:8])


@pytest.mark.parametrize(('lost', 'shown'), [(None, 30), (30, 31), (31, 30)])
def test_from_a_batch_the_newest_tick_reached_is_shown_or_the_first_step_after_it(
    lost: int | None, shown: int
) -> None:
    sampler = ViewSampler((1, 2), [], PERIOD, every=10)
    for k in range(35):
        feed(sampler, k, ids=(1, 2) if k != lost else (1,))
    snap = sampler.snapshot()
    assert snap is not None and snap.t_ns == shown * PERIOD
    assert sampler.snapshot() is None  # nothing newer until the next tick
    feed(sampler, 40)
    later = sampler.snapshot()
    assert later is not None and later.t_ns == 40 * PERIOD


@pytest.mark.parametrize('frame', ['', 'w', 'wor', 'world', 'world_', 'a/very/long/frame'])
@pytest.mark.parametrize('child', ['', 'r', 'robot1/base_link', 'robot12/base_link_'])
def test_the_pose_read_from_odometry_bytes_is_the_decoded_one(frame: str, child: str) -> None:
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    from formation_ctrl.ros.convert import fill_odometry

    msg = fill_odometry(Odometry(), 3_005_000_000, np.array([1.25, -7.5, 2.9]), 0.4, -0.1)
    msg.header.frame_id, msg.child_frame_id = frame, child
    msg.pose.covariance[0] = 123.0  # never read as a pose
    t_ns, x, y, yaw = odometry_pose(serialize_message(msg))
    assert (t_ns, x, y) == (3_005_000_000, 1.25, -7.5)
    assert yaw == pytest.approx(2.9, abs=1e-12)
