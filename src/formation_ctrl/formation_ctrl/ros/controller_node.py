"""One robot's controller node (/robot{i}/controller), one process per robot.

It knows only its own part of the scenario (:class:`ControllerConfig`: its gains, its
neighbours with their coupling gains, its offset) and subscribes to exactly three kinds of
topic: its own /robot{i}/odom, /virtual_center, and /robot{j}/tracking_error of each
neighbour j. Per odometry message (step k) it publishes its tracking error for step k; once
the errors of its neighbours for step k are in, it publishes its command (StepCommand on
/robot{i}/step_cmd, which the simulator uses, and in real time also Twist on
/robot{i}/cmd_vel for anything that listens to velocity commands) and a
ControllerStatus. The maths is :mod:`formation_ctrl.core.controller_core`; this file only converts.

Neighbour data (docs/nodes.md): in lockstep the controller waits for every neighbour's error
of step k (the simulator names whoever is silent). In real time it computes at once with the
newest error of each neighbour (of step k if already in, else of an earlier step), which keeps
the command latency to one hop; ``wait_for_neighbours`` makes it wait for step k instead, up to
its own next odometry. A neighbour with no error newer than ``stale_after`` seconds is left
out of mu_i (as if the link were cut) until it speaks again. Each change is logged once.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from formation_ctrl.core.controller_core import (
    Command,
    ControllerConfig,
    ErrorSample,
    Limits,
    LinkImpairment,
    RobotController,
)
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.core.timebase import step_of
from formation_ctrl.core.trajectory import Reference
from formation_ctrl.ros.convert import (
    odometry_pose,
    reference_from_msg,
    stamp_ns,
    time_msg,
    tracking_error_msg,
)
from formation_ctrl.ros.qos import LATEST_QOS, STACK_QOS
from formation_msgs.msg import ControllerStatus, StepCommand, TrackingError, VirtualCenter

#: How many steps of references and neighbour errors are kept.
BUFFER_STEPS = 64


class ControllerNode(Node):
    """The distributed formation controller of one robot (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__('controller')
        p = ParameterType
        self.declare_parameter(
            'scenario',
            '',
            ParameterDescriptor(description='scenario YAML file', type=p.PARAMETER_STRING),
        )
        self.declare_parameter(
            'robot_id',
            0,
            ParameterDescriptor(description='this robot, 1..n', type=p.PARAMETER_INTEGER),
        )
        self.declare_parameter(
            'lockstep',
            False,
            ParameterDescriptor(description='lockstep stepping', type=p.PARAMETER_BOOL),
        )
        self.declare_parameter(
            'stale_after',
            0.25,
            ParameterDescriptor(
                description='real time: drop a silent neighbour after [s]', type=p.PARAMETER_DOUBLE
            ),
        )
        self.declare_parameter(
            'v_max',
            0.0,
            ParameterDescriptor(description='|v| limit [m/s]; 0 = none', type=p.PARAMETER_DOUBLE),
        )
        self.declare_parameter(
            'omega_max',
            0.0,
            ParameterDescriptor(
                description='|omega| limit [rad/s]; 0 = none', type=p.PARAMETER_DOUBLE
            ),
        )
        self.declare_parameter(
            'link_delay_steps',
            0,
            ParameterDescriptor(
                description='experiment: use neighbour errors this many steps late',
                type=p.PARAMETER_INTEGER,
            ),
        )
        self.declare_parameter(
            'link_loss',
            0.0,
            ParameterDescriptor(
                description='experiment: probability that a neighbour message is lost',
                type=p.PARAMETER_DOUBLE,
            ),
        )
        self.declare_parameter(
            'link_seed',
            0,
            ParameterDescriptor(
                description='seed of the injected losses', type=p.PARAMETER_INTEGER
            ),
        )
        self.declare_parameter(
            'wait_for_neighbours',
            False,
            ParameterDescriptor(
                description="real time: wait for the neighbours' errors of the same step "
                '(up to the next odometry) instead of using the newest ones at once',
                type=p.PARAMETER_BOOL,
            ),
        )
        self.declare_parameter(
            'status_period',
            0.05,
            ParameterDescriptor(
                description='publish ControllerStatus every [s] of sim time; 0 = every step, '
                '< 0 = never',
                type=p.PARAMETER_DOUBLE,
            ),
        )
        self.config = self._load_config()
        self.core = RobotController(self.config)
        self.lockstep = bool(self.get_parameter('lockstep').value)
        self.wait_for_neighbours = bool(self.get_parameter('wait_for_neighbours').value)
        self.period_ns = self.config.period_ns
        status_period = float(self.get_parameter('status_period').value)
        if not math.isfinite(status_period):
            raise FormationError(f'parameter status_period: not a number: {status_period!r}')
        self.status_every = (
            0 if status_period < 0 else max(1, round(status_period * 1e9 / self.period_ns))
        )
        self.refs: dict[int, Reference] = {}
        self.waiting_odom: list[tuple[int, int, float, float, float]] = []
        self.pending: ErrorSample | None = None
        self.neighbour_steps: dict[int, dict[int, np.ndarray]] = {
            j: {} for j in self.config.neighbours
        }
        self.neighbour_latest: dict[int, tuple[float, np.ndarray]] = {}
        self.stale: set[int] = set()
        self.ever_stale: set[int] = set()
        self.first_t: float | None = None
        self.pending_ns = 0
        self.steps_computed = 0
        self.steps_saturated = 0

        i = self.config.robot_id
        self.error_pub = self.create_publisher(
            TrackingError, f'/robot{i}/tracking_error', STACK_QOS
        )
        self.status_pub = self.create_publisher(ControllerStatus, f'/robot{i}/status', STACK_QOS)
        self.step_cmd_pub = self.create_publisher(StepCommand, f'/robot{i}/step_cmd', STACK_QOS)
        self.twist_pub = (
            None
            if self.lockstep
            else self.create_publisher(Twist, f'/robot{i}/cmd_vel', STACK_QOS)
        )
        odom_qos = STACK_QOS if self.lockstep else LATEST_QOS
        self.create_subscription(Odometry, f'/robot{i}/odom', self.odom_callback, odom_qos)
        self.create_subscription(
            VirtualCenter, '/virtual_center', self.reference_callback, STACK_QOS
        )
        for j in self.config.neighbours:
            self.create_subscription(
                TrackingError, f'/robot{j}/tracking_error', self.neighbour_callback, STACK_QOS
            )
        self.get_logger().info(
            f'robot {i}: neighbours {list(self.config.neighbours) or "none"}, '
            f'{"lockstep" if self.lockstep else "real time"}, period {self.period_ns * 1e-6:g} ms'
        )

    def _load_config(self) -> ControllerConfig:
        path = self.get_parameter('scenario').value
        robot_id = int(self.get_parameter('robot_id').value)
        if not path:
            raise FormationError('parameter scenario: no scenario file given (-p scenario:=FILE)')
        v_max = float(self.get_parameter('v_max').value)
        omega_max = float(self.get_parameter('omega_max').value)
        limits = Limits(v_max if v_max > 0 else math.inf, omega_max if omega_max > 0 else math.inf)
        stale_after = float(self.get_parameter('stale_after').value)
        if not (stale_after > 0 and math.isfinite(stale_after)):
            raise FormationError(
                f'parameter stale_after: must be a positive number, got {stale_after!r}'
            )
        links = LinkImpairment(
            int(self.get_parameter('link_delay_steps').value),
            float(self.get_parameter('link_loss').value),
            int(self.get_parameter('link_seed').value),
        )
        return ControllerConfig.from_scenario(
            load_scenario(path), robot_id, stale_after, limits, links
        )

    # -- inputs ----------------------------------------------------------------------------
    def reference_callback(self, msg: VirtualCenter) -> None:
        self.refs[msg.step] = reference_from_msg(msg)
        if len(self.refs) > BUFFER_STEPS:
            del self.refs[min(self.refs)]
        if self.waiting_odom:
            waiting, self.waiting_odom = self.waiting_odom, []
            for state in waiting:
                self._handle_state(*state)

    def odom_callback(self, msg: Odometry) -> None:
        t_ns, x, y, yaw = odometry_pose(msg)
        self._handle_state(step_of(t_ns, self.period_ns), t_ns, x, y, yaw)

    def neighbour_callback(self, msg: TrackingError) -> None:
        j = msg.robot_id
        steps = self.neighbour_steps.get(j)
        if steps is None or self.config.links.lost(j, self.config.robot_id, msg.step):
            return
        e = np.array((msg.ex, msg.ey))
        steps[msg.step] = e
        if len(steps) > BUFFER_STEPS:
            del steps[min(steps)]
        self.neighbour_latest[j] = (stamp_ns(msg.header.stamp) * 1e-9, e)
        if j in self.stale:
            self.stale.discard(j)
            self.get_logger().info(
                f'neighbour {j} is back: its coupling term is used again', once=True
            )
        if self.pending is not None:
            self._try_command(force=False)

    # -- the step --------------------------------------------------------------------------
    def _handle_state(self, step: int, t_ns: int, x: float, y: float, yaw: float) -> None:
        ref = self.refs.get(step)
        if ref is None:
            self.waiting_odom.append((step, t_ns, x, y, yaw))
            return
        if self.pending is not None:
            # Real time only: the neighbours were slower than our next state.
            self._try_command(force=True)
        t = t_ns * 1e-9
        if self.first_t is None:
            self.first_t = t
        sample = self.core.observe(step, t, x, y, yaw, ref, (step * self.period_ns) * 1e-9)
        self.error_pub.publish(
            tracking_error_msg(self.config.robot_id, step, t_ns, sample.e, sample.theta_e)
        )
        self.pending = sample
        self.pending_ns = t_ns
        self._try_command(force=not (self.lockstep or self.wait_for_neighbours))

    def _neighbour_errors(self, sample: ErrorSample, force: bool) -> dict[int, np.ndarray] | None:
        """The neighbour errors to use for ``sample``, or None to keep waiting."""
        errors: dict[int, np.ndarray] = {}
        links = self.config.links
        i = self.config.robot_id
        for j, steps in self.neighbour_steps.items():
            wanted = links.source_step(j, i, sample.step) if links.active else sample.step
            if wanted is None:
                continue  # injected impairment: nothing from j yet (its term drops out)
            e = steps.get(wanted)
            if e is not None:
                errors[j] = e
                continue
            if self.lockstep:
                return None
            latest = self.neighbour_latest.get(j)
            first_t = sample.t if self.first_t is None else self.first_t
            heard_recently = latest is not None and sample.t - latest[0] <= self.config.stale_after
            in_grace = latest is None and sample.t - first_t <= self.config.stale_after
            if heard_recently or in_grace:
                if not force:
                    return None
                if latest is not None:
                    errors[j] = latest[1]
            elif j not in self.stale:
                self.stale.add(j)
                if j not in self.ever_stale:
                    self.ever_stale.add(j)
                    self.get_logger().warn(
                        f'neighbour {j}: no tracking error for more than '
                        f'{self.config.stale_after:g} s; leaving its coupling term out until it '
                        'is heard again (logged once)'
                    )
        return errors

    def _try_command(self, force: bool) -> None:
        sample = self.pending
        if sample is None:
            return
        errors = self._neighbour_errors(sample, force)
        if errors is None:
            return
        self.pending = None
        command = self.core.command(sample, errors)
        self.steps_computed += 1
        if command.saturated:
            self.steps_saturated += 1
            if self.steps_saturated == 1:
                self.get_logger().warn(
                    f'actuator limit reached at step {sample.step}: law v={command.v_law:.3g} '
                    f'omega={command.omega_law:.3g} clipped to v={command.v:.3g} '
                    f'omega={command.omega:.3g} (logged once; summary at shutdown)'
                )
        self._publish_command(sample, command)

    def report(self) -> str:
        """One line on what the limits did over the run."""
        limits = self.config.limits
        if not limits.active:
            return f'{self.steps_computed} steps computed, no actuator limits'
        share = 100.0 * self.steps_saturated / max(self.steps_computed, 1)
        return (
            f'{self.steps_computed} steps computed; limits v_max={limits.v_max:g} m/s, '
            f'omega_max={limits.omega_max:g} rad/s clipped {self.steps_saturated} ({share:.1f} %)'
        )

    def _publish_command(self, sample: ErrorSample, command: Command) -> None:
        i = self.config.robot_id
        stamp = time_msg(self.pending_ns)
        msg = StepCommand(robot_id=i, step=sample.step, v=command.v, omega=command.omega)
        msg.header.stamp = stamp
        msg.header.frame_id = f'robot{i}/base_link'
        self.step_cmd_pub.publish(msg)
        if self.twist_pub is not None:
            twist = Twist()
            twist.linear.x = command.v
            twist.angular.z = command.omega
            self.twist_pub.publish(twist)
        if self.status_every and sample.step % self.status_every == 0:
            status = ControllerStatus(
                robot_id=i,
                step=sample.step,
                v=command.v,
                omega=command.omega,
                v_desired=sample.desired.v,
                omega_desired=sample.desired.omega,
                mu_x=float(command.mu[0]),
                mu_y=float(command.mu[1]),
                lyapunov_share=command.lyapunov_share,
                missing_neighbours=len(command.missing),
                saturated=command.saturated,
            )
            status.header.stamp = stamp
            status.header.frame_id = 'world'
            self.status_pub.publish(status)


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    try:
        node = ControllerNode()
    except (FormationError, ParameterException) as err:
        print(f'controller: {err}', file=sys.stderr)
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
        print(f'controller {node.config.robot_id}: {node.report()}', flush=True)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
