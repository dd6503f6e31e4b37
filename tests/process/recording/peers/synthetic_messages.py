"""Deterministic messages of every stack topic at control step k (shared by peer and tests).

Step k is at t_k = k * period [s]; with ``wall_stamp_ns`` the stamps are that wall time instead
(used where the test needs to know when a message was published).
"""

from __future__ import annotations

import math
from typing import Any

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from formation_ctrl.ros.convert import import_message_type, time_msg
from formation_ctrl.ros.interfaces import stack_topic_table
from formation_msgs.msg import (
    ControllerStatus,
    PerturbationEvent,
    StepCommand,
    TrackingError,
    VirtualCenter,
)


def topics(robot_ids: tuple[int, ...]) -> dict[str, Any]:
    """Topic -> message class of a stack with these robots (formation_ctrl.ros.interfaces)."""
    return {
        name: import_message_type(topic.type_name)
        for name, topic in stack_topic_table(robot_ids).items()
    }


def step_messages(
    robot_ids: tuple[int, ...],
    k: int,
    period_ns: int,
    perturb_step: int | None,
    wall_stamp_ns: int | None = None,
) -> list[tuple[str, Any]]:
    """``[(topic, message), ...]`` of step k, in publishing order."""
    t_ns = k * period_ns if wall_stamp_ns is None else wall_stamp_ns
    t = t_ns * 1e-9
    out: list[tuple[str, Any]] = [('/clock', Clock(clock=time_msg(t_ns)))]
    vc = VirtualCenter(step=k, x=0.4 * t, y=0.5, theta=0.0, dx=0.4)
    vc.header.stamp = time_msg(t_ns)
    vc.header.frame_id = 'world'
    out.append(('/virtual_center', vc))
    for i in robot_ids:
        odom = Odometry()
        odom.header.stamp = time_msg(t_ns)
        odom.header.frame_id = 'world'
        odom.child_frame_id = f'robot{i}/base_link'
        odom.pose.pose.position.x = i + 0.01 * k
        odom.pose.pose.position.y = -0.5 * i + 0.002 * k
        heading = 0.001 * k * i
        odom.pose.pose.orientation.z = math.sin(heading / 2)
        odom.pose.pose.orientation.w = math.cos(heading / 2)
        out.append((f'/robot{i}/odom', odom))
        err = TrackingError(robot_id=i, step=k, ex=0.1 / (k + 1), ey=-0.2 / (k + i), theta_e=0.01)
        err.header.stamp = time_msg(t_ns)
        err.header.frame_id = 'world'
        out.append((f'/robot{i}/tracking_error', err))
        status = ControllerStatus(
            robot_id=i,
            step=k,
            v=0.4 + 0.001 * k,
            omega=-0.01 * i,
            v_desired=0.4,
            mu_x=0.5 / (k + 1),
            lyapunov_share=1.0 / (k + 1),
            saturated=k % 7 == 0,
        )
        status.header.stamp = time_msg(t_ns)
        status.header.frame_id = 'world'
        out.append((f'/robot{i}/status', status))
        cmd = StepCommand(robot_id=i, step=k, v=status.v, omega=status.omega)
        cmd.header.stamp = time_msg(t_ns)
        cmd.header.frame_id = f'robot{i}/base_link'
        out.append((f'/robot{i}/step_cmd', cmd))
        twist = Twist()
        twist.linear.x = status.v
        twist.angular.z = status.omega
        out.append((f'/robot{i}/cmd_vel', twist))
    if perturb_step is not None and k == perturb_step:
        event = PerturbationEvent(robot_id=robot_ids[0], step=k, dx=1.0, dy=-0.5, source='test')
        event.header.stamp = time_msg(t_ns)
        event.header.frame_id = 'world'
        out.append(('/perturbations', event))
    return out
