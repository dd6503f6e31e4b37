"""tf2 transforms of the stack: TFMessage builders from poses and references (no rclpy).

Frames and their meaning are named in :mod:`.interfaces` (``world``, ``map``,
``virtual_centre``, ``robot{i}/base_link``, ``robot{i}/desired``). Every builder returns a new
``tf2_msgs/msg/TFMessage`` stamped with the sim time ``t_ns`` [ns] of the state it describes;
inputs are never modified. Planar poses are ``(x [m], y [m], theta [rad])`` with theta about z
(a quaternion ``(0, 0, sin(theta/2), cos(theta/2))``), as in the odometry.

* :class:`RobotFrames` (and :func:`robot_transforms`): ``world -> robot{i}/base_link`` from
  poses (3, N) and the step's stamp: the simulator's /tf;
* :func:`desired_poses` and :func:`centre_transforms`: ``world -> virtual_centre`` and
  ``virtual_centre -> robot{i}/desired`` from the reference and the robots' desired poses:
  the virtual centre's /tf;
* :func:`static_transforms`: ``map -> world`` (identity), the /tf_static.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from geometry_msgs.msg import TransformStamped
from numpy.typing import NDArray

from formation_ctrl.core.trajectory import Offset, Reference, desired_state
from tf2_msgs.msg import TFMessage

from . import interfaces as ifc
from .convert import time_msg

__all__ = [
    'RobotFrames',
    'centre_transforms',
    'desired_poses',
    'planar_transform',
    'robot_transforms',
    'static_transforms',
]

Array = NDArray[np.float64]


def planar_transform(
    parent: str, child: str, t_ns: int, x: float, y: float, theta: float
) -> TransformStamped:
    """``parent -> child``: the child frame at (x, y) [m] turned by theta [rad] in the parent."""
    msg = TransformStamped()
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = parent
    msg.child_frame_id = child
    msg.transform.translation.x = float(x)
    msg.transform.translation.y = float(y)
    half = 0.5 * float(theta)
    msg.transform.rotation.z = math.sin(half)
    msg.transform.rotation.w = math.cos(half)
    return msg


def _columns(poses: Array | Sequence[Sequence[float]], count: int, what: str) -> Array:
    array = np.asarray(poses, dtype=np.float64)
    if array.shape != (3, count):
        raise ValueError(f'{what} must have shape (3, {count}) for {count} robots: {array.shape}')
    return array


class RobotFrames:
    """``world -> robot{i}/base_link`` of every robot, filled into one reused message.

    For a publisher of every step (the simulator): :meth:`fill` writes the poses into the
    message it made once and returns it, about five times faster than building a new one
    (the returned message is overwritten by the next call: publish it first).
    """

    def __init__(self, robot_ids: Sequence[int]) -> None:
        self.robot_ids = tuple(int(i) for i in robot_ids)
        self.message = TFMessage(
            transforms=[
                planar_transform(ifc.WORLD_FRAME, ifc.base_link_frame(i), 0, 0.0, 0.0, 0.0)
                for i in self.robot_ids
            ]
        )

    def fill(self, poses: Array | Sequence[Sequence[float]], t_ns: int) -> TFMessage:
        """The message with ``poses (3, N)`` [m, m, rad; world] (column j: robot
        ``robot_ids[j]``), every transform stamped ``t_ns``."""
        columns = _columns(poses, len(self.robot_ids), 'poses').T.tolist()
        stamp = time_msg(t_ns)
        for transform, (x, y, theta) in zip(self.message.transforms, columns, strict=True):
            transform.header.stamp = stamp
            transform.transform.translation.x = x
            transform.transform.translation.y = y
            half = 0.5 * theta
            transform.transform.rotation.z = math.sin(half)
            transform.transform.rotation.w = math.cos(half)
        return self.message


def robot_transforms(
    poses: Array | Sequence[Sequence[float]], robot_ids: Sequence[int], t_ns: int
) -> TFMessage:
    """A new ``world -> robot{i}/base_link`` message of every robot: ``poses (3, N)`` [m, m,
    rad; world], column j robot ``robot_ids[j]``, stamped ``t_ns`` (see :class:`RobotFrames`
    to publish every step)."""
    return RobotFrames(robot_ids).fill(poses, t_ns)


def desired_poses(reference: Reference, offsets: Sequence[Offset], t: float) -> Array:
    """Desired poses ``(3, N)`` [m, m, rad; world] of robots with these offsets at t [s].

    Position p_i^d of eq. (2) and the direction of the desired velocity
    (:func:`formation_ctrl.core.trajectory.desired_state` without a heading track: the angle
    modulo 2 pi, which is all a frame needs).
    """
    out = np.empty((3, len(offsets)))
    for col, offset in enumerate(offsets):
        state = desired_state(reference, *offset.evaluate(t))
        out[:2, col] = state.position
        out[2, col] = state.theta
    return out


def centre_transforms(
    reference: Reference,
    desired: Array | Sequence[Sequence[float]],
    robot_ids: Sequence[int],
    t_ns: int,
) -> TFMessage:
    """``world -> virtual_centre`` and ``virtual_centre -> robot{i}/desired`` at ``t_ns``.

    ``reference`` is the virtual centre's state; ``desired (3, N)`` the robots' desired poses
    [m, m, rad; world] (:func:`desired_poses`), expressed here in the virtual-centre frame:
    ``R(-theta_c) (p_i^d - p_c)`` and ``theta_i^d - theta_c``.
    """
    columns = _columns(desired, len(robot_ids), 'desired poses')
    cx, cy = float(reference.position[0]), float(reference.position[1])
    theta = float(reference.theta)
    c, s = math.cos(theta), math.sin(theta)
    dx = columns[0] - cx
    dy = columns[1] - cy
    local_x = (c * dx + s * dy).tolist()
    local_y = (-s * dx + c * dy).tolist()
    local_theta = (columns[2] - theta).tolist()
    transforms = [planar_transform(ifc.WORLD_FRAME, ifc.VIRTUAL_CENTRE_FRAME, t_ns, cx, cy, theta)]
    for k, i in enumerate(robot_ids):
        transforms.append(
            planar_transform(
                ifc.VIRTUAL_CENTRE_FRAME,
                ifc.desired_frame(i),
                t_ns,
                local_x[k],
                local_y[k],
                local_theta[k],
            )
        )
    return TFMessage(transforms=transforms)


def static_transforms(t_ns: int = 0) -> TFMessage:
    """The /tf_static of the stack: ``map -> world``, the identity."""
    return TFMessage(
        transforms=[planar_transform(ifc.MAP_FRAME, ifc.WORLD_FRAME, t_ns, 0.0, 0.0, 0.0)]
    )
