"""The observer (/observer): markers of the formation for RViz and Foxglove, and V.

It only listens: every robot's odometry, tracking errors and status, and the virtual centre,
all with :data:`~formation_ctrl.ros.interfaces.VIEWER_QOS` (best effort, volatile: the
publishers never wait for it and a backlog is never kept for it), so it cannot slow the run.
:class:`~formation_ctrl.ros.markers.ViewSampler` decides when to publish (the newest step with
every robot's pose and error, once per viewer tick of ``rate`` Hz of sim time) and
:func:`~formation_ctrl.ros.markers.formation_markers` what: robots, desired positions, the
virtual centre, the communication graph's edges coloured by |sigma_ij| and trails of
``trail_length`` s, on ``markers``, with the edges' |sigma_ij| on ``coordination_errors``
(plottable); V (the sum of the robots' shares of the newest step with every status) on
``lyapunov`` as the statuses come in, at most once per tick.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from nav_msgs.msg import Odometry
from std_msgs.msg import Float64, Float64MultiArray
from visualization_msgs.msg import MarkerArray

from formation_ctrl.core.controller_core import yaw_from_quaternion
from formation_ctrl.core.errors import ParameterError
from formation_ctrl.core.scenario import load_scenario
from formation_msgs.msg import ControllerStatus, TrackingError, VirtualCenter

from . import interfaces as ifc
from .convert import stamp_ns
from .markers import (
    MarkerStyle,
    ViewSampler,
    clear_markers,
    coordination_errors,
    formation_markers,
)
from .params import DIGEST_HELP, SCENARIO_HINT, Param, load_parameters, required
from .qos import profile
from .runner import StackNode, main_for


@dataclass(frozen=True)
class ObserverParams:
    """The node's parameters (see :data:`PARAMETERS`)."""

    scenario: str
    scenario_digest: str
    rate: float
    trail_length: float
    sigma_good: float
    sigma_bad: float


PARAMETERS = (
    Param('scenario', '', 'scenario YAML file', check=required(SCENARIO_HINT)),
    Param('scenario_digest', '', DIGEST_HELP),
    Param('rate', 20.0, 'markers per second of sim time [Hz] (on control steps)', 1e-3, 1e6),
    Param('trail_length', 5.0, 'trail of the last [s] of sim time', 0.0, 3600.0),
    Param('sigma_good', 0.01, '|sigma_ij| [m] at or below which an edge is green', 1e-9, 1e6),
    Param('sigma_bad', 1.0, '|sigma_ij| [m] at or above which an edge is red', 1e-9, 1e9),
)


class ObserverNode(StackNode):
    """Publishes the formation's markers and V at a viewer rate of sim time."""

    def __init__(self) -> None:
        super().__init__(ifc.OBSERVER_NODE)
        p = load_parameters(self, PARAMETERS, ObserverParams)
        self.params = p
        scenario = load_scenario(p.scenario, trusted_digest=p.scenario_digest or None)
        every = max(1, round(1e9 / (p.rate * scenario.period_ns)))
        edges = [(e.i, e.j) for e in scenario.edges if e.c_x or e.c_y]
        self.sampler = ViewSampler(
            scenario.robot_ids,
            edges,
            scenario.period_ns,
            every,
            trail_ticks=max(1, round(p.trail_length * 1e9 / (every * scenario.period_ns))),
        )
        if not p.sigma_good < p.sigma_bad:
            raise ParameterError(
                f'parameters sigma_good ({p.sigma_good:g}) and sigma_bad ({p.sigma_bad:g}): '
                'sigma_good must be below sigma_bad'
            )
        self.style = MarkerStyle(sigma_good=p.sigma_good, sigma_bad=p.sigma_bad)
        self.markers = self.create_publisher(MarkerArray, ifc.MARKERS.name, profile(ifc.MARKERS))
        self.lyapunov = self.create_publisher(Float64, ifc.LYAPUNOV.name, profile(ifc.LYAPUNOV))
        self.sigma = self.create_publisher(
            Float64MultiArray, ifc.COORDINATION_ERRORS.name, profile(ifc.COORDINATION_ERRORS)
        )
        self.next_lyapunov_step = 0
        listen = profile(ifc.VIEWER_QOS)
        for i in scenario.robot_ids:
            ns = ifc.robot_namespace(i)
            self.create_subscription(
                Odometry, f'{ns}/{ifc.ODOM.name}', self._odometry_callback(i), listen
            )
            self.create_subscription(
                TrackingError, f'{ns}/{ifc.TRACKING_ERROR.name}', self.error_callback, listen
            )
            self.create_subscription(
                ControllerStatus, f'{ns}/{ifc.STATUS.name}', self.status_callback, listen
            )
        self.create_subscription(
            VirtualCenter, ifc.VIRTUAL_CENTER.name, self.centre_callback, listen
        )
        self.markers.publish(clear_markers())
        self.get_logger().info(
            f'markers of {scenario.name!r} every {every} steps of sim time on '
            f'{self.resolve_topic_name(ifc.MARKERS.name)}'
        )

    def _odometry_callback(self, robot_id: int) -> Callable[[Odometry], None]:
        def odometry_callback(msg: Odometry) -> None:
            p = msg.pose.pose
            yaw = yaw_from_quaternion(p.orientation.z, p.orientation.w)
            self.sampler.add_pose(
                robot_id, stamp_ns(msg.header.stamp), p.position.x, p.position.y, yaw
            )
            self._publish_due()

        return odometry_callback

    def error_callback(self, msg: TrackingError) -> None:
        self.sampler.add_error(msg.robot_id, stamp_ns(msg.header.stamp), msg.ex, msg.ey)
        self._publish_due()

    def status_callback(self, msg: ControllerStatus) -> None:
        self.sampler.add_share(msg.robot_id, stamp_ns(msg.header.stamp), msg.lyapunov_share)
        newest = self.sampler.lyapunov()
        if newest is not None and newest[0] >= self.next_lyapunov_step:
            self.next_lyapunov_step = newest[0] + self.sampler.every
            self.lyapunov.publish(Float64(data=newest[1]))

    def centre_callback(self, msg: VirtualCenter) -> None:
        self.sampler.add_centre(stamp_ns(msg.header.stamp), msg.x, msg.y, msg.theta)

    def _publish_due(self) -> None:
        snapshot = self.sampler.snapshot()
        if snapshot is None:
            return
        self.markers.publish(formation_markers(snapshot, self.style))
        if snapshot.edges:
            self.sigma.publish(coordination_errors(snapshot))


main = main_for(ObserverNode, 'observer')

if __name__ == '__main__':
    main()
