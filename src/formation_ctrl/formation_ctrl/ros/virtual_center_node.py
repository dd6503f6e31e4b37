"""The virtual-centre node (/virtual_center): publishes the scenario's reference trajectory.

For every control step k it publishes the virtual-centre state at t_k = k * period with its
first and second time derivatives (formation_msgs/VirtualCenter), which each robot combines
with its own offset l_i^d(t) into p_i^d, v_i^d and omega_i^d. It follows /clock and keeps
``lead_time`` seconds ahead of it, so a controller has the reference of step k before the
odometry of step k arrives (in lockstep this keeps the reference off the critical path).

For viewers it also publishes, off that path, the frames of the reference on /tf: when /clock
reaches a viewer tick (every ``tf_rate`` Hz of sim time, on control-step times) it sends
``world -> virtual_centre`` and ``virtual_centre -> robot{i}/desired`` stamped with that tick's
sim time (the state they describe); and once, latched, ``map -> world`` on /tf_static
(:mod:`formation_ctrl.ros.tf`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rosgraph_msgs.msg import Clock

from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.core.timebase import step_of
from formation_msgs.msg import VirtualCenter
from tf2_msgs.msg import TFMessage

from . import interfaces as ifc
from .convert import reference_to_msg, stamp_ns
from .params import DIGEST_HELP, SCENARIO_HINT, Param, load_parameters, required
from .qos import CLOCK_QOS, profile
from .runner import StackNode, main_for
from .tf import centre_transforms, desired_poses, static_transforms


@dataclass(frozen=True)
class VirtualCenterParams:
    """The node's parameters (see :data:`PARAMETERS`)."""

    scenario: str
    scenario_digest: str
    lead_time: float
    tf_rate: float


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
    Param(
        'tf_rate',
        20.0,
        'publish the reference frames on /tf at this rate [Hz of sim time, on control steps]; '
        '0 = no /tf',
        low=0.0,
        high=1e6,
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
        self.robot_ids = scenario.robot_ids
        self.offsets = [r.offset for r in scenario.robots]
        rate = self.params.tf_rate
        self.tf_every = max(1, round(1e9 / (rate * scenario.period_ns))) if rate > 0 else 0
        self.last_tf_step = -1
        self.tf_publisher = self.create_publisher(TFMessage, ifc.TF.name, profile(ifc.TF))
        self.tf_static_publisher = self.create_publisher(
            TFMessage, ifc.TF_STATIC.name, profile(ifc.TF_STATIC)
        )
        self.tf_static_publisher.publish(static_transforms())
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
        step = step_of(stamp_ns(msg.clock), self.period_ns)
        self._publish_up_to(step + self.lead)
        if self.tf_every:
            tick = step - step % self.tf_every
            if tick > self.last_tf_step:
                self.last_tf_step = tick
                self._publish_frames(tick)

    def _publish_frames(self, k: int) -> None:
        """The reference frames of step k (after the references: they are not on the path)."""
        t_ns = k * self.period_ns
        t = t_ns * 1e-9
        ref = self.centre.reference(t)
        desired = desired_poses(ref, self.offsets, t)
        self.tf_publisher.publish(centre_transforms(ref, desired, self.robot_ids, t_ns))

    def _publish_up_to(self, last: int) -> None:
        while self.next_step <= last:
            k = self.next_step
            t_ns = k * self.period_ns
            self.publisher.publish(reference_to_msg(self.centre.reference(t_ns * 1e-9), k, t_ns))
            self.next_step += 1


main = main_for(VirtualCenterNode, 'virtual_center')

if __name__ == '__main__':
    main()
