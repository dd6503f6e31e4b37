"""tf2: our tf2_msgs/TFMessage is upstream's type, and the transforms the stack publishes."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.recording.types import MessageTypes
from formation_ctrl.ros import interfaces as ifc
from formation_ctrl.ros.tf import (
    RobotFrames,
    centre_transforms,
    desired_poses,
    robot_transforms,
    static_transforms,
)

ROOT = Path(__file__).resolve().parents[2]
OUR_MSG = ROOT / 'src' / 'tf2_msgs' / 'msg' / 'TFMessage.msg'
TYPE = 'tf2_msgs/msg/TFMessage'


def _installed_description() -> dict:
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        path = Path(prefix) / 'share' / 'tf2_msgs' / 'msg' / 'TFMessage.json'
        if path.is_file():
            return json.loads(path.read_text())
    pytest.fail('no installed tf2_msgs/msg/TFMessage.json: run scripts/setup.sh')


def test_the_type_hash_rosidl_generated_from_our_msg_is_upstream_jazzys() -> None:
    upstream = get_typestore(Stores.ROS2_JAZZY).hash_rihs01(TYPE)
    hashes = {h['type_name']: h['hash_string'] for h in _installed_description()['type_hashes']}
    assert hashes[TYPE] == upstream
    assert hashes['geometry_msgs/msg/TransformStamped'] == get_typestore(
        Stores.ROS2_JAZZY
    ).hash_rihs01('geometry_msgs/msg/TransformStamped')


def test_our_msg_text_parses_to_upstreams_fields_and_hash() -> None:
    upstream = get_typestore(Stores.ROS2_JAZZY)
    ours = get_typestore(Stores.EMPTY)
    ours.register(
        {
            name: definition
            for name, definition in upstream.fielddefs.items()
            if name.startswith(('geometry_msgs/', 'std_msgs/', 'builtin_interfaces/'))
        }
    )
    ours.register(get_types_from_msg(OUR_MSG.read_text(), TYPE))
    assert ours.fielddefs[TYPE] == upstream.fielddefs[TYPE]
    assert ours.hash_rihs01(TYPE) == upstream.hash_rihs01(TYPE)


def test_a_bag_stores_the_upstream_definition_and_hash() -> None:
    types = MessageTypes()
    assert types.type_hash(TYPE) == get_typestore(Stores.ROS2_JAZZY).hash_rihs01(TYPE)
    assert types.definition(TYPE).startswith('geometry_msgs/TransformStamped[] transforms')


def _pose_of(transform) -> tuple[float, float, float]:
    t = transform.transform
    assert (t.translation.z, t.rotation.x, t.rotation.y) == (0.0, 0.0, 0.0)
    assert math.hypot(t.rotation.z, t.rotation.w) == pytest.approx(1.0, abs=1e-15)
    return t.translation.x, t.translation.y, 2.0 * math.atan2(t.rotation.z, t.rotation.w)


def test_robot_frames_carry_each_pose_and_the_step_stamp() -> None:
    poses = np.array([[0.5, -1.0, 2.0], [1.5, 0.25, -3.0], [0.1, 3.0, -2.5]])
    msg = robot_transforms(poses, (1, 2, 7), 1_250_000_000)
    assert [t.child_frame_id for t in msg.transforms] == [
        'robot1/base_link',
        'robot2/base_link',
        'robot7/base_link',
    ]
    for col, transform in enumerate(msg.transforms):
        assert transform.header.frame_id == 'world'
        assert (transform.header.stamp.sec, transform.header.stamp.nanosec) == (1, 250_000_000)
        x, y, theta = _pose_of(transform)
        assert (x, y) == (poses[0, col], poses[1, col])
        assert math.remainder(theta - poses[2, col], 2 * math.pi) == pytest.approx(0, abs=1e-12)


def test_the_reused_message_equals_a_new_one_each_step() -> None:
    frames = RobotFrames((1, 2))
    for k, poses in enumerate(np.random.default_rng(3).normal(size=(4, 3, 2))):
        before = poses.copy()
        assert frames.fill(poses, k * 5_000_000) == robot_transforms(poses, (1, 2), k * 5_000_000)
        np.testing.assert_array_equal(poses, before)


@pytest.mark.parametrize('shape', [(3, 2), (2, 3), (3,)])
def test_poses_of_the_wrong_shape_are_refused_with_the_shape(shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError, match=r'shape \(3, 3\) for 3 robots'):
        robot_transforms(np.zeros(shape), (1, 2, 3), 0)


def _compose(a: tuple[float, float, float], b: tuple[float, float, float]) -> np.ndarray:
    """The pose b (given in frame a) in a's parent frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array((a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]))


@pytest.mark.parametrize('t', [0.0, 3.7, 25.0])
def test_desired_frames_chained_through_the_virtual_centre_land_on_p_i_d(t: float) -> None:
    scenario = load_scenario(ROOT / 'config' / 'paper_tracking_connected.yaml')
    ref = scenario.virtual_centre.reference(t)
    desired = desired_poses(ref, [r.offset for r in scenario.robots], t)
    msg = centre_transforms(ref, desired, scenario.robot_ids, round(t * 1e9))
    centre, *locals_ = msg.transforms
    assert (centre.header.frame_id, centre.child_frame_id) == ('world', 'virtual_centre')
    assert _pose_of(centre)[:2] == (ref.position[0], ref.position[1])
    for i, local in zip(scenario.robot_ids, locals_, strict=True):
        assert (local.header.frame_id, local.child_frame_id) == (
            'virtual_centre',
            f'robot{i}/desired',
        )
        world = _compose(_pose_of(centre), _pose_of(local))
        state = scenario.desired_state(i, t)
        np.testing.assert_allclose(world[:2], state.position, atol=1e-12)
        assert math.remainder(world[2] - state.theta, 2 * math.pi) == pytest.approx(0, abs=1e-12)


def test_the_static_frame_puts_world_at_map_unchanged() -> None:
    (transform,) = static_transforms().transforms
    assert (transform.header.frame_id, transform.child_frame_id) == (
        ifc.MAP_FRAME,
        ifc.WORLD_FRAME,
    )
    assert _pose_of(transform) == (0.0, 0.0, 0.0)


def test_the_viewer_topics_are_in_the_interface_table_but_not_recorded_by_default() -> None:
    assert ifc.topic_of('/tf') is ifc.TF and ifc.topic_of('/tf_static') is ifc.TF_STATIC
    assert ifc.topic_of('/markers') is ifc.MARKERS
    assert ifc.topic_of('/a/markers', '/a') is ifc.MARKERS  # relative: moves with the stack
    assert ifc.topic_of('/diagnostics', '/a') is ifc.DIAGNOSTICS  # absolute, as tf2's /tf
    assert not set(ifc.VIEWER_TOPICS) & set(ifc.stack_topic_table([1, 2]).values())
    assert (ifc.TF.qos.durability, ifc.TF.qos.depth) == ('volatile', 100)  # tf2_ros' profile
    assert ifc.TF_STATIC.qos == ifc.LATEST  # tf2_ros' static profile: latched, 1 deep


def test_frame_names_are_tf2_names_without_a_leading_slash() -> None:
    assert ifc.base_link_frame(3) == 'robot3/base_link'
    assert ifc.desired_frame(3) == 'robot3/desired'
    assert (ifc.WORLD_FRAME, ifc.MAP_FRAME, ifc.VIRTUAL_CENTRE_FRAME) == (
        'world',
        'map',
        'virtual_centre',
    )
