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

Every VirtualCenter message carries the node's ``run_id`` (the launcher's, 0 = none) and
``changes``, the number of run-time formation changes accepted before it went out.

**Formation changes at run time** (``change_formation``, formation_msgs/ChangeFormation): the
request's text is a YAML or JSON mapping like an entry of a scenario's ``changes`` list
(:func:`change_request`). It is validated by
:func:`formation_ctrl.core.scenario.request_change` against the schedule in effect (the
scenario's own changes and those accepted so far) with ``earliest_step`` = the first step whose
reference has not gone out yet: every controller can still apply it, since a controller
computes step k only after applying ``ref(k).changes`` changes. On acceptance the node keeps the
new schedule and publishes a FormationChange (``index`` 1, 2, ..., the canonical ``entry``) on
``formation_changes`` (latched) before any reference of a step at or after the change's; on
refusal it replies ``success=False`` with the reason and changes nothing. The validation runs
inside the service callback on purpose: no reference may go out between choosing
``earliest_step`` and publishing the change (it takes milliseconds to a few tenths of a second,
during which the references pause: in lockstep the run just waits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import yaml
from rosgraph_msgs.msg import Clock

from formation_ctrl.core.errors import ScenarioError, shorten
from formation_ctrl.core.scenario import load_scenario, request_change, schedule_of
from formation_ctrl.core.scenario.schedule import AcceptedChange, FormationSchedule
from formation_ctrl.core.timebase import step_of
from formation_msgs.msg import FormationChange, VirtualCenter
from formation_msgs.srv import ChangeFormation
from tf2_msgs.msg import TFMessage

from . import interfaces as ifc
from .convert import reference_to_msg, stamp_ns
from .params import DIGEST_HELP, SCENARIO_HINT, Param, load_parameters, required
from .qos import CLOCK_QOS, profile
from .runner import StackNode, main_for
from .tf import centre_transforms, desired_poses, static_transforms

#: Run ids are unsigned 32-bit (the messages' ``uint32 run_id``).
MAX_RUN_ID = 2**32 - 1
#: What a refused or accepted request is called in its reply.
REQUEST_SOURCE = 'change request'


def change_request(text: str) -> dict[object, object]:
    """The mapping a ChangeFormation request's ``change`` text stands for (YAML or JSON).

    Raises ScenarioError naming the request when the text does not parse or is not a mapping
    (the keys themselves are :func:`~formation_ctrl.core.scenario.request_change`'s to check).
    """
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ScenarioError(f'{REQUEST_SOURCE}: not YAML or JSON ({err})') from err
    if not isinstance(data, dict):
        raise ScenarioError(
            f'{REQUEST_SOURCE}: {shorten(text)} is not a mapping; give one like an entry of a '
            "scenario's changes list, e.g. {time: 12, edges: {cut: [[1, 2]]}}"
        )
    return data


def accept_change(schedule: FormationSchedule, text: str, next_step: int) -> AcceptedChange:
    """Validate a request's text against ``schedule``; the change applies at ``next_step``
    (the first step whose reference has not gone out) or later. ScenarioError on refusal."""
    return request_change(schedule, change_request(text), next_step, source=REQUEST_SOURCE)


@dataclass(frozen=True)
class VirtualCenterParams:
    """The node's parameters (see :data:`PARAMETERS`)."""

    scenario: str
    scenario_digest: str
    run_id: int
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
        'run_id',
        0,
        "the run's id, stamped on every VirtualCenter and FormationChange (0 = no run id)",
        low=0,
        high=MAX_RUN_ID,
    ),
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
        self.run_id = self.params.run_id
        self.schedule = schedule_of(scenario)
        #: Run-time changes accepted so far (every reference carries the count).
        self.changes = 0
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
        self.change_publisher = self.create_publisher(
            FormationChange, ifc.FORMATION_CHANGES.name, profile(ifc.FORMATION_CHANGES)
        )
        self.create_service(ChangeFormation, ifc.CHANGE_FORMATION.name, self.change_callback)
        self.create_subscription(Clock, ifc.CLOCK.name, self.clock_callback, CLOCK_QOS)
        # Runs start at t = 0: the first window goes out at once, before any /clock.
        self._publish_up_to(self.lead)
        self.get_logger().info(
            f'virtual centre of {scenario.name!r}, {self.lead} steps ahead of /clock, run id '
            f'{self.run_id}'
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

    def change_callback(
        self, request: ChangeFormation.Request, response: ChangeFormation.Response
    ) -> ChangeFormation.Response:
        """Accept (publish, keep) or refuse a run-time formation change (module docstring)."""
        try:
            accepted = accept_change(self.schedule, request.change, self.next_step)
        except ScenarioError as err:
            response.success = False
            response.message = str(err)
            self.get_logger().warning(f'formation change refused: {err}')
            return response
        change = accepted.change
        self.schedule = accepted.schedule
        self.changes += 1
        msg = FormationChange(
            run_id=self.run_id, step=change.step, index=self.changes, entry=change.entry
        )
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = ifc.WORLD_FRAME
        self.change_publisher.publish(msg)
        response.success = True
        response.step = change.step
        response.time = change.time
        response.entry = change.entry
        response.message = (
            f'accepted as change {self.changes}: in effect from step {change.step} '
            f'(t = {change.time:g} s)'
        )
        self.get_logger().info(f'formation change {response.message}: {change.entry}')
        return response

    def _publish_up_to(self, last: int) -> None:
        while self.next_step <= last:
            k = self.next_step
            t_ns = k * self.period_ns
            msg = reference_to_msg(self.centre.reference(t_ns * 1e-9), k, t_ns)
            msg.run_id = self.run_id
            msg.changes = self.changes
            self.publisher.publish(msg)
            self.next_step += 1


main = main_for(VirtualCenterNode, 'virtual_center')

if __name__ == '__main__':
    main()
