"""One robot's controller node (``<stack>/robot{i}/controller``), one process per robot.

It runs in its robot's namespace (``-r __ns:=/robot{i}``) and knows only its own part of the
scenario (:class:`ControllerConfig`: its gains, its neighbours with their coupling gains, its
offset). It subscribes to its own ``odom``, the stack's ``virtual_center`` and the
``tracking_error`` of each neighbour j (``<stack>/robot{j}/tracking_error``). Per odometry
message (step k) it publishes its ``tracking_error`` of step k; once the neighbour errors for
step k are settled it publishes its command (``step_cmd``, which the simulator uses, and in real
time also Twist on ``cmd_vel`` for drivers that listen to velocity commands, while one is
matched: checked every :data:`TWIST_CHECK_STEPS` commands; with ``cmd_vel_stamped``
TwistStamped, stamped with the state's time in ``robot{i}/base_link``) and a ``status`` (every
``status_period``). The maths is :mod:`formation_ctrl.core.controller_core`, the choice of
neighbour errors (lockstep waits; real time uses the newest at once, or waits with
``wait_for_neighbours``; ``stale_after``; injected link impairment) is
:mod:`formation_ctrl.core.neighbours`; this file only converts and logs.

Trust (:mod:`formation_ctrl.core.trust`): a message on neighbour j's topic is used only if it
says robot j, this run (``run_id``), finite values and a step within the window around the
robot's own step; any other is dropped and counted per neighbour and reason (never stored),
with a warning naming the reason and the value (throttled: one per topic and reason every
:data:`DROP_LOG_PERIOD`; none for old steps, a late subscription's transient-local history),
and the totals go out in every ControllerStatus
(``rejected_messages``, ``stray_messages``) and in the end-of-run line. Off the step path, a
steady 1 Hz timer lists the publishers of each neighbour's topic and names, once, any that is
not ``<stack>/robot{j}/controller`` (an intruder: node, namespace, gid), and likewise any
publisher of ``virtual_center`` or ``formation_changes`` that is not the virtual centre. A
reference of another run is a stray, one with a non-finite value is rejected; bytes on any
input that are no message of its type are dropped (counted as ``malformed`` on a neighbour's
or the references' topic), never a crash.

Safety filter (a scenario with ``safety``): the controller also subscribes to every other
robot's ``odom``. This is *sensing*, not formation communication: it stands for the range
sensor a robot would use to see the robots near it (the formation law still uses only the
neighbours' tracking errors), and it passes
:func:`~formation_ctrl.core.safety.sensed_within` (own pose, the others' poses, the sensing
radius) to the core's command. In lockstep step k is computed only once every other robot's
pose of step k is in (so the run equals the reference simulator, which filters with the poses
of the same step); in real time the newest pose of each is used.

Formation changes: the scenario's scheduled changes are the core's segments
(:attr:`ControllerConfig.segments`); the node subscribes to the errors of every neighbour of
any configuration and the buffer wants those of ``neighbours_at(k)`` at step k. A change
accepted at run time arrives on the latched ``formation_changes`` topic (index 1, 2, ...); the
node applies them in index order (:meth:`FormationSchedule.with_entry`,
:meth:`RobotController.reschedule`, :meth:`NeighbourBuffer.set_neighbours`, subscriptions to
new neighbours) and computes step k only once it has applied ``ref(k).changes`` of them (the
VirtualCenter field), so every node uses the same configuration at every step.

The step path is lean (docs/benchmarks.md): odometry, references and neighbour errors are
taken as bytes and unpacked by :mod:`formation_ctrl.ros.wire` (no message objects), and the
error and the command go out as bytes written by it. In real time the command carries the
controller's steady-clock stamps (``error_sent_ns``, ``sent_ns``: CLOCK_MONOTONIC) from which
the simulator reports the latency of each hop; in lockstep they are 0, so runs stay
byte-identical.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.serialization import deserialize_message

from formation_ctrl.core.controller_core import (
    Command,
    ControllerConfig,
    ErrorSample,
    Limits,
    LinkImpairment,
    RobotController,
    yaw_from_quaternion,
)
from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.neighbours import (
    BUFFER_STEPS,
    Arrival,
    NeighbourBuffer,
    NeighbourPolicy,
    Trigger,
)
from formation_ctrl.core.safety import sensed_within
from formation_ctrl.core.scenario import load_scenario, schedule_of
from formation_ctrl.core.timebase import step_of
from formation_ctrl.core.trajectory import Reference
from formation_ctrl.core.trust import (
    KEPT_STEPS,
    MALFORMED,
    NON_FINITE,
    OLD_STEP,
    REASONS,
    ROBOT_ID,
    RUN_ID,
    STEP,
    Endpoint,
    LogThrottle,
    NeighbourTrust,
    intruders,
    same_run,
)
from formation_msgs.msg import (
    ControllerStatus,
    FormationChange,
    StepCommand,
    TrackingError,
    VirtualCenter,
)

from . import interfaces as ifc
from . import wire
from .convert import controller_status_msg, odometry_pose, reference_from_msg, stamp_ns
from .diagnostics import ControllerHealth, controller_status, diagnostic_array
from .params import DIGEST_HELP, SCENARIO_HINT, Param, load_parameters, on_change, required
from .qos import LATEST_QOS, profile
from .runner import EXIT_FAILED, StackNode, main_for
from .scheduling import rt_priority, use_fifo


@dataclass(frozen=True)
class ControllerParams:
    """The node's parameters (see :data:`PARAMETERS`)."""

    scenario: str
    scenario_digest: str
    robot_id: int
    lockstep: bool
    stale_after: float
    v_max: float
    omega_max: float
    link_delay_steps: int
    link_loss: float
    link_seed: int
    wait_for_neighbours: bool
    status_period: float
    run_id: int
    cmd_vel_stamped: bool


#: Run ids are uint32 in the messages.
MAX_RUN_ID = 2**32 - 1


def _positive(value: float) -> str | None:
    return None if value > 0 else 'must be > 0'


def _below_one(value: float) -> str | None:
    return None if value < 1 else 'must be < 1'


PARAMETERS = (
    Param(
        'scenario',
        '',
        'scenario YAML file',
        check=required(SCENARIO_HINT),
    ),
    Param('scenario_digest', '', DIGEST_HELP),
    Param('robot_id', 0, 'this robot, 1..n (the namespace must be robot{robot_id})', low=1),
    Param('lockstep', False, 'lockstep stepping'),
    Param(
        'stale_after',
        0.25,
        'real time: leave a neighbour out of mu_i after this long [s of sim time] without '
        'its tracking error',
        low=0.0,
        check=_positive,
        read_only=False,
    ),
    Param('v_max', 0.0, '|v| limit [m/s]; 0 = none', low=0.0),
    Param('omega_max', 0.0, '|omega| limit [rad/s]; 0 = none', low=0.0),
    Param(
        'link_delay_steps',
        0,
        'experiment: use neighbour errors this many steps late',
        low=0,
        high=LinkImpairment.MAX_LAG - 1,
    ),
    Param(
        'link_loss',
        0.0,
        'experiment: probability that a neighbour message is lost, in [0, 1)',
        low=0.0,
        high=1.0,
        check=_below_one,
    ),
    Param('link_seed', 0, 'seed of the injected losses'),
    Param(
        'wait_for_neighbours',
        False,
        "real time: wait for the neighbours' errors of the same step (up to the next "
        'odometry) instead of using the newest ones at once',
    ),
    Param(
        'status_period',
        0.05,
        'publish ControllerStatus every [s] of sim time; 0 = every step, < 0 = never',
    ),
    Param(
        'run_id',
        0,
        'run id stamped on the tracking errors and commands; references and neighbour errors '
        'of another non-zero run id are ignored and counted (0 = none: accept any)',
        low=0,
        high=MAX_RUN_ID,
    ),
    Param(
        'cmd_vel_stamped',
        False,
        'real time: publish geometry_msgs/TwistStamped on cmd_vel (stamp = the state time, '
        'frame_id = robot{i}/base_link) instead of Twist',
    ),
)


#: Re-check whether anyone subscribes to cmd_vel every this many commands (0.1 s at 200 Hz).
TWIST_CHECK_STEPS = 20
#: At most one warning per neighbour topic and reason of a dropped message every [s].
DROP_LOG_PERIOD = 5.0
#: Look for intruders on the neighbours' topics every [s] of steady time.
GRAPH_CHECK_PERIOD = 1.0
#: Publish the controller's health on /diagnostics every [s] of steady time.
DIAGNOSTICS_PERIOD = 1.0
_NS = 1_000_000_000
_STAMP = ('header.stamp.sec', 'header.stamp.nanosec')
_ODOMETRY = wire.ODOMETRY.reader(
    (*_STAMP, 'pose.pose.position.x', 'pose.pose.position.y', 'pose.pose.orientation.z',
     'pose.pose.orientation.w')
)  # fmt: skip
_ERROR = wire.TRACKING_ERROR.reader((*_STAMP, 'robot_id', 'run_id', 'step', 'ex', 'ey', 'theta_e'))
#: geometry_msgs/msg/TwistStamped (cmd_vel with ``cmd_vel_stamped``).
TWIST_STAMPED = wire.CdrLayout(
    'geometry_msgs/msg/TwistStamped',
    (
        *wire.HEADER,
        *((f'twist.{part}.{c}', 'float64') for part in ('linear', 'angular') for c in 'xyz'),
    ),
)
_REFERENCE = wire.VIRTUAL_CENTER.reader(
    ('run_id', 'changes', 'step', 'x', 'y', 'theta', 'dx', 'dy', 'dtheta', 'ddx', 'ddy', 'ddtheta')
)


def _deserialize(data: bytes, msg_type: Any) -> Any:
    """rclpy's deserialization of bytes :mod:`formation_ctrl.ros.wire` does not read; a
    WireError if they are no message of the type at all (the callbacks drop and count them,
    never crash)."""
    try:
        return deserialize_message(data, msg_type)
    except RuntimeError as err:  # rclpy's RMWError: not a message of this type
        raise wire.WireError(
            f'{len(data)} bytes are not a {msg_type.__name__} message ({err})'
        ) from err


def odometry_of(data: bytes) -> tuple[int, float, float, float]:
    """``(t_ns, x [m], y [m], yaw [rad, in (-pi, pi]])`` of a serialized planar Odometry
    (WireError if it is none)."""
    try:
        sec, nanosec, x, y, qz, qw = _ODOMETRY(data)
    except wire.WireError:
        return odometry_pose(_deserialize(data, Odometry))
    return sec * _NS + nanosec, x, y, yaw_from_quaternion(qz, qw)


def tracking_error_of(data: bytes) -> tuple[int, int, int, int, float, float, float]:
    """``(robot_id, run_id, step, t_ns, ex, ey [m], theta_e [rad])`` of a serialized
    TrackingError (WireError if it is none)."""
    try:
        sec, nanosec, robot_id, run_id, step, ex, ey, theta_e = _ERROR(data)
    except wire.WireError:
        m = _deserialize(data, TrackingError)
        return m.robot_id, m.run_id, m.step, stamp_ns(m.header.stamp), m.ex, m.ey, m.theta_e
    return robot_id, run_id, step, sec * _NS + nanosec, ex, ey, theta_e


def reference_of(data: bytes) -> tuple[int, int, int, Reference]:
    """``(run_id, changes, step, Reference)`` of a serialized VirtualCenter
    (WireError if it is none)."""
    try:
        run_id, changes, step, x, y, theta, dx, dy, dtheta, ddx, ddy, ddtheta = _REFERENCE(data)
    except wire.WireError:
        m = _deserialize(data, VirtualCenter)
        return m.run_id, m.changes, m.step, reference_from_msg(m)
    return (
        run_id,
        changes,
        step,
        Reference(
            np.array((x, y)), np.array((dx, dy)), np.array((ddx, ddy)), theta, dtheta, ddtheta
        ),
    )


def _finite_reference(ref: Reference) -> bool:
    """Whether every value of a reference is finite (one reference per step: not hot)."""
    values = (*ref.position, *ref.velocity, *ref.acceleration, ref.theta, ref.dtheta)
    return all(math.isfinite(v) for v in (*values, ref.ddtheta))


def _limits(params: ControllerParams) -> Limits:
    return Limits(
        params.v_max if params.v_max > 0 else math.inf,
        params.omega_max if params.omega_max > 0 else math.inf,
    )


def status_every(status_period: float, period_ns: int) -> int:
    """Publish a status every this many steps (0: never) for ``status_period`` [s]."""
    return 0 if status_period < 0 else max(1, round(status_period * 1e9 / period_ns))


class ControllerNode(StackNode):
    """The distributed formation controller of one robot (see the module docstring).

    ``kwargs`` go to :class:`rclpy.node.Node` (tests pass a context, a namespace and
    parameter overrides).
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(ifc.CONTROLLER_NODE, **kwargs)
        self.params = load_parameters(self, PARAMETERS, ControllerParams)
        p = self.params
        stack_ns = self._stack_namespace(p.robot_id)
        links = LinkImpairment(p.link_delay_steps, p.link_loss, p.link_seed)
        scenario = load_scenario(p.scenario, trusted_digest=p.scenario_digest or None)
        self.config = ControllerConfig.from_scenario(
            scenario,
            p.robot_id,
            p.stale_after,
            _limits(p),
            links,
        )
        self.core = RobotController(self.config)
        self.neighbours = NeighbourBuffer(
            p.robot_id,
            self.config.all_neighbours,
            links,
            NeighbourPolicy(p.lockstep, p.wait_for_neighbours, p.stale_after),
            buffer_steps=KEPT_STEPS,
            neighbours_at=self.config.neighbours_at,
        )
        #: Formation changes: the schedule in use, the run-time changes applied (in index order)
        #: and those received ahead of their turn; per step, the changes its reference requires
        #: (kept only while more than those applied).
        self.schedule = schedule_of(scenario)
        self.changes_applied = 0
        self.changes_ahead: dict[int, str] = {}
        self.ref_changes: dict[int, int] = {}
        self.stack_ns = stack_ns
        #: Which neighbour messages are trusted (core.trust), and the counts of those dropped.
        self.trust = NeighbourTrust(p.run_id)
        #: The newest step of the robot's own odometry (the centre of the trusted step window).
        self.own_step = 0
        self.drop_log = LogThrottle(DROP_LOG_PERIOD)
        self.neighbour_topics: dict[int, str] = {}
        #: The topics whose publishers are checked (graph_callback), with the one node that may
        #: publish there.
        centre = ifc.stack_node_name(ifc.VIRTUAL_CENTER_NODE, stack_ns)
        self.watched = {
            ifc.stack_topic(ifc.VIRTUAL_CENTER, stack_ns): centre,
            ifc.stack_topic(ifc.FORMATION_CHANGES, stack_ns): centre,
        }
        self.intruders_seen: set[tuple[str, str]] = set()
        #: Safety filter sensing (not formation communication): per other robot, lockstep its
        #: poses ``(x, y, yaw)`` by step, real time its newest ``(step, (x, y, yaw))``.
        self.others = tuple(j for j in scenario.robot_ids if j != p.robot_id)
        self.sensed_steps: dict[int, dict[int, tuple[float, float, float]]] = {}
        self.sensed_newest: dict[int, tuple[int, tuple[float, float, float]]] = {}
        self.steps_filtered = 0
        self.steps_fallback = 0
        #: Steps with a neighbour left out, the last step's missing neighbours, and the totals
        #: at the start of the current /diagnostics window (at steady time ``window_start``).
        self.steps_missing = 0
        self.missing_now: tuple[int, ...] = ()
        self.period_ns = self.config.period_ns
        self.status_every = status_every(p.status_period, self.period_ns)
        self.refs: dict[int, Reference] = {}
        self.waiting_odom: list[tuple[int, int, float, float, float]] = []
        self.pending: ErrorSample | None = None
        self.pending_ns = 0
        self.steps_computed = 0
        self.steps_saturated = 0
        #: Real time: steady-clock stamps in the commands (lockstep: 0, deterministic bytes).
        self.stamped = not p.lockstep
        self.error_sent_ns = 0
        self.twist_wanted = False
        i = p.robot_id
        self.write_error = wire.TRACKING_ERROR.writer(
            {'header.frame_id': ifc.WORLD_FRAME},
            (*_STAMP, 'robot_id', 'run_id', 'step', 'ex', 'ey', 'theta_e'),
        )
        self.write_command = wire.STEP_COMMAND.writer(
            {'header.frame_id': ifc.base_link_frame(i)},
            (*_STAMP, 'robot_id', 'run_id', 'step', 'v', 'omega', 'error_sent_ns', 'sent_ns'),
        )
        self.write_twist = wire.TWIST.writer({}, ('linear.x', 'angular.z'))
        self.write_twist_stamped = TWIST_STAMPED.writer(
            {'header.frame_id': ifc.base_link_frame(i)},
            (*_STAMP, 'twist.linear.x', 'twist.angular.z'),
        )
        self.twist_stamped = p.cmd_vel_stamped

        self.error_pub = self.create_publisher(
            TrackingError, ifc.TRACKING_ERROR.name, profile(ifc.TRACKING_ERROR)
        )
        self.status_pub = self.create_publisher(
            ControllerStatus, ifc.STATUS.name, profile(ifc.STATUS)
        )
        self.step_cmd_pub = self.create_publisher(
            StepCommand, ifc.STEP_CMD.name, profile(ifc.STEP_CMD)
        )
        self.twist_pub = (
            None
            if p.lockstep
            else self.create_publisher(
                TwistStamped if p.cmd_vel_stamped else Twist,
                ifc.CMD_VEL.name,
                profile(ifc.CMD_VEL),
            )
        )
        # Real time: only the newest odometry (a backlog would feed the loop stale states).
        odom_qos = profile(ifc.ODOM) if p.lockstep else LATEST_QOS
        self.create_subscription(Odometry, ifc.ODOM.name, self.odom_callback, odom_qos, raw=True)
        self.create_subscription(
            VirtualCenter,
            ifc.stack_topic(ifc.VIRTUAL_CENTER, stack_ns),
            self.reference_callback,
            profile(ifc.VIRTUAL_CENTER),
            raw=True,
        )
        for j in self.config.all_neighbours:
            self._subscribe_neighbour(j)
        self.create_subscription(
            FormationChange,
            ifc.stack_topic(ifc.FORMATION_CHANGES, stack_ns),
            self.formation_change_callback,
            profile(ifc.FORMATION_CHANGES),
        )
        if self.config.safety is not None:
            for j in self.others:
                self.sensed_steps[j] = {}
                self.create_subscription(
                    Odometry,
                    ifc.robot_topic(ifc.ODOM, j, stack_ns),
                    functools.partial(self.sensed_callback, j),
                    odom_qos,
                    raw=True,
                )
        # Off the step path: who publishes on the neighbours' topics (intruders).
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(GRAPH_CHECK_PERIOD, self.graph_callback, clock=steady)
        self.diagnostics_pub = self.create_publisher(
            DiagnosticArray, ifc.DIAGNOSTICS.name, profile(ifc.DIAGNOSTICS)
        )
        self.window_start = time.monotonic()
        self.window_totals = self._totals()
        self.create_timer(DIAGNOSTICS_PERIOD, self.diagnostics_callback, clock=steady)
        on_change(self, PARAMETERS, lambda: self.params, self._parameters_changed)
        priority = rt_priority(os.environ)
        problem = '' if p.lockstep else use_fifo(priority)  # real time only (module doc)
        if problem:
            self.get_logger().warning(problem, once=True)
        fifo = f', SCHED_FIFO {priority}' if priority and not (p.lockstep or problem) else ''
        self.get_logger().info(
            f'robot {p.robot_id}: neighbours {list(self.config.neighbours) or "none"}, '
            f'{"lockstep" if p.lockstep else "real time"}, period {self.period_ns * 1e-6:g} ms'
            f'{fifo}, run id {p.run_id or "none"}'
        )

    def _stack_namespace(self, robot_id: int) -> str:
        """The stack namespace, checking that the node runs in robot ``robot_id``'s."""
        namespace = self.get_namespace()
        expected = ifc.robot_namespace(robot_id)
        if namespace.rstrip('/').rpartition('/')[2] != expected:
            raise FormationError(
                f'the controller of robot {robot_id} runs in namespace {namespace!r}: it must '
                f'run in .../{expected} (start it with --ros-args -r __ns:=/{expected})'
            )
        return ifc.stack_namespace_of(namespace)

    def _subscribe_neighbour(self, j: int) -> None:
        """Take robot ``j``'s tracking errors from its topic (the topic says who sent them)."""
        if j in self.neighbour_topics:
            return
        topic = ifc.robot_topic(ifc.TRACKING_ERROR, j, self.stack_ns)
        self.neighbour_topics[j] = topic
        self.watched[topic] = ifc.controller_node_name(j, self.stack_ns)
        self.create_subscription(
            TrackingError,
            topic,
            functools.partial(self.neighbour_callback, j),
            profile(ifc.TRACKING_ERROR),
            raw=True,
        )

    def _parameters_changed(self, params: ControllerParams) -> None:
        if params.stale_after != self.params.stale_after:
            self.neighbours.policy = dataclasses.replace(
                self.neighbours.policy, stale_after=params.stale_after
            )
            self.get_logger().info(f'stale_after is now {params.stale_after:g} s')
        self.params = params

    # -- inputs ----------------------------------------------------------------------------
    def reference_callback(self, data: bytes) -> None:
        try:
            run_id, changes, step, ref = reference_of(data)
        except wire.WireError as err:
            self.trust.malformed(0)
            self._dropped_reference(MALFORMED, str(err))
            return
        own_run = self.trust.run_id
        if run_id != own_run and run_id and own_run:
            self._stray('a reference', run_id, step)
            return
        if not _finite_reference(ref):
            self.trust.reject(0, NON_FINITE)
            self._dropped_reference(NON_FINITE, f'step {step}: {ref}')
            return
        refs = self.refs
        refs[step] = ref
        if changes > self.changes_applied:
            self.ref_changes[step] = changes
        if len(refs) > BUFFER_STEPS:
            oldest = min(refs)
            del refs[oldest]
            self.ref_changes.pop(oldest, None)
        if self.waiting_odom:
            waiting, self.waiting_odom = self.waiting_odom, []
            for state in waiting:
                self._handle_state(*state)

    def odom_callback(self, data: bytes) -> None:
        try:
            t_ns, x, y, yaw = odometry_of(data)
        except wire.WireError as err:
            self._bad_odometry(ifc.ODOM.name, err)
            return
        step = step_of(t_ns, self.period_ns)
        if step > self.own_step:
            self.own_step = step
        self._handle_state(step, t_ns, x, y, yaw)

    def sensed_callback(self, j: int, data: bytes) -> None:
        """Robot ``j``'s odometry, sensed for the safety filter (module docstring)."""
        try:
            t_ns, x, y, yaw = odometry_of(data)
        except wire.WireError as err:
            self._bad_odometry(ifc.robot_topic(ifc.ODOM, j, self.stack_ns), err)
            return
        step = step_of(t_ns, self.period_ns)
        if self.params.lockstep:
            poses = self.sensed_steps[j]
            poses[step] = (x, y, yaw)
            if len(poses) > KEPT_STEPS:
                del poses[min(poses)]
            if self.pending is not None and self.pending.step == step:
                self._try_command(Trigger.NEIGHBOUR)
        else:
            newest = self.sensed_newest.get(j)
            if newest is None or step >= newest[0]:
                self.sensed_newest[j] = (step, (x, y, yaw))

    def _sensed(self, step: int) -> list[tuple[int, tuple[float, float, float]]] | None:
        """The other robots' poses for the sample of ``step``: lockstep those of ``step``
        (None until every one is in), real time the newest heard."""
        if not self.params.lockstep:
            return [(j, pose) for j, (_, pose) in self.sensed_newest.items()]
        out = []
        for j, poses in self.sensed_steps.items():
            pose = poses.get(step)
            if pose is None:
                return None
            out.append((j, pose))
        return out

    def formation_change_callback(self, msg: FormationChange) -> None:
        """A run-time formation change (latched): applied in index order (module docstring)."""
        if not same_run(self.trust.run_id, msg.run_id):
            self._stray('a formation change', msg.run_id, msg.step)
            return
        index = int(msg.index)
        if index <= self.changes_applied or index in self.changes_ahead:
            return  # already applied or waiting (a latched message heard again)
        self.changes_ahead[index] = msg.entry
        applied = False
        while self.changes_applied + 1 in self.changes_ahead:
            n = self.changes_applied + 1
            if not self._apply_change(n, self.changes_ahead.pop(n)):
                return
            applied = True
        if applied and self.waiting_odom:
            waiting, self.waiting_odom = self.waiting_odom, []
            for state in waiting:
                self._handle_state(*state)

    def _apply_change(self, index: int, entry: str) -> bool:
        """Apply run-time change ``index`` (its canonical JSON ``entry``); False if it cannot
        be (the node fails: every node must run the same schedule)."""
        try:
            schedule = self.schedule.with_entry(entry, label=f'run-time change {index}')
            self.core.reschedule(schedule)
        except FormationError as err:
            self.fail(EXIT_FAILED, f'robot {self.config.robot_id}: run-time change {index}: {err}')
            return False
        self.schedule = schedule
        self.config = config = self.core.config
        self.neighbours.set_neighbours(config.all_neighbours, config.neighbours_at)
        for j in config.all_neighbours:
            self._subscribe_neighbour(j)
        self.changes_applied = index
        step = schedule.changes[-1].step if schedule.changes else 0
        self.get_logger().info(
            f'run-time change {index} applied (from step {step}): neighbours now '
            f'{list(config.neighbours_at(step)) or "none"}'
        )
        return True

    def _changes_missing(self, step: int) -> bool:
        """Whether the reference of ``step`` requires changes not applied yet."""
        required = self.ref_changes.get(step, 0)
        if required <= self.changes_applied:
            self.ref_changes.pop(step, None)
            return False
        return True

    def neighbour_callback(self, j: int, data: bytes) -> None:
        """A message on neighbour ``j``'s tracking_error topic: kept only if trusted."""
        try:
            robot_id, run_id, step, t_ns, ex, ey, theta_e = tracking_error_of(data)
        except wire.WireError as err:
            self.trust.malformed(j)
            if self.drop_log.due((j, MALFORMED), time.monotonic()):
                self.get_logger().warning(
                    f'dropped a message on {self.neighbour_topics[j]} ({MALFORMED}): {err}; '
                    f'{self.trust.count(j, MALFORMED)} so far'
                )
            return
        reason = self.trust.check(j, self.own_step, robot_id, run_id, step, ex, ey, theta_e)
        if reason is not None:
            if reason is not OLD_STEP:
                self._dropped(j, reason, robot_id, run_id, step, (ex, ey, theta_e))
            return
        arrival = self.neighbours.receive(j, step, t_ns * 1e-9, np.array((ex, ey)))
        if arrival is Arrival.IGNORED:
            return
        if arrival is Arrival.BACK:
            self.get_logger().info(
                f'neighbour {j} is back: its coupling term is used again', once=True
            )
        if self.pending is not None:
            self._try_command(Trigger.NEIGHBOUR)

    def _dropped(
        self,
        j: int,
        reason: str,
        robot_id: int,
        run_id: int,
        step: int,
        values: tuple[float, float, float],
    ) -> None:
        """Log a dropped neighbour message (throttled per topic and reason)."""
        if not self.drop_log.due((j, reason), time.monotonic()):
            return
        own = self.own_step
        detail = {
            ROBOT_ID: f'it says robot_id {robot_id}',
            RUN_ID: f'it is of run {run_id}, this run is {self.trust.run_id}',
            NON_FINITE: 'non-finite values (ex, ey, theta_e) = ({}, {}, {})'.format(*values),
            STEP: f'step {step} is beyond {own + self.trust.window}, {self.trust.window} steps '
            f'ahead of the own step {own}',
        }[reason]
        self.get_logger().warning(
            f'dropped a message on {self.neighbour_topics[j]} ({reason}): {detail}; '
            f'{self.trust.count(j, reason)} dropped for this reason so far (at most one line '
            f'per {DROP_LOG_PERIOD:g} s per topic and reason)'
        )

    def _dropped_reference(self, reason: str, detail: str) -> None:
        if self.drop_log.due(('reference', reason), time.monotonic()):
            self.get_logger().warning(
                f'dropped a reference ({reason}): {detail}; {self.trust.count(0, reason)} so far '
                f'(at most one line per {DROP_LOG_PERIOD:g} s)'
            )

    def _bad_odometry(self, topic: str, err: wire.WireError) -> None:
        if self.drop_log.due(('odometry', topic), time.monotonic()):
            self.get_logger().warning(f'dropped a message on {topic}: {err}')

    def _stray(self, what: str, run_id: int, step: int) -> None:
        """Count and log (throttled) ``what`` of step ``step`` of another run ``run_id``."""
        count = self.trust.count_stray()
        if self.drop_log.due(what, time.monotonic()):
            self.get_logger().warning(
                f'ignored {what} of run {run_id} (step {step}): this run is '
                f'{self.trust.run_id}; {count} stray messages so far (at most one line per '
                f'{DROP_LOG_PERIOD:g} s)'
            )

    def graph_callback(self) -> None:
        """Name every publisher of a neighbour's topic that is not that neighbour's controller,
        and of the references or formation changes that is not the virtual centre (once per
        publisher)."""
        for topic, expected in self.watched.items():
            found = [
                Endpoint(info.node_namespace, info.node_name, bytes(info.endpoint_gid).hex())
                for info in self.get_publishers_info_by_topic(topic)
            ]
            for intruder in intruders(found, expected):
                if (topic, intruder.gid) in self.intruders_seen:
                    continue
                self.intruders_seen.add((topic, intruder.gid))
                self.get_logger().warning(
                    f'intruder on {topic}: node {intruder.node} (namespace '
                    f'{intruder.namespace!r}, name {intruder.name!r}, gid {intruder.gid}) '
                    f'publishes there; only {expected} should. Its messages are checked like '
                    'any other (run id, finite values; on a tracking_error topic also the robot '
                    'id and the step window), but one that passes cannot be told apart'
                )

    def _totals(self) -> tuple[int, ...]:
        """The counts a /diagnostics window takes differences of."""
        trust = self.trust
        return (
            self.own_step,
            self.steps_computed,
            self.steps_missing,
            self.steps_saturated,
            self.steps_filtered,
            self.steps_fallback,
            trust.rejected,
            trust.stray,
        )

    def diagnostics_callback(self) -> None:
        """This controller's health over the last window on /diagnostics (off the step path).

        Real time: the target rate is the pace of the robot's own odometry (every step the
        simulator took should have been computed); lockstep: none (as fast as the stack goes).
        """
        now = time.monotonic()
        totals = self._totals()
        own, steps, missing, saturated, filtered, fallback, rejected, stray = (
            a - b for a, b in zip(totals, self.window_totals, strict=True)
        )
        window = now - self.window_start
        self.window_start, self.window_totals = now, totals
        health = ControllerHealth(
            robot_id=self.config.robot_id,
            sim_time=self.pending_ns * 1e-9,
            steps=steps,
            window=window,
            target_rate=0.0 if self.params.lockstep or window <= 0 else own / window,
            neighbours=self.config.neighbours_at(self.own_step),
            missing_now=self.missing_now,
            missing_steps=missing,
            saturated_steps=saturated,
            rejected_messages=rejected,
            stray_messages=stray,
            filtered_steps=filtered,
            fallback_steps=fallback,
        )
        status = controller_status(health, stack_ns=self.stack_ns)
        self.diagnostics_pub.publish(diagnostic_array([status], self.pending_ns))

    # -- the step --------------------------------------------------------------------------
    def _handle_state(self, step: int, t_ns: int, x: float, y: float, yaw: float) -> None:
        ref = self.refs.get(step)
        if ref is None or (self.ref_changes and self._changes_missing(step)):
            self.waiting_odom.append((step, t_ns, x, y, yaw))
            return
        if self.pending is not None:
            # Real time only: the neighbours were slower than our next state.
            self._try_command(Trigger.NEXT_SAMPLE)
        sample = self.core.observe(
            step, t_ns * 1e-9, x, y, yaw, ref, (step * self.period_ns) * 1e-9
        )
        ex, ey = sample.e.tolist()
        sec, nanosec = divmod(t_ns, _NS)
        data = self.write_error(
            sec,
            nanosec,
            self.config.robot_id,
            self.trust.run_id,
            step,
            ex,
            ey,
            float(sample.theta_e),
        )
        self.error_sent_ns = time.monotonic_ns() if self.stamped else 0
        self.error_pub.publish(data)
        self.pending = sample
        self.pending_ns = t_ns
        self._try_command(Trigger.OWN_SAMPLE)

    def _try_command(self, trigger: Trigger) -> None:
        sample = self.pending
        if sample is None:
            return
        safety = self.config.safety
        others = None
        if safety is not None:
            others = self._sensed(sample.step)
            if others is None:
                return  # lockstep: a sensed pose of this step is still missing
        selection = self.neighbours.select(sample.step, sample.t, trigger)
        for j in selection.dropped:
            self.get_logger().warning(
                f'neighbour {j}: no tracking error for more than '
                f'{self.neighbours.policy.stale_after:g} s; leaving its coupling term out until '
                'it is heard again (logged once)'
            )
        if selection.errors is None:
            return
        self.pending = None
        if safety is not None and others is not None:
            sensed = sensed_within(sample.pose, others, safety.sensing_radius)
            for poses in self.sensed_steps.values():
                poses.pop(sample.step, None)
            command = self.core.command(sample, selection.errors, sensed)
            self.steps_filtered += command.filtered
            self.steps_fallback += command.fallback
        else:
            command = self.core.command(sample, selection.errors)
        self.steps_computed += 1
        if command.missing or self.missing_now:
            self.missing_now = command.missing
            self.steps_missing += bool(command.missing)
        if command.saturated:
            self.steps_saturated += 1
            if self.steps_saturated == 1:
                self.get_logger().warning(
                    f'actuator limit reached at step {sample.step}: law v={command.v_law:.3g} '
                    f'omega={command.omega_law:.3g} clipped to v={command.v:.3g} '
                    f'omega={command.omega:.3g} (logged once; summary at shutdown)'
                )
        self._publish_command(sample, command)

    def _publish_command(self, sample: ErrorSample, command: Command) -> None:
        i = self.config.robot_id
        v, omega = float(command.v), float(command.omega)
        sec, nanosec = divmod(self.pending_ns, _NS)
        sent = time.monotonic_ns() if self.stamped else 0
        data = self.write_command(
            sec, nanosec, i, self.trust.run_id, sample.step, v, omega, self.error_sent_ns, sent
        )
        self.step_cmd_pub.publish(data)
        twist = self.twist_pub
        if twist is not None:
            if self.steps_computed % TWIST_CHECK_STEPS == 1:
                self.twist_wanted = twist.get_subscription_count() > 0
            if self.twist_wanted:
                if self.twist_stamped:
                    twist.publish(self.write_twist_stamped(sec, nanosec, v, omega))
                else:
                    twist.publish(self.write_twist(v, omega))
        if self.status_every and sample.step % self.status_every == 0:
            trust = self.trust
            self.status_pub.publish(
                controller_status_msg(
                    i,
                    sample,
                    command,
                    self.pending_ns,
                    trust.run_id,
                    trust.rejected,
                    trust.stray,
                )
            )

    # -- the end ---------------------------------------------------------------------------
    def report(self) -> str:
        """One line on what the limits (and the safety filter) did over the run."""
        limits = self.config.limits
        filtered = (
            ''
            if self.config.safety is None
            else f'; safety filter changed {self.steps_filtered}, fell back {self.steps_fallback}'
        )
        if not limits.active:
            return f'{self.steps_computed} steps computed, no actuator limits{filtered}'
        share = 100.0 * self.steps_saturated / max(self.steps_computed, 1)
        return (
            f'{self.steps_computed} steps computed; limits v_max={limits.v_max:g} m/s, '
            f'omega_max={limits.omega_max:g} rad/s clipped {self.steps_saturated} ({share:.1f} %)'
            f'{filtered}'
        )

    def dropped_report(self) -> str:
        """One line on the neighbour messages dropped over the run (per neighbour and reason)."""
        counts = self.trust.counts
        if not counts:
            return 'no neighbour message dropped'
        parts = [
            f'robot {j} {reason} {counts[(j, reason)]}'
            for j in sorted({j for j, _ in counts})
            for reason in REASONS
            if (j, reason) in counts
        ]
        return (
            f'dropped {self.trust.rejected} rejected and {self.trust.stray} stray messages '
            f'({", ".join(parts)})'
        )

    def on_finish(self) -> None:
        i = self.config.robot_id
        print(f'controller {i}: {self.report()}; {self.dropped_report()}', flush=True)


main = main_for(ControllerNode, ifc.CONTROLLER_NODE)

if __name__ == '__main__':
    main()
