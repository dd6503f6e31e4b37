"""The virtual-centre node (/virtual_center): publishes the scenario's reference trajectory.

For every control step k it publishes the virtual-centre state at t_k = k * period with its
first and second time derivatives (formation_msgs/VirtualCenter), which each robot combines
with its own offset l_i^d(t) into p_i^d, v_i^d and omega_i^d. It follows /clock and keeps
``lead_time`` seconds ahead of it, so a controller has the reference of step k before the
odometry of step k arrives (in lockstep this keeps the reference off the critical path).
"""

from __future__ import annotations

import math
import sys

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.core.timebase import step_of
from formation_ctrl.ros.convert import reference_to_msg, stamp_ns
from formation_ctrl.ros.qos import CLOCK_QOS, STACK_QOS
from formation_msgs.msg import VirtualCenter


class VirtualCenterNode(Node):
    """Publishes the reference of every control step a little ahead of /clock."""

    def __init__(self) -> None:
        super().__init__('virtual_center')
        p = ParameterType
        self.declare_parameter(
            'scenario',
            '',
            ParameterDescriptor(description='scenario YAML file', type=p.PARAMETER_STRING),
        )
        self.declare_parameter(
            'lead_time',
            0.1,
            ParameterDescriptor(
                description='publish references this far [s] ahead of /clock; must exceed the '
                'simulator clock_period',
                type=p.PARAMETER_DOUBLE,
            ),
        )
        path = self.get_parameter('scenario').value
        if not path:
            raise FormationError('parameter scenario: no scenario file given (-p scenario:=FILE)')
        lead_time = float(self.get_parameter('lead_time').value)
        scenario = load_scenario(path)
        if not (lead_time > 0 and math.isfinite(lead_time)):
            raise FormationError(f'parameter lead_time: must be > 0 [s], got {lead_time!r}')
        self.lead = math.ceil(lead_time * 1e9 / scenario.period_ns)
        self.centre = scenario.virtual_centre
        self.period_ns = scenario.period_ns
        self.next_step = 0
        self.publisher = self.create_publisher(VirtualCenter, '/virtual_center', STACK_QOS)
        self.create_subscription(Clock, '/clock', self.clock_callback, CLOCK_QOS)
        # Runs start at t = 0: the first window goes out at once, before any /clock.
        self._publish_up_to(self.lead)
        self.get_logger().info(
            f'virtual centre of {scenario.name!r}, {self.lead} steps ahead of /clock'
        )

    def clock_callback(self, msg: Clock) -> None:
        self._publish_up_to(step_of(stamp_ns(msg.clock), self.period_ns) + self.lead)

    def _publish_up_to(self, last: int) -> None:
        while self.next_step <= last:
            k = self.next_step
            t_ns = k * self.period_ns
            self.publisher.publish(reference_to_msg(self.centre.reference(t_ns * 1e-9), k, t_ns))
            self.next_step += 1


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    try:
        node = VirtualCenterNode()
    except (FormationError, ParameterException) as err:
        print(f'virtual_center: {err}', file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(2)
    # An executor of our own, shut down before destroy_node: a spin interrupted by a signal
    # can leave the node's handles held by the executor's suspended wait, and destroy_node
    # would then spin forever waiting for them.
    executor = SingleThreadedExecutor()
    try:
        rclpy.spin(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
