"""A second process for the interface tests: echoes messages and serves /perturb.

usage: interface_peer.py TYPE IN_TOPIC OUT_TOPIC
  TYPE is 'pkg/msg/Name'. Every message received on IN_TOPIC is published again on OUT_TOPIC.
  The peer also serves /perturb (formation_msgs/srv/Perturb) for robots 1..3 starting at the
  origin: it adds the displacement to the pose it keeps and replies with the new pose.
"""

import importlib
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from formation_msgs.srv import Perturb


def load_type(name: str) -> type:
    package, kind, cls = name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), cls)


class InterfacePeer(Node):
    def __init__(self, msg_type: type, in_topic: str, out_topic: str) -> None:
        super().__init__('interface_peer')
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.publisher = self.create_publisher(msg_type, out_topic, qos)
        self.create_subscription(msg_type, in_topic, self.echo_callback, qos)
        self.poses = {i: [0.0, 0.0, 0.0] for i in (1, 2, 3)}
        self.create_service(Perturb, '/perturb', self.perturb_callback)

    def echo_callback(self, msg: object) -> None:
        self.publisher.publish(msg)

    def perturb_callback(self, request: Perturb.Request, response: Perturb.Response):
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


def main() -> None:
    rclpy.init()
    node = InterfacePeer(load_type(sys.argv[1]), sys.argv[2], sys.argv[3])
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
