"""The unicycle simulator node (/unicycle_sim): every robot of a scenario, /clock, odometry.

Sim time advances in fixed steps (the control period in lockstep, 1/``rate`` in real time);
over a step every robot moves exactly along the arc of the command it holds, then /clock
(every ``clock_period``) and every robot{i}/odom of the new step go out. This file only talks
to ROS; the run itself is pure code:

* :mod:`unicycle_sim.gate`: sim time starts at 0 once every node waited for is up and matched;
* :mod:`unicycle_sim.stepper`: when a step is taken; lockstep (every robot's StepCommand for
  step k in, paced if ``real_time_factor`` > 0, ``step_timeout``) or real time (wall-clock
  pace on an absolute schedule, ``deadline``, ``cmd_timeout``);
* :mod:`unicycle_sim.simulation`: the fleet, displacements (scheduled, or requested on
  /perturb, at the next step boundary), the robots' limits, proximity, the watchdog, the hop
  latencies (:mod:`unicycle_sim.pacing`), the health windows and the end-of-run
  :mod:`~unicycle_sim.summary` (JSON to ``summary``).

Off the step path: /tf (``world -> robot{i}/base_link`` of every robot, stamped with the sim
time of the state) goes out after the step's odometry and /clock, every ``tf_rate`` [Hz of sim
time] in both modes (a viewer's rate; 0 = never) and only while someone subscribes;
/diagnostics (:mod:`formation_ctrl.ros.diagnostics`) at 1 Hz of wall time. StepCommands whose
``run_id`` is not the simulator's (both non-zero) are ignored and counted.

The step path is lean (docs/benchmarks.md): odometry goes out as bytes written by
:mod:`formation_ctrl.ros.wire` (no message objects), StepCommands are taken as bytes and
unpacked, wall times are ``time.monotonic_ns()`` (the steady clock of the timers), and one
timer, re-armed for the next due time or deadline, paces the run (no polling timer).
"""

from __future__ import annotations

import json
import os
import signal
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import String

from formation_ctrl.core.errors import shorten
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.ros import interfaces as ifc
from formation_ctrl.ros import wire
from formation_ctrl.ros.convert import stamp_ns, time_msg
from formation_ctrl.ros.diagnostics import SimulatorHealth, diagnostic_array, simulator_status
from formation_ctrl.ros.params import (
    DIGEST_HELP,
    SCENARIO_HINT,
    Param,
    load_parameters,
    on_change,
    required,
)
from formation_ctrl.ros.qos import LATCHED_QOS, LATEST_QOS, profile
from formation_ctrl.ros.runner import (
    EXIT_BAD_INPUT,
    EXIT_OK,
    EXIT_PARTICIPANT_MISSING,
    StackNode,
    main_for,
)
from formation_ctrl.ros.scheduling import rt_priority, tighten_timer_slack, use_fifo
from formation_ctrl.ros.tf import RobotFrames
from formation_msgs.msg import PerturbationEvent, StepCommand
from formation_msgs.srv import Perturb
from tf2_msgs.msg import TFMessage
from unicycle_sim import gate
from unicycle_sim.simulation import Boundary, Simulation
from unicycle_sim.stepper import Step, StepTiming
from unicycle_sim.summary import write_summary


@dataclass(frozen=True)
class SimParams:
    """The node's parameters (see :data:`PARAMETERS`)."""

    scenario: str
    scenario_digest: str
    lockstep: bool
    rate: float
    real_time_factor: float
    duration: float
    cmd_timeout: float
    deadline: float
    twist_commands: bool
    contact_distance: float
    wait_for_stack: bool
    wait_for_nodes: tuple[str, ...]
    startup_timeout: float
    step_timeout: float
    clock_period: float
    progress_period: float
    summary: str
    run_id: int
    tf_rate: float


def _below_one(value: float) -> str | None:
    return None if value < 1.0 else 'must be below 1 (a fraction of a step)'


def _in_a_directory(value: str) -> str | None:
    return None if not value or Path(value).parent.is_dir() else 'is in no existing directory'


DAY = 86400.0
#: The StepCommand fields the simulator reads, in message order.
_COMMAND = wire.STEP_COMMAND.reader(
    ('header.stamp.sec', 'header.stamp.nanosec', 'robot_id', 'run_id', 'step', 'v', 'omega',
     'error_sent_ns', 'sent_ns')
)  # fmt: skip
_CLOCK = wire.CLOCK.writer({}, ('clock.sec', 'clock.nanosec'))
#: Shortest delay [ns] the wake-up timer is armed with (a due time already past: at once).
_SOON_NS = 1000


#: Wall period [s] of /diagnostics.
DIAGNOSTICS_PERIOD = 1.0
#: The /perturb service's QoS: reliable, volatile (a client's requests are volatile) and deep,
#: so that a burst of requests (thousands, from several clients at once) is queued and every
#: one answered instead of overflowing rmw's default depth of 10 (issue 11; no profile of
#: formation_ctrl.ros.qos is volatile and deep). The replies share the depth; a client that
#: sends such a burst needs a deep profile too (its replies queue on its side: with rmw's
#: default depth three such clients got 310 of 3000 replies from this server).
PERTURB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10_000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def command_fields(data: bytes) -> tuple[int, int, int, int, float, float, int, int]:
    """``(stamp_ns, robot_id, run_id, step, v, omega, error_sent_ns, sent_ns)`` of a serialized
    StepCommand (rclpy deserializes what :mod:`formation_ctrl.ros.wire` cannot read); a
    WireError if the bytes are no StepCommand at all."""
    try:
        sec, nanosec, robot_id, run_id, step, v, omega, error_sent, sent = _COMMAND(data)
    except wire.WireError:
        try:
            m = deserialize_message(data, StepCommand)
        except RuntimeError as err:  # rclpy's RMWError: not a message of this type
            raise wire.WireError(f'{len(data)} bytes are not a StepCommand ({err})') from err
        return (
            stamp_ns(m.header.stamp),
            m.robot_id,
            m.run_id,
            m.step,
            m.v,
            m.omega,
            m.error_sent_ns,
            m.sent_ns,
        )
    return sec * 1_000_000_000 + nanosec, robot_id, run_id, step, v, omega, error_sent, sent


# fmt: off
PARAMETERS = (
    Param('scenario', '', 'scenario YAML file', check=required(SCENARIO_HINT)),
    Param('scenario_digest', '', DIGEST_HELP),
    Param('lockstep', False, 'lockstep stepping'),
    Param('rate', 0.0, 'real-time tick rate [Hz]; 0 = control rate', 0.0, 1e6),
    Param('real_time_factor', 1.0,
          'pace [sim s per wall s]; lockstep: 0 = as fast as possible', 0.0, 1e6),
    Param('duration', 0.0, 'run length [s]; 0 = the scenario duration', 0.0, 1e9),
    Param('cmd_timeout', 0.5, 'real time: stop a robot after [s] without command', 0.0, DAY),
    Param('deadline', 0.5,
          'real time: a due step waits at most this fraction of a step for late commands',
          0.0, 1.0, check=_below_one),
    Param('twist_commands', False,
          'real time: take commands as Twist on /robot{i}/cmd_vel (any driver, e.g. a '
          "teleop) instead of the controllers' step-tagged StepCommand"),
    Param('contact_distance', 0.1,
          'report robots closer than this [m] (centre to centre); 0 = never', 0.0, 1e6),
    Param('wait_for_stack', True, 'start only when every controller and /virtual_center is up'),
    Param('wait_for_nodes', [''],
          'further node names to wait for before starting, e.g. /recorder'),
    Param('startup_timeout', 120.0, 'give up waiting for the stack after [s]', 0.0, DAY),
    Param('step_timeout', 10.0, 'lockstep: give up on a step after [s] (wall)', 0.0, DAY),
    Param('clock_period', 0.05, 'publish /clock every [s] of sim time (0 = every step)',
          0.0, DAY),
    Param('progress_period', 2.0, 'log progress every [s] (wall); 0 = never (settable)',
          0.0, DAY, read_only=False),
    Param('summary', '', 'write the end-of-run summary JSON to this file; empty = none',
          check=_in_a_directory),
    Param('run_id', 0, "this run's id (the launcher's); StepCommands of another run id are "
          'ignored and counted; 0 = none: take any', 0, 2**32 - 1),
    Param('tf_rate', 20.0, '/tf (world -> robot{i}/base_link) every [Hz of sim time], only '
          'while subscribed; 0 = never', 0.0, 1e6),
)
# fmt: on


class UnicycleSimNode(StackNode):
    """Simulates every robot of a scenario (see the module docstring)."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(ifc.SIM_NODE, **kwargs)
        self.params = p = load_parameters(self, PARAMETERS, SimParams)
        sc = load_scenario(p.scenario, trusted_digest=p.scenario_digest or None)
        tm = StepTiming.of(
            period_ns=sc.period_ns, control_rate=sc.control_rate, scenario_duration=sc.duration,
            lockstep=p.lockstep, rate=p.rate, real_time_factor=p.real_time_factor,
            duration=p.duration, clock_period=p.clock_period, deadline=p.deadline,
            cmd_timeout=p.cmd_timeout, tf_rate=p.tf_rate,
        )  # fmt: skip
        self.sim = Simulation(sc, tm, p.contact_distance, p.run_id)
        self.ids = sc.robot_ids
        self.stack_ns = self.get_namespace()
        waits = gate.wait_list(
            p.wait_for_nodes, self.ids, stack=p.wait_for_stack, stack_ns=self.stack_ns
        )
        self.gate = gate.StartupGate(waits, int(p.startup_timeout * 1e9))
        self.recorder_ready = not self.gate.needs_recorder
        #: The recorder's last report of matched publishers per recorded topic (None: none yet).
        self.recorder_matched: dict[str, int] | None = None
        if self.gate.needs_recorder:
            self.create_subscription(
                String, gate.READY_TOPIC, self.recorder_ready_callback, LATCHED_QOS
            )
            self.create_subscription(
                String, gate.MATCHED_TOPIC, self.recorder_matched_callback, LATCHED_QOS
            )
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.reason = ''
        #: True from t = 0 until the run finishes (the callbacks' cheap check).
        self.live = False
        self.clock_pub = self.create_publisher(ClockMsg, ifc.CLOCK.name, profile(ifc.CLOCK))
        self.event_pub = self.create_publisher(
            PerturbationEvent, ifc.PERTURBATIONS.name, profile(ifc.PERTURBATIONS)
        )
        self.odom_pubs: dict[int, Publisher] = {}
        self.odom_writers: list[wire.OdometryWriter] = []
        self.cmd_subs: dict[int, Subscription] = {}
        for i in self.ids:
            ns = ifc.robot_namespace(i)
            self.odom_pubs[i] = self.create_publisher(
                Odometry, f'{ns}/{ifc.ODOM.name}', profile(ifc.ODOM)
            )
            self.odom_writers.append(wire.OdometryWriter('world', ifc.base_link_frame(i)))
            if p.twist_commands and not p.lockstep:
                self.cmd_subs[i] = self.create_subscription(
                    Twist,
                    f'{ns}/{ifc.CMD_VEL.name}',
                    partial(self.cmd_vel_callback, robot_id=i),
                    LATEST_QOS,
                )
            else:
                self.cmd_subs[i] = self.create_subscription(
                    StepCommand,
                    f'{ns}/{ifc.STEP_CMD.name}',
                    self.step_command_callback,
                    profile(ifc.STEP_CMD),
                    raw=True,
                )
        self.odom_out = [
            (self.odom_pubs[i], w) for i, w in zip(self.ids, self.odom_writers, strict=True)
        ]
        self.frames = RobotFrames(self.ids)
        self.tf_pub = (
            self.create_publisher(TFMessage, ifc.TF.name, profile(ifc.TF)) if tm.tf_every else None
        )
        self.diagnostics_pub = self.create_publisher(
            DiagnosticArray, ifc.DIAGNOSTICS.name, profile(ifc.DIAGNOSTICS)
        )
        self.create_timer(DIAGNOSTICS_PERIOD, self.diagnostics_callback, clock=self.steady)
        self.create_service(
            Perturb, ifc.PERTURB.name, self.perturb_callback, qos_profile=PERTURB_QOS
        )
        self.gate_since = self._now()
        self.gate_timer = self.create_timer(0.02, self.gate_callback, clock=self.steady)
        self.progress_timer: Timer | None = None
        self._set_progress_timer()
        on_change(self, PARAMETERS, lambda: self.params, self._apply_params)
        self.create_timer(0.25, self.watchdog_callback, clock=self.steady)
        # Real time and paced lockstep: one timer, armed for the next due time or deadline.
        self.wake_timer = self.create_timer(1.0, self.wake_callback, clock=self.steady)
        self.wake_timer.cancel()
        self.armed: int | None = None
        priority = rt_priority(os.environ)
        if not p.lockstep or tm.real_time_factor > 0:  # paced: never in lockstep flat out
            tighten_timer_slack()
            problem = use_fifo(priority)
            if problem:
                self.get_logger().warning(problem)
            elif priority:
                self.get_logger().info(f'every thread runs with SCHED_FIFO {priority}')
        self._publish_clock(0)
        self.get_logger().info(
            f'scenario {sc.name!r}: {len(self.ids)} robots, '
            f'{"lockstep" if p.lockstep else "real time"}, {tm.duration:g} s at '
            f'{sc.control_rate:g} Hz control; waiting for {", ".join(waits) or "nobody"}'
        )

    def _now(self) -> int:
        """Steady wall time [ns] (CLOCK_MONOTONIC, the clock of ``self.steady``)."""
        return time.monotonic_ns()

    @property
    def running(self) -> bool:
        return self.live and not self.done.done()

    def _apply_params(self, params: SimParams) -> None:
        self.params = params
        self._set_progress_timer()

    def _set_progress_timer(self) -> None:
        if self.progress_timer is not None:
            self.destroy_timer(self.progress_timer)
            self.progress_timer = None
        if self.params.progress_period > 0:
            self.progress_timer = self.create_timer(
                self.params.progress_period, self.progress_callback, clock=self.steady
            )

    # -- start-up gate ---------------------------------------------------------------------
    def recorder_ready_callback(self, msg: String) -> None:
        if not self.recorder_ready:
            self.recorder_ready = True
            self.get_logger().info(f'the recorder is ready ({msg.data})')

    def recorder_matched_callback(self, msg: String) -> None:
        try:
            report = json.loads(msg.data)
            matched = {str(t): int(n) for t, n in report.items()}
        except (ValueError, TypeError, AttributeError) as err:
            self.get_logger().warning(
                f'{gate.MATCHED_TOPIC}: ignoring a report that is not {{topic: count}} '
                f'({shorten(msg.data)}: {err})'
            )
            return
        self.recorder_matched = matched

    def _recorded_links(self) -> list[gate.RecordedLink] | None:
        if self.recorder_matched is None:
            return None
        waited = set(self.gate.wait_nodes)
        return [
            gate.RecordedLink(
                topic,
                matched,
                sum(
                    f'{info.node_namespace.rstrip("/")}/{info.node_name}' in waited
                    for info in self.get_publishers_info_by_topic(topic)
                ),
            )
            for topic, matched in self.recorder_matched.items()
        ]

    def _present(self) -> set[str]:
        return {ns.rstrip('/') + '/' + n for n, ns in self.get_node_names_and_namespaces()}

    def _publisher_links(self) -> list[gate.PublisherLink]:
        links = []
        for pub in (self.clock_pub, self.event_pub, *self.odom_pubs.values()):
            topic = pub.topic_name
            recorder = self.gate.needs_recorder and any(
                f'{info.node_namespace.rstrip("/")}/{info.node_name}' == gate.RECORDER
                for info in self.get_subscriptions_info_by_topic(topic)
            )
            matched, subscribers = pub.get_subscription_count(), self.count_subscribers(topic)
            links.append(gate.PublisherLink(topic, matched, subscribers, recorder))
        return links

    def gate_callback(self) -> None:
        commands = [
            gate.CommandLink(
                sub.topic_name,
                ifc.controller_node_name(i, self.stack_ns),
                sub.get_publisher_count(),
            )
            for i, sub in self.cmd_subs.items()
        ]
        decision = self.gate.decide(
            self._now() - self.gate_since,
            self._present(),
            self._publisher_links(),
            commands,
            self.recorder_ready,
            self._recorded_links(),
        )
        if decision.action is gate.Gate.START:
            self.gate_timer.cancel()
            boundary = self.sim.start(self._now())
            self.live = True
            self.get_logger().info('every participant is up: the run starts (t = 0)')
            self._publish(boundary)
        elif decision.action is gate.Gate.GIVE_UP:
            self._fail(EXIT_PARTICIPANT_MISSING, decision.message)

    # -- commands and steps ----------------------------------------------------------------
    def step_command_callback(self, data: bytes) -> None:
        now = self._now()
        if not self.running:
            return
        try:
            stamp, robot_id, run_id, step, v, omega, error_sent, sent = command_fields(data)
        except wire.WireError as err:
            if self.sim.malformed():
                self.get_logger().warning(f'ignoring a step_cmd message: {err} (logged once)')
            return
        if run_id != self.sim.run_id:
            stray = self.sim.stray(robot_id, run_id)
            if stray is not None:
                if stray:
                    self.get_logger().warning(stray)
                return
        self.sim.hops.command(robot_id, stamp, error_sent, sent, now)
        if not self.params.lockstep:
            self._real_time_command(robot_id, v, omega, step, now)
            return
        offer = self.sim.barrier.offer(robot_id, step, v, omega, now)
        if offer.problem:
            self._fail(EXIT_BAD_INPUT, offer.problem)
        self._advance(offer.step)
        if self.sim.barrier.pace_due is not None:  # paced: complete, but not due yet
            self._arm(self.sim.barrier.pace_due)

    def cmd_vel_callback(self, msg: Twist, robot_id: int) -> None:
        if self.running:
            self._real_time_command(robot_id, msg.linear.x, msg.angular.z, None, self._now())

    def _real_time_command(
        self, robot_id: int, v: float, omega: float, step: int | None, now: int
    ) -> None:
        out = self.sim.stepper.command(robot_id, v, omega, step, now)
        if out.report:
            self.get_logger().error(
                f'robot {robot_id}: ignoring non-finite command v={v!r}, omega={omega!r} '
                '(logged once)'
            )
        self._advance(out.step)
        if out.resumed:
            self.get_logger().info(f'robot {robot_id}: commands again, moving')
        if self.running:
            self._arm(self.sim.stepper.next_wake())

    def wake_callback(self) -> None:
        """The armed time has come: a paced lockstep step, a real-time due step or deadline."""
        self.armed = None
        if not self.running:
            return
        if self.params.lockstep:
            self._advance(self.sim.barrier.pace(self._now()))
            self._arm(self.sim.barrier.pace_due)
            return
        stepper = self.sim.stepper
        now = self._now()
        # Every step due by now, in order: a late run catches up instead of drifting.
        while self.running:
            at = stepper.next_wake()
            if at is None or at > now:
                break
            step = stepper.wake(now)
            if step is None:
                break
            self._advance(step)
            now = self._now()
        if self.running:
            self._arm(stepper.next_wake())

    def _arm(self, at: int | None) -> None:
        """Have :meth:`wake_callback` run at steady time ``at`` [ns] (None: not at all)."""
        if at == self.armed:
            return
        self.armed = at
        if at is None:
            self.wake_timer.cancel()
            return
        self.wake_timer.timer_period_ns = max(at - self._now(), _SOON_NS)
        self.wake_timer.reset()

    def _advance(self, step: Step | None) -> None:
        if step is None or not self.running:
            return
        for i in step.stopped:
            self.get_logger().warning(
                f'robot {i}: no command for {self.params.cmd_timeout:g} s, stopped (cmd_timeout)'
            )
        self._publish(self.sim.take(step))
        if self.sim.complete:
            self.finish()

    def _publish(self, b: Boundary) -> None:
        for d, pose in b.displaced:
            x, y, theta = (float(v) for v in pose)
            event = PerturbationEvent(
                robot_id=d.robot, step=b.k, dx=d.dx, dy=d.dy, dtheta=d.dtheta, x=x, y=y,
                theta=theta, source=d.source,
            )  # fmt: skip
            event.header.stamp = time_msg(b.t_ns)
            event.header.frame_id = 'world'
            self.event_pub.publish(event)
            self.get_logger().info(
                f'{d.source} perturbation of robot {d.robot} by ({d.dx:g}, {d.dy:g}, '
                f'{d.dtheta:g}) at t = {b.t_ns * 1e-9:.3f} s -> pose '
                f'({x:.3f}, {y:.3f}, {theta:.3f})'
            )
        (xs, ys, thetas), (vs, omegas) = b.poses, b.commands
        t_ns, k, log = b.t_ns, b.k, self.sim.hops
        for col, (pub, writer) in enumerate(self.odom_out):
            data = writer.encode(t_ns, xs[col], ys[col], thetas[col], vs[col], omegas[col])
            log.published(col, k, time.monotonic_ns())
            pub.publish(data)
        # After the odometry: it is what the controllers wait for.
        if b.clock:
            self._publish_clock(b.t_ns)
        if b.frames and self.tf_pub is not None and self.tf_pub.get_subscription_count():
            self.tf_pub.publish(self.frames.fill(b.poses, b.t_ns))
        for c in b.contacts:
            self.get_logger().warning(
                f'contact: robots {c.pair[0]} and {c.pair[1]} are {c.min_distance:.3f} m apart '
                f'(< contact_distance {self.params.contact_distance:g} m) at t = '
                f'{b.t_ns * 1e-9:.3f} s{"" if c.episodes == 1 else f" (episode {c.episodes})"}'
            )

    def _publish_clock(self, t_ns: int) -> None:
        self.clock_pub.publish(_CLOCK(*divmod(t_ns, 1_000_000_000)))

    # -- service ---------------------------------------------------------------------------
    def perturb_callback(
        self, request: Perturb.Request, response: Perturb.Response
    ) -> Perturb.Response:
        reply = self.sim.request(request.robot_id, request.dx, request.dy, request.dtheta)
        response.success, response.message, response.time = (
            reply.success,
            reply.message,
            reply.time,
        )
        response.x, response.y, response.theta = reply.pose
        return response

    # -- supervision and the end -----------------------------------------------------------
    def diagnostics_callback(self) -> None:
        health = SimulatorHealth(**self.sim.health(self._now()))
        status = simulator_status(health, stack_ns=self.get_namespace())
        self.diagnostics_pub.publish(
            diagnostic_array([status], self.sim.k * self.sim.timing.step_ns)
        )

    def progress_callback(self) -> None:
        if self.running:
            self.get_logger().info(self.sim.progress(self._now()))

    def watchdog_callback(self) -> None:
        if not self.running:
            return
        problem = self.sim.overdue(
            self._now(),
            step_timeout=self.params.step_timeout,
            startup_timeout=self.params.startup_timeout,
            absent=lambda: self.gate.missing(self._present()),
        )
        if problem:
            self._fail(EXIT_PARTICIPANT_MISSING, problem)

    def finish(self, code: int = EXIT_OK) -> None:
        self.sim.end(self._now())
        self.live = False
        super().finish(code)

    def _fail(self, code: int, message: str) -> None:
        self.reason = self.reason or message
        self.fail(code, message)

    def stop_requested(self, signum: int) -> None:
        self.reason = self.reason or f'interrupted by {signal.Signals(signum).name}'
        super().stop_requested(signum)

    def on_finish(self) -> None:
        summary = self.sim.summary(self._now(), self.exit_code, self.reason)
        if self.sim.complete:
            for line in summary.log_lines(self.params.contact_distance):
                self.get_logger().info(line)
        if self.sim.perturbations.waiting:
            self.get_logger().warning(
                f'the run ended before {self.sim.perturbations.waiting} requested '
                'displacement(s) took effect'
            )
        if self.params.summary:
            try:
                write_summary(self.params.summary, summary)
            except OSError as err:
                self.get_logger().error(f'cannot write the summary {self.params.summary}: {err}')


main = main_for(UnicycleSimNode, ifc.SIM_NODE)

if __name__ == '__main__':
    main()
