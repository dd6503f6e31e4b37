"""A second process for the interface tests: echoes messages and serves /perturb.

usage: interface_peer.py TYPE IN_TOPIC OUT_TOPIC
  TYPE is 'pkg/msg/Name'. Every message received on IN_TOPIC is published again on OUT_TOPIC.
  The peer also serves /perturb (formation_msgs/srv/Perturb) for robots 1..3 starting at the
  origin: it adds the displacement to the pose it keeps and replies with the new pose.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from formation_ctrl.core.errors import FormationError
from formation_ctrl.ros import interfaces as ifc
from formation_ctrl.ros.runner import StackNode, main_for
from formation_msgs.srv import Perturb

USAGE = 'usage: interface_peer.py TYPE IN_TOPIC OUT_TOPIC'


def load_type(name: str) -> type:
    """The message class of ``'pkg/msg/Name'``."""
    try:
        package, kind, cls = name.split('/')
        return getattr(importlib.import_module(f'{package}.{kind}'), cls)
    except (ValueError, ImportError, AttributeError) as err:
        raise FormationError(f'TYPE {name!r} is not a message type ({USAGE})') from err


class InterfacePeer(StackNode):
    """Echoes IN_TOPIC to OUT_TOPIC (reliable, transient local, depth 100: an echo sent before
    its reader matched this writer is still delivered) and serves /perturb."""

    def __init__(self) -> None:
        argv = remove_ros_args(sys.argv)[1:]
        if len(argv) != 3:
            raise FormationError(f'expected 3 arguments, got {len(argv)} ({USAGE})')
        msg_type = load_type(argv[0])
        super().__init__('interface_peer')
        qos = QoSProfile(
            depth=100,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.publisher = self.create_publisher(msg_type, argv[2], qos)
        self.create_subscription(msg_type, argv[1], self.echo_callback, qos)
        self.poses = {i: [0.0, 0.0, 0.0] for i in (1, 2, 3)}
        self.create_service(Perturb, ifc.PERTURB.name, self.perturb_callback)

    def echo_callback(self, msg: Any) -> None:
        self.publisher.publish(msg)

    def perturb_callback(
        self, request: Perturb.Request, response: Perturb.Response
    ) -> Perturb.Response:
        pose = self.poses.get(request.robot_id)
        if pose is None:
            response.success = False
            response.message = f'unknown robot {request.robot_id}'
            return response
        pose[0] += request.dx
        pose[1] += request.dy
        pose[2] += request.dtheta
        response.x, response.y, response.theta = pose
        response.success = True
        response.message = f'robot {request.robot_id} displaced'
        return response


main = main_for(InterfacePeer, 'interface_peer')

if __name__ == '__main__':
    main()
