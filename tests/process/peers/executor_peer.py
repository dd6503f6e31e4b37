"""A second process for the executor tests, run through the node runner (FORMATION_EXECUTOR).

usage: executor_peer.py serve|flood [--ros-args ...]
  serve: node ``executor_peer`` with the parameter ``exit_code`` (int, default 0), a
         subscription to ``flood`` (std_msgs/UInt64, reliable, depth 10) counting messages,
         and two std_srvs/Trigger services: ``~/count`` replies with the count in ``message``,
         ``~/finish`` replies, then finishes the node with ``exit_code``. ``on_finish`` prints
         ``executor_peer: on_finish ran``.
  flood: node ``flooder`` publishing std_msgs/UInt64 on ``flood`` as fast as it can (a batch
         per callback of a zero-period timer) until it is stopped.
"""

from __future__ import annotations

import sys

from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from std_msgs.msg import UInt64
from std_srvs.srv import Trigger

from formation_ctrl.core.errors import FormationError
from formation_ctrl.ros.runner import StackNode, run

USAGE = 'usage: executor_peer.py serve|flood'
FLOOD_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
BATCH = 50


class Server(StackNode):
    """Counts ``flood`` messages and serves ``~/count`` and ``~/finish``."""

    def __init__(self) -> None:
        super().__init__('executor_peer')
        self.declare_parameter('exit_code', 0)
        self.received = 0
        self.create_subscription(UInt64, 'flood', self.flood_callback, FLOOD_QOS)
        self.create_service(Trigger, '~/count', self.count_callback)
        self.create_service(Trigger, '~/finish', self.finish_callback)

    def flood_callback(self, msg: UInt64) -> None:
        self.received += 1

    def count_callback(
        self, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        response.success = True
        response.message = str(self.received)
        return response

    def finish_callback(
        self, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        response.success = True
        self.finish(self.get_parameter('exit_code').value)
        return response

    def on_finish(self) -> None:
        print('executor_peer: on_finish ran', flush=True)


class Flooder(StackNode):
    """Publishes ``flood`` at full speed."""

    def __init__(self) -> None:
        super().__init__('flooder')
        self.publisher = self.create_publisher(UInt64, 'flood', FLOOD_QOS)
        self.msg = UInt64()
        self.create_timer(0.0, self.flood_callback)

    def flood_callback(self) -> None:
        for _ in range(BATCH):
            self.msg.data += 1
            self.publisher.publish(self.msg)


def main() -> None:
    argv = remove_ros_args(sys.argv)[1:]
    roles = {'serve': Server, 'flood': Flooder}
    if len(argv) != 1 or argv[0] not in roles:
        print(f'executor_peer.py: {FormationError(USAGE)}', file=sys.stderr)
        sys.exit(2)
    sys.exit(run([roles[argv[0]]], prog='executor_peer'))


if __name__ == '__main__':
    main()
