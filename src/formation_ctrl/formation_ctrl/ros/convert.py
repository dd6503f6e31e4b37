"""Message <-> array adapters shared by the nodes (imports message types, never rclpy).

Time travels as integer nanoseconds [ns of ROS time]; ``(k * period_ns) * 1e-9`` and
``stamp_ns(msg.header.stamp) * 1e-9`` give the same float, so every node and the reference
simulator agree on t_k to the last bit.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry

from formation_ctrl.core.controller_core import Command, ErrorSample, yaw_from_quaternion
from formation_ctrl.core.trajectory import Reference
from formation_msgs.msg import ControllerStatus, StepCommand, TrackingError, VirtualCenter

__all__ = [
    'controller_status_msg',
    'fill_odometry',
    'odometry_pose',
    'reference_from_msg',
    'reference_to_msg',
    'stamp_ns',
    'step_command_msg',
    'time_msg',
    'tracking_error_msg',
    'twist_msg',
]


def stamp_ns(stamp: Time) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def time_msg(t_ns: int) -> Time:
    """Integer nanoseconds as a builtin_interfaces/Time."""
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def odometry_pose(msg: Odometry) -> tuple[int, float, float, float]:
    """``(t_ns, x [m], y [m], yaw [rad, in (-pi, pi]])`` of a planar odometry message."""
    p = msg.pose.pose.position
    q = msg.pose.pose.orientation
    return stamp_ns(msg.header.stamp), p.x, p.y, yaw_from_quaternion(q.z, q.w)


def fill_odometry(msg: Odometry, t_ns: int, pose: np.ndarray, v: float, omega: float) -> Odometry:
    """Write ``pose (3,)`` [m, m, rad; world] and body twist (v [m/s], omega [rad/s]) into msg."""
    msg.header.stamp = time_msg(t_ns)
    position = msg.pose.pose.position
    position.x = float(pose[0])
    position.y = float(pose[1])
    half = 0.5 * float(pose[2])
    msg.pose.pose.orientation.z = math.sin(half)
    msg.pose.pose.orientation.w = math.cos(half)
    msg.twist.twist.linear.x = float(v)
    msg.twist.twist.angular.z = float(omega)
    return msg


def reference_to_msg(ref: Reference, step: int, t_ns: int) -> VirtualCenter:
    """A :class:`Reference` as a VirtualCenter message for step ``step`` at ``t_ns``."""
    msg = VirtualCenter(
        step=step,
        x=float(ref.position[0]),
        y=float(ref.position[1]),
        theta=float(ref.theta),
        dx=float(ref.velocity[0]),
        dy=float(ref.velocity[1]),
        dtheta=float(ref.dtheta),
        ddx=float(ref.acceleration[0]),
        ddy=float(ref.acceleration[1]),
        ddtheta=float(ref.ddtheta),
    )
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = 'world'
    return msg


def reference_from_msg(msg: VirtualCenter) -> Reference:
    """The :class:`Reference` carried by a VirtualCenter message."""
    return Reference(
        np.array((msg.x, msg.y)),
        np.array((msg.dx, msg.dy)),
        np.array((msg.ddx, msg.ddy)),
        msg.theta,
        msg.dtheta,
        msg.ddtheta,
    )


def tracking_error_msg(
    robot_id: int, step: int, t_ns: int, e: np.ndarray, theta_e: float
) -> TrackingError:
    """A TrackingError message: ``e (2,)`` [m; world frame], ``theta_e`` [rad]."""
    msg = TrackingError(
        robot_id=robot_id, step=step, ex=float(e[0]), ey=float(e[1]), theta_e=float(theta_e)
    )
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = 'world'
    return msg


def step_command_msg(robot_id: int, step: int, t_ns: int, command: Command) -> StepCommand:
    """Robot ``robot_id``'s command (v [m/s], omega [rad/s]) for ``step``, stamped ``t_ns``."""
    msg = StepCommand(robot_id=robot_id, step=step, v=command.v, omega=command.omega)
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = f'robot{robot_id}/base_link'
    return msg


def twist_msg(command: Command) -> Twist:
    """A command as a body-frame Twist (linear.x = v [m/s], angular.z = omega [rad/s])."""
    msg = Twist()
    msg.linear.x = command.v
    msg.angular.z = command.omega
    return msg


def controller_status_msg(
    robot_id: int,
    sample: ErrorSample,
    command: Command,
    t_ns: int,
    run_id: int = 0,
    rejected: int = 0,
    stray: int = 0,
) -> ControllerStatus:
    """What robot ``robot_id``'s controller of run ``run_id`` did for ``sample`` (commands,
    mu_i, share of V, the safety filter's flags) and the neighbour messages it dropped so far
    (``rejected``, and ``stray``: of another run; :mod:`formation_ctrl.core.trust`)."""
    msg = ControllerStatus(
        robot_id=robot_id,
        run_id=run_id,
        step=sample.step,
        v=command.v,
        omega=command.omega,
        v_desired=sample.desired.v,
        omega_desired=sample.desired.omega,
        mu_x=float(command.mu[0]),
        mu_y=float(command.mu[1]),
        lyapunov_share=command.lyapunov_share,
        missing_neighbours=len(command.missing),
        saturated=command.saturated,
        rejected_messages=rejected,
        stray_messages=stray,
        filtered=command.filtered,
        fallback=command.fallback,
    )
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = 'world'
    return msg


def import_message_type(type_name: str) -> type:
    """The Python class of the message type ``pkg/msg/Name`` (for a raw publisher or
    subscription of a type known only by name, as in a bag or the graph).

    Raises FormationError naming the type if the name is malformed or the class is missing.
    """
    import importlib

    from formation_ctrl.core.errors import FormationError

    parts = type_name.split('/')
    if len(parts) != 3 or not all(parts):
        raise FormationError(f'{type_name!r} is not a message type name (pkg/msg/Name)')
    package, kind, name = parts
    try:
        msg_type: type = getattr(importlib.import_module(f'{package}.{kind}'), name)
    except (ImportError, AttributeError) as exc:
        raise FormationError(f'cannot import message type {type_name}: {exc}') from exc
    return msg_type
