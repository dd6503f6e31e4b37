"""A second process for the executor tests, run through the node runner (FORMATION_EXECUTOR).

usage: executor_peer.py serve|flood|burst [--ros-args ...]
  serve: node ``executor_peer`` with the parameter ``exit_code`` (int, default 0), a
         subscription to ``flood`` (std_msgs/UInt64, reliable, depth 10) counting messages,
         one to ``burst`` (reliable, depth BURST) counting them too, and three
         std_srvs/Trigger services: ``~/count`` and ``~/bursts`` reply with the counts in
         ``message``, ``~/finish`` replies, then finishes the node with ``exit_code``.
         ``on_finish`` prints ``executor_peer: on_finish ran``.
  flood: node ``flooder`` publishing std_msgs/UInt64 on ``flood`` as fast as it can (a batch
         per callback of a zero-period timer) until it is stopped.
  burst: node ``burster``: prints ``burster: matched`` once ``burst`` has a subscriber; its
         std_srvs/Trigger service ``~/go`` replies, and GO_DELAY seconds later BURST messages
         go out on ``burst`` at once; then it prints ``burster: sent BURST`` and finishes
         (exit 0; a second call is refused).
"""

from __future__ import annotations

import sys
from functools import partial

from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args
from std_msgs.msg import UInt64
from std_srvs.srv import Trigger

from formation_ctrl.core.errors import FormationError
from formation_ctrl.ros.runner import StackNode, run

USAGE = 'usage: executor_peer.py serve|flood'
FLOOD_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
BATCH = 50
#: Messages of one burst (more than the socket buffers of a stopped reader hold).
BURST = 20000
#: From the reply of ``~/go`` to the burst [s] (time for the caller to stop the subscriber).
GO_DELAY = 0.5
BURST_QOS = QoSProfile(depth=BURST, reliability=ReliabilityPolicy.RELIABLE)


class Server(StackNode):
    """Counts ``flood`` messages and serves ``~/count`` and ``~/finish``."""

    def __init__(self) -> None:
        super().__init__('executor_peer')
        self.declare_parameter('exit_code', 0)
        self.received = 0
        self.bursts = 0
        self.create_subscription(UInt64, 'flood', self.flood_callback, FLOOD_QOS)
        self.create_subscription(UInt64, 'burst', self.burst_callback, BURST_QOS)
        self.create_service(Trigger, '~/count', partial(self.count_callback, 'received'))
        self.create_service(Trigger, '~/bursts', partial(self.count_callback, 'bursts'))
        self.create_service(Trigger, '~/finish', self.finish_callback)

    def flood_callback(self, msg: UInt64) -> None:
        self.received += 1

    def burst_callback(self, msg: UInt64) -> None:
        self.bursts += 1

    def count_callback(
        self, counter: str, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        """Reply with the count ``counter`` (``received`` or ``bursts``) in ``message``."""
        response.success = True
        response.message = str(getattr(self, counter))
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


class Burster(StackNode):
    """On ``~/go``, publishes one burst of BURST messages on ``burst``, then finishes."""

    def __init__(self) -> None:
        super().__init__('burster')
        self.publisher = self.create_publisher(UInt64, 'burst', BURST_QOS)
        self.timer = self.create_timer(0.05, self.match_callback)
        self.create_service(Trigger, '~/go', self.go_callback)
        self.sent = False

    def match_callback(self) -> None:
        if self.publisher.get_subscription_count():
            self.timer.cancel()
            print('burster: matched', flush=True)

    def go_callback(
        self, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        response.success = not self.sent
        if self.sent:
            return response
        self.sent = True
        self.burst_timer = self.create_timer(GO_DELAY, self.burst_callback)
        return response

    def burst_callback(self) -> None:
        self.burst_timer.cancel()
        for k in range(1, BURST + 1):
            self.publisher.publish(UInt64(data=k))
        print(f'burster: sent {BURST}', flush=True)
        self.finish(0)


def main() -> None:
    argv = remove_ros_args(sys.argv)[1:]
    roles = {'serve': Server, 'flood': Flooder, 'burst': Burster}
    if len(argv) != 1 or argv[0] not in roles:
        print(f'executor_peer.py: {FormationError(USAGE)}', file=sys.stderr)
        sys.exit(2)
    sys.exit(run([roles[argv[0]]], prog='executor_peer'))


if __name__ == '__main__':
    main()
