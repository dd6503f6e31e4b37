"""The virtual-centre node (/virtual_center): publishes the scenario's reference trajectory.

For every control step k it publishes the virtual-centre state at t_k = k * period with its
first and second time derivatives (formation_msgs/VirtualCenter), which each robot combines
with its own offset l_i^d(t) into p_i^d, v_i^d and omega_i^d. It follows /clock and keeps
``lead_time`` seconds ahead of it, so a controller has the reference of step k before the
odometry of step k arrives (in lockstep this keeps the reference off the critical path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rosgraph_msgs.msg import Clock

from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.core.timebase import step_of
from formation_msgs.msg import VirtualCenter

from . import interfaces as ifc
from .convert import reference_to_msg, stamp_ns
from .params import DIGEST_HELP, SCENARIO_HINT, Param, load_parameters, required
from .qos import CLOCK_QOS, profile
from .runner import StackNode, main_for


@dataclass(frozen=True)
class VirtualCenterParams:
    """The node's parameters (see :data:`PARAMETERS`)."""

    scenario: str
    scenario_digest: str
    lead_time: float


PARAMETERS = (
    Param(
        'scenario',
        '',
        'scenario YAML file',
        check=required(SCENARIO_HINT),
    ),
    Param('scenario_digest', '', DIGEST_HELP),
    Param(
        'lead_time',
        0.1,
        'publish references this far [s] ahead of /clock; must exceed the simulator clock_period',
        low=1e-6,
        high=3600.0,
    ),
)


class VirtualCenterNode(StackNode):
    """Publishes the reference of every control step a little ahead of /clock."""

    def __init__(self) -> None:
        super().__init__('virtual_center')
        self.params = load_parameters(self, PARAMETERS, VirtualCenterParams)
        scenario = load_scenario(
            self.params.scenario, trusted_digest=self.params.scenario_digest or None
        )
        self.lead = math.ceil(self.params.lead_time * 1e9 / scenario.period_ns)
        self.centre = scenario.virtual_centre
        self.period_ns = scenario.period_ns
        self.next_step = 0
        self.publisher = self.create_publisher(
            VirtualCenter, ifc.VIRTUAL_CENTER.name, profile(ifc.VIRTUAL_CENTER)
        )
        self.create_subscription(Clock, ifc.CLOCK.name, self.clock_callback, CLOCK_QOS)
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


main = main_for(VirtualCenterNode, 'virtual_center')

if __name__ == '__main__':
    main()
