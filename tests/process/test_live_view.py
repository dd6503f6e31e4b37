"""The live view of a real lockstep run: /tf, /tf_static, markers, V, |sigma_ij|, and the
Foxglove WebSocket server seen by an independent protocol client.

One run (module fixture) of paper_tracking_connected in lockstep with the view (run.sh --view:
observer and viewer); a probe records the ROS topics, a Foxglove client subscribed to some
channels records what the server relays; the tests check both against the run's scenario and
the centralised reference (the view must leave the lockstep run exactly the reference).
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Float64, Float64MultiArray
from visualization_msgs.msg import MarkerArray

from formation_ctrl.core.reference import RunResult, simulate_sampled
from formation_ctrl.core.scenario import Scenario, load_scenario
from formation_ctrl.launch.spec import StackSpec, processes
from formation_ctrl.ros.convert import stamp_ns
from formation_ctrl.ros.tf import desired_poses
from tf2_msgs.msg import TFMessage

from .conftest import CONFIG, Probe, Stack, _domain_id
from .foxglove_client import FoxgloveClient
from .stack_helpers import StackRecorder

DURATION = 8.0
#: Viewer ticks: 20 Hz of sim time on a 200 Hz control grid.
EVERY = 10
WATCHED = ('/robot1/odom', '/tf', '/tf_static', '/markers', '/coordination_errors')


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


@dataclass
class Run:
    scenario: Scenario
    reference: RunResult
    recorder: StackRecorder
    topics: dict[str, list[Any]]
    client: FoxgloveClient
    tf_publishers: list[Any] = field(default_factory=list)
    sim_code: int | None = None
    logs: str = ''


def _connect(url: str, timeout: float) -> FoxgloveClient:
    end = time.monotonic() + timeout
    while True:
        client = FoxgloveClient(url)
        try:
            return client.__enter__()
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.2)


def _drain(probe: Probe, client: FoxgloveClient, lists: list[list[Any]]) -> None:
    """Take what is still queued until nothing new arrives for a second (at most a minute)."""
    end = time.monotonic() + 60
    quiet_since = time.monotonic()
    counts = [len(x) for x in lists]
    while time.monotonic() - quiet_since < 1.0 and time.monotonic() < end:
        probe.spin_for(0.1)
        client.pump(0.02)
        now = [len(x) for x in lists]
        if now != counts:
            counts, quiet_since = now, time.monotonic()


@pytest.fixture(scope='module')
def run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    tmp = tmp_path_factory.mktemp('live_view')
    domain = _domain_id()
    stack, probe = Stack(tmp, domain), Probe(domain)
    path = CONFIG / 'paper_tracking_connected.yaml'
    scenario = load_scenario(path)
    port = free_port()
    spec = StackSpec.create(
        path,
        lockstep=True,
        duration=DURATION,
        record=False,
        view=True,
        logs=tmp,
        wait_for=('/test_probe',),
        params=[f'viewer:port:={port}'],
    )
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    topics = {
        '/tf': probe.collect(TFMessage, '/tf', depth=10_000),
        '/tf_static': probe.collect(TFMessage, '/tf_static', transient_local=True),
        '/markers': probe.collect(MarkerArray, '/markers', depth=10_000),
        '/lyapunov': probe.collect(Float64, '/lyapunov', depth=10_000),
        '/coordination_errors': probe.collect(
            Float64MultiArray, '/coordination_errors', depth=10_000
        ),
    }
    client: FoxgloveClient | None = None
    try:
        stack.launch(processes(spec))
        client = _connect(f'ws://127.0.0.1:{port}', 60)
        assert client is not None
        watched = client
        watched.wait_for(
            lambda: all(t in watched.got.channels for t in WATCHED), 60, f'channels {WATCHED}'
        )
        for topic in WATCHED:
            watched.subscribe(topic)
        sim = stack.procs['sim']
        end = time.monotonic() + 300
        while sim.poll() is None and time.monotonic() < end:
            probe.spin_for(0.02)
            watched.pump(0.02)
        steps = round(DURATION * 1e9) // scenario.period_ns + 1
        probe.wait_for(
            lambda: all(
                len(recorder.raw[f'/robot{i}/{t}']) >= steps
                for i in scenario.robot_ids
                for t in ('odom', 'tracking_error')
            ),
            120,
            'every odometry and tracking error of the run',
        )
        _drain(probe, watched, [*topics.values(), *recorder.raw.values()])
        result = Run(
            scenario,
            simulate_sampled(scenario, t_end=DURATION),
            recorder,
            topics,
            watched,
            tf_publishers=probe.node.get_publishers_info_by_topic('/tf'),
            sim_code=sim.poll(),
            logs=stack.logs(),
        )
        yield result
    finally:
        if client is not None:
            client.__exit__(None, None, None)
        stack.stop_all()
        probe.close()
        assert not stack.survivors(), stack.survivors()


def test_the_run_with_the_view_is_still_exactly_the_reference(run: Run) -> None:
    assert run.sim_code == 0, run.logs
    for col, i in enumerate(run.scenario.robot_ids):
        t, poses = run.recorder.poses(i)
        np.testing.assert_array_equal(t, run.reference.t)
        assert np.max(np.abs(poses - run.reference.poses[:, :, col])) < 1e-9


def test_tf_publishers_use_upstreams_tf2_msgs_type_hash(run: Run) -> None:
    upstream = get_typestore(Stores.ROS2_JAZZY).hash_rihs01('tf2_msgs/msg/TFMessage')
    assert run.tf_publishers, 'no /tf publisher seen'
    assert {str(info.topic_type_hash) for info in run.tf_publishers} == {upstream}
    assert {info.node_name for info in run.tf_publishers} >= {'virtual_center'}


def _yaw(q: Any) -> float:
    return 2.0 * math.atan2(q.z, q.w)


def test_the_reference_frames_come_every_tick_with_the_sim_time_of_their_state(run: Run) -> None:
    centre = [m for m in run.topics['/tf'] if m.transforms[0].child_frame_id == 'virtual_centre']
    stamps = [stamp_ns(m.transforms[0].header.stamp) for m in centre]
    period = run.scenario.period_ns
    assert stamps == sorted(set(stamps)) and len(stamps) >= 0.9 * DURATION * 20
    assert all(s % (EVERY * period) == 0 for s in stamps)
    offsets = [r.offset for r in run.scenario.robots]
    for msg in centre[:: max(1, len(centre) // 20)]:
        world_centre, *desired = msg.transforms
        t = stamp_ns(world_centre.header.stamp) * 1e-9
        ref = run.scenario.virtual_centre.reference(t)
        p = world_centre.transform
        assert (p.translation.x, p.translation.y) == pytest.approx(tuple(ref.position), abs=1e-12)
        expected = desired_poses(ref, offsets, t)
        for col, (i, frame) in enumerate(zip(run.scenario.robot_ids, desired, strict=True)):
            assert (frame.header.frame_id, frame.child_frame_id) == (
                'virtual_centre',
                f'robot{i}/desired',
            )
            c, s = math.cos(ref.theta), math.sin(ref.theta)
            lx, ly = frame.transform.translation.x, frame.transform.translation.y
            world = (ref.position[0] + c * lx - s * ly, ref.position[1] + s * lx + c * ly)
            assert world == pytest.approx(tuple(expected[:2, col]), abs=1e-9)


def test_the_static_frame_reaches_a_late_subscriber(run: Run) -> None:
    (msg,) = run.topics['/tf_static'][:1]
    (transform,) = msg.transforms
    assert (transform.header.frame_id, transform.child_frame_id) == ('map', 'world')


def test_markers_show_the_odometry_and_desired_positions_of_their_step(run: Run) -> None:
    arrays = run.topics['/markers']
    shown = [a for a in arrays if any(m.ns == 'robots' for m in a.markers)]
    assert len(shown) >= 0.5 * DURATION * 20, f'{len(shown)} marker arrays'
    period = run.scenario.period_ns
    steps = []
    for array in shown:
        robots = {m.id: m for m in array.markers if m.ns == 'robots'}
        desired = {m.id: m for m in array.markers if m.ns == 'desired'}
        k, rest = divmod(stamp_ns(next(iter(robots.values())).header.stamp), period)
        assert rest == 0
        steps.append(k)
        for col, i in enumerate(run.scenario.robot_ids):
            pose = run.reference.poses[k, :, col]
            m = robots[i]
            assert (m.pose.position.x, m.pose.position.y) == pytest.approx(
                tuple(pose[:2]), abs=1e-9
            )
            assert math.remainder(
                _yaw(m.pose.orientation) - pose[2], 2 * math.pi
            ) == pytest.approx(0.0, abs=1e-9)
            d = pose[:2] + run.reference.errors[k, :, col]
            assert (desired[i].pose.position.x, desired[i].pose.position.y) == pytest.approx(
                tuple(d), abs=1e-9
            )
    # One array per tick, at the tick's step unless a sample of it was lost or late (the
    # observer listens best effort): then at the next step complete.
    assert all(b >= (a // EVERY + 1) * EVERY for a, b in zip(steps, steps[1:], strict=False))
    assert sum(k % EVERY == 0 for k in steps) >= 0.8 * len(steps)


def test_v_and_the_coordination_errors_are_those_of_the_run(run: Run) -> None:
    ticks = run.reference.V[::EVERY]  # the controllers' status: every 10 steps
    matched = []
    for msg in run.topics['/lyapunov']:
        close = np.flatnonzero(np.abs(ticks - msg.data) <= 1e-9 * np.abs(ticks))
        assert close.size, f'V = {msg.data} is the V of no status step'
        matched.append(int(close[-1]))
    assert len(matched) >= 0.5 * DURATION * 20
    assert matched == sorted(set(matched)) and matched[-1] == ticks.size - 1
    sigma = run.topics['/coordination_errors']
    assert sigma and sigma[-1].layout.dim[0].label == '1-2,2-3'
    e = run.reference.errors[-1]
    expected = [np.hypot(*(e[:, 0] - e[:, 1])), np.hypot(*(e[:, 1] - e[:, 2]))]
    assert list(sigma[-1].data) == pytest.approx(expected, rel=1e-9)


def test_the_foxglove_server_speaks_the_protocol_with_ros2msg_schemas(run: Run) -> None:
    got = run.client.got
    assert run.client.subprotocol == 'foxglove.sdk.v1'
    assert got.server_info is not None and 'time' in got.server_info['capabilities']
    odom = got.channels['/robot1/odom']
    assert (odom['encoding'], odom['schemaName'], odom['schemaEncoding']) == (
        'cdr',
        'nav_msgs/msg/Odometry',
        'ros2msg',
    )
    assert odom['schema'].startswith('std_msgs/Header header')
    assert got.channels['/tf']['schemaName'] == 'tf2_msgs/msg/TFMessage'
    assert got.times and got.times == sorted(got.times)
    assert max(got.times) == round(DURATION * 1e9)


def test_odometry_relayed_live_decodes_to_the_run_with_its_stamps_as_times(run: Run) -> None:
    frames = run.client.got.messages['/robot1/odom']
    assert len(frames) > 200, f'only {len(frames)} odometry messages relayed'
    period = run.scenario.period_ns
    stamps = []
    for log_time, payload in frames:
        msg = deserialize_message(payload, Odometry)
        stamp = stamp_ns(msg.header.stamp)
        assert log_time == stamp
        k, rest = divmod(stamp, period)
        assert rest == 0
        pose = run.reference.poses[k, :, 0]
        p = msg.pose.pose.position
        assert (p.x, p.y) == pytest.approx(tuple(pose[:2]), abs=1e-9)
        stamps.append(stamp)
    assert stamps == sorted(set(stamps)), 'odometry stamps must increase'
    assert stamps[-1] == round(DURATION * 1e9)


def test_tf_markers_and_the_latched_static_frame_are_relayed(run: Run) -> None:
    messages = run.client.got.messages
    tf = [deserialize_message(p, TFMessage) for _, p in messages['/tf']]
    assert {t.child_frame_id for m in tf for t in m.transforms} >= {
        'virtual_centre',
        'robot1/desired',
    }
    (static,) = [deserialize_message(p, TFMessage) for _, p in messages['/tf_static']]
    assert static.transforms[0].child_frame_id == 'world'
    markers = [deserialize_message(p, MarkerArray) for _, p in messages['/markers']]
    assert any(m.ns == 'edges' for array in markers for m in array.markers)
    sigma = [
        deserialize_message(p, Float64MultiArray) for _, p in messages['/coordination_errors']
    ]
    assert sigma and len(sigma[-1].data) == 2


def test_no_process_of_the_run_logged_a_traceback(run: Run) -> None:
    assert 'Traceback' not in run.logs, run.logs
