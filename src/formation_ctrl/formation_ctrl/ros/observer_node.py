"""The observer (/observer): markers of the formation for RViz and Foxglove, |sigma_ij| and V.

It only listens: every robot's odometry, tracking errors and status, and the virtual centre,
best effort and volatile (the publishers never wait for it, nor keep a backlog for it), so it
cannot slow the run. Its subscriptions belong to a second node, ``observer_inputs``, that no
executor serves: the messages queue in its readers (``queue_depth`` deep, the oldest dropped
first) and a wall-clock timer drains them ``poll_rate`` times a second, so the observer wakes
50 times a second rather than for every message (a third of the CPU time, measured), reads
each header stamp from the bytes and decodes only the messages it will show.
:class:`~formation_ctrl.ros.markers.ViewSampler` decides when to publish (the newest step with
every robot's pose and error, once per viewer tick of ``rate`` Hz of sim time) and
:func:`~formation_ctrl.ros.markers.formation_markers` what: robots, desired positions, the
virtual centre, the communication graph's edges coloured by |sigma_ij| and trails of
``trail_length`` s, on ``markers``, with the edges' |sigma_ij| on ``coordination_errors``
(plottable); V (the sum of the robots' shares of the newest step with every status) on
``lyapunov``, at most once per tick.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

from nav_msgs.msg import Odometry
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from std_msgs.msg import Float64, Float64MultiArray
from visualization_msgs.msg import MarkerArray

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
    header_stamp_ns,
    odometry_pose,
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
    poll_rate: float
    queue_depth: int


PARAMETERS = (
    Param('scenario', '', 'scenario YAML file', check=required(SCENARIO_HINT)),
    Param('scenario_digest', '', DIGEST_HELP),
    Param('rate', 20.0, 'markers per second of sim time [Hz] (on control steps)', 1e-3, 1e6),
    Param('trail_length', 5.0, 'trail of the last [s] of sim time', 0.0, 3600.0),
    Param('sigma_good', 0.01, '|sigma_ij| [m] at or below which an edge is green', 1e-9, 1e6),
    Param('sigma_bad', 1.0, '|sigma_ij| [m] at or above which an edge is red', 1e-9, 1e9),
    Param('poll_rate', 50.0, 'take the queued messages this often [Hz of wall time]', 1.0, 1e3),
    Param('queue_depth', 100, 'messages each reader holds between polls', low=1, high=100_000),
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
        # Not added to any executor: its readers only queue, the timer below drains them.
        self.inputs = Node(f'{ifc.OBSERVER_NODE}_inputs', namespace=self.get_namespace())
        listen = profile(dataclasses.replace(ifc.VIEWER_QOS, depth=p.queue_depth))
        self.readers: list[tuple[Subscription, Callable[[bytes], None]]] = []
        for i in scenario.robot_ids:
            ns = ifc.robot_namespace(i)
            for msg_type, topic, take in (
                (Odometry, ifc.ODOM, self._pose_of(i)),
                (TrackingError, ifc.TRACKING_ERROR, self._error),
                (ControllerStatus, ifc.STATUS, self._share),
            ):
                sub = self.inputs.create_subscription(
                    msg_type, f'{ns}/{topic.name}', _unused, listen, raw=True
                )
                self.readers.append((sub, take))
        sub = self.inputs.create_subscription(
            VirtualCenter, ifc.VIRTUAL_CENTER.name, _unused, listen, raw=True
        )
        self.readers.append((sub, self._centre))
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / p.poll_rate, self.poll_callback, clock=steady)
        self.markers.publish(clear_markers())
        self.get_logger().info(
            f'markers of {scenario.name!r} every {every} steps of sim time on '
            f'{self.resolve_topic_name(ifc.MARKERS.name)}'
        )

    def poll_callback(self) -> None:
        """Take what the readers hold, then publish what is due."""
        for sub, take in self.readers:
            while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                take(taken[0])
        snapshot = self.sampler.snapshot()
        if snapshot is not None:
            self.markers.publish(formation_markers(snapshot, self.style))
            if snapshot.edges:
                self.sigma.publish(coordination_errors(snapshot))
        newest = self.sampler.lyapunov()
        if newest is not None and newest[0] >= self.next_lyapunov_step:
            self.next_lyapunov_step = newest[0] + self.sampler.every
            self.lyapunov.publish(Float64(data=newest[1]))

    def _pose_of(self, robot_id: int) -> Callable[[bytes], None]:
        def pose(data: bytes) -> None:
            if self.sampler.wants(header_stamp_ns(data)):
                self.sampler.add_pose(robot_id, *odometry_pose(data))

        return pose

    def _error(self, data: bytes) -> None:
        t_ns = header_stamp_ns(data)
        if self.sampler.wants(t_ns):
            msg = deserialize_message(data, TrackingError)
            self.sampler.add_error(msg.robot_id, t_ns, msg.ex, msg.ey)

    def _share(self, data: bytes) -> None:
        msg = deserialize_message(data, ControllerStatus)
        self.sampler.add_share(msg.robot_id, stamp_ns(msg.header.stamp), msg.lyapunov_share)

    def _centre(self, data: bytes) -> None:
        t_ns = header_stamp_ns(data)
        if self.sampler.wants_centre(t_ns):
            msg = deserialize_message(data, VirtualCenter)
            self.sampler.add_centre(t_ns, msg.x, msg.y, msg.theta)

    def destroy_node(self) -> None:
        self.inputs.destroy_node()
        super().destroy_node()


def _unused(data: bytes) -> None:
    """The readers' callback: never called (no executor serves the input node)."""


main = main_for(ObserverNode, 'observer')

if __name__ == '__main__':
    main()
