"""The unicycle simulator node: every robot of a scenario, /clock, odometry and /perturb.

Simulation time advances in fixed steps (the control period in lockstep, 1/``rate`` in real
time); over a step every robot moves exactly along the arc of the command it holds (a
zero-order hold), and after it /clock and every /robot{i}/odom of the new step go out.

* real time (default): steps are due at the wall-clock pace (times ``real_time_factor``). The
  first step waits for every robot's first command. A due step waits at most ``deadline``
  (a fraction of a step) for commands still missing, then goes on with the previous command
  held (a deadline miss, counted and reported). Sim time stays exact under load; only the
  real-time factor drops. A robot whose last command is older than ``cmd_timeout`` is stopped.
* lockstep: step k+1 is computed only when every robot's StepCommand for step k has arrived;
  ``real_time_factor`` 0 runs as fast as possible, r > 0 paces the run at r times real time.
  If a participant disappears the run stops after ``step_timeout`` naming who is missing.

In both modes sim time starts at 0 when every node the simulator waits for is in the graph
and matched (the start-up gate, see docs/nodes.md); scheduled perturbations act on the state
of the first step at or after their time, and /perturb displaces a robot at the next step
boundary, replying once it took effect.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import String

from formation_ctrl.core.errors import ScenarioError
from formation_ctrl.core.scenario import Scenario, load_scenario
from formation_ctrl.ros.convert import fill_odometry, time_msg
from formation_ctrl.ros.qos import CLOCK_QOS, LATCHED_QOS, LATEST_QOS, STACK_QOS
from formation_msgs.msg import PerturbationEvent, StepCommand
from formation_msgs.srv import Perturb
from unicycle_sim.collisions import ProximityMonitor
from unicycle_sim.errors import PerturbationError
from unicycle_sim.fleet import Fleet, check_perturbation

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_PARTICIPANT_MISSING = 3


def _descriptor(text: str, kind: int) -> ParameterDescriptor:
    return ParameterDescriptor(description=text, type=kind)


class UnicycleSimNode(Node):
    """Simulates every robot of a scenario (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__('unicycle_sim')
        p = ParameterType
        self.declare_parameter(
            'scenario', '', _descriptor('scenario YAML file', p.PARAMETER_STRING)
        )
        self.declare_parameter(
            'lockstep', False, _descriptor('lockstep stepping', p.PARAMETER_BOOL)
        )
        self.declare_parameter(
            'rate',
            0.0,
            _descriptor('real-time tick rate [Hz]; 0 = control rate', p.PARAMETER_DOUBLE),
        )
        self.declare_parameter(
            'real_time_factor',
            1.0,
            _descriptor(
                'pace [sim s per wall s]; lockstep: 0 = as fast as possible', p.PARAMETER_DOUBLE
            ),
        )
        self.declare_parameter(
            'duration',
            0.0,
            _descriptor('run length [s]; 0 = the scenario duration', p.PARAMETER_DOUBLE),
        )
        self.declare_parameter(
            'cmd_timeout',
            0.5,
            _descriptor('real time: stop a robot after [s] without command', p.PARAMETER_DOUBLE),
        )
        self.declare_parameter(
            'deadline',
            0.5,
            _descriptor(
                'real time: a due step waits at most this fraction of a step for late commands',
                p.PARAMETER_DOUBLE,
            ),
        )
        self.declare_parameter(
            'twist_commands',
            False,
            _descriptor(
                'real time: take commands as Twist on /robot{i}/cmd_vel (any driver, e.g. a '
                "teleop) instead of the controllers' step-tagged StepCommand",
                p.PARAMETER_BOOL,
            ),
        )
        self.declare_parameter(
            'contact_distance',
            0.1,
            _descriptor(
                'report robots closer than this [m] (centre to centre); 0 = never',
                p.PARAMETER_DOUBLE,
            ),
        )
        self.declare_parameter(
            'wait_for_stack',
            True,
            _descriptor(
                'start only when every controller and /virtual_center is up', p.PARAMETER_BOOL
            ),
        )
        self.declare_parameter(
            'wait_for_nodes',
            [''],
            _descriptor(
                'further node names to wait for before starting, e.g. /recorder',
                p.PARAMETER_STRING_ARRAY,
            ),
        )
        self.declare_parameter(
            'startup_timeout',
            120.0,
            _descriptor('give up waiting for the stack after [s]', p.PARAMETER_DOUBLE),
        )
        self.declare_parameter(
            'step_timeout',
            10.0,
            _descriptor('lockstep: give up on a step after [s] (wall)', p.PARAMETER_DOUBLE),
        )
        self.declare_parameter(
            'clock_period',
            0.05,
            _descriptor(
                'lockstep: publish /clock every [s] of sim time (0 = every step)',
                p.PARAMETER_DOUBLE,
            ),
        )
        self.declare_parameter(
            'progress_period',
            2.0,
            _descriptor('log progress every [s] (wall); 0 = never', p.PARAMETER_DOUBLE),
        )
        self.exit_code = EXIT_OK
        self.scenario = self._load()
        self._configure()

    # -- set-up ----------------------------------------------------------------------------
    def _load(self) -> Scenario:
        path = self.get_parameter('scenario').value
        if not path:
            raise ScenarioError('parameter scenario: no scenario file given (-p scenario:=FILE)')
        return load_scenario(path)

    def _param(self, name: str) -> object:
        return self.get_parameter(name).value

    def _configure(self) -> None:
        sc = self.scenario
        self.lockstep = bool(self._param('lockstep'))
        rate = float(self._param('rate')) or sc.control_rate
        rtf = float(self._param('real_time_factor'))
        duration = float(self._param('duration')) or sc.duration
        for name, value, ok in (
            ('rate', rate, rate > 0.0 and math.isfinite(rate)),
            (
                'real_time_factor',
                rtf,
                rtf >= 0.0 and math.isfinite(rtf) and (self.lockstep or rtf > 0),
            ),
            ('duration', duration, duration > 0.0 and math.isfinite(duration)),
        ):
            if not ok:
                raise ScenarioError(f'parameter {name}: invalid value {value!r}')
        self.rate = rate
        self.rtf = rtf
        self.duration = duration
        self.period_ns = sc.period_ns
        # Length of one simulator step [ns]: the control period in lockstep, 1/rate in real time.
        self.step_ns = self.period_ns if self.lockstep else round(1e9 / rate)
        self.final_step = math.ceil(round(duration * 1e9) / self.step_ns)
        self.cmd_timeout = float(self._param('cmd_timeout'))
        clock_period = float(self._param('clock_period'))
        if not (clock_period >= 0.0 and math.isfinite(clock_period)):
            raise ScenarioError(f'parameter clock_period: invalid value {clock_period!r}')
        self.clock_every = max(1, round(clock_period * 1e9 / self.step_ns))
        self.ids = sc.robot_ids
        self.fleet = Fleet(self.ids, [[r.initial_pose[k] for r in sc.robots] for k in range(3)])
        self.scheduled_steps = sc.perturbation_steps(self.step_ns)
        contact = float(self._param('contact_distance'))
        if not (contact >= 0.0 and math.isfinite(contact)):
            raise ScenarioError(f'parameter contact_distance: invalid value {contact!r}')
        self.proximity = ProximityMonitor(self.ids, contact)
        self.queued: list[tuple[int, float, float, float]] = []
        self.wait_nodes = [n for n in self._param('wait_for_nodes') if n]
        if self._param('wait_for_stack'):
            self.wait_nodes += [f'/robot{i}/controller' for i in self.ids] + ['/virtual_center']
        self.wait_nodes = list(dict.fromkeys(self.wait_nodes))
        # A recorder says when all its subscriptions exist; until then the run must not start.
        self.recorder_ready = '/recorder' not in self.wait_nodes
        if not self.recorder_ready:
            self.create_subscription(
                String, '/recorder/ready', self.recorder_ready_callback, LATCHED_QOS
            )
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.started = False
        self.finished = False
        self.k = 0
        self.t_ns = 0
        self.steps_done = 0

        self.clock_pub = self.create_publisher(ClockMsg, '/clock', CLOCK_QOS)
        self.event_pub = self.create_publisher(PerturbationEvent, '/perturbations', STACK_QOS)
        self.odom_pubs = {
            i: self.create_publisher(Odometry, f'/robot{i}/odom', STACK_QOS) for i in self.ids
        }
        self.odom_msgs = {}
        for i in self.ids:
            msg = Odometry()
            msg.header.frame_id = 'world'
            msg.child_frame_id = f'robot{i}/base_link'
            self.odom_msgs[i] = msg
        self.pending: dict[int, tuple[float, float]] = {}
        self.cmd_subs = []
        self.twist_commands = bool(self._param('twist_commands')) and not self.lockstep
        for i in self.ids:
            if self.twist_commands:
                sub = self.create_subscription(
                    Twist,
                    f'/robot{i}/cmd_vel',
                    lambda msg, i=i: self.cmd_vel_callback(msg, i),
                    LATEST_QOS,
                )
            else:
                sub = self.create_subscription(
                    StepCommand, f'/robot{i}/step_cmd', self.step_command_callback, STACK_QOS
                )
            self.cmd_subs.append(sub)
        self.held = np.zeros((2, len(self.ids)))
        self.fresh: set[int] = set()
        self.held_step: dict[int, int] = {}
        self.last_cmd_wall: dict[int, int] = {}
        self.stopped_robots: set[int] = set()
        self.misses = 0
        self.deadline_wall: int | None = None
        deadline = float(self._param('deadline'))
        if not (0.0 <= deadline < 1.0):
            raise ScenarioError(f'parameter deadline: must be in [0, 1), got {deadline!r}')
        self.deadline_ns = int(deadline * self.step_ns / max(self.rtf, 1e-9))
        self.tick_walls: list[int] = []
        self.bad_command_logged: set[int] = set()
        self.create_service(Perturb, '/perturb', self.perturb_callback)
        self.gate_since = self.steady.now().nanoseconds
        self.gate_timer = self.create_timer(0.02, self.gate_callback, clock=self.steady)
        progress = float(self._param('progress_period'))
        if progress > 0:
            self.create_timer(progress, self.progress_callback, clock=self.steady)
        self.create_timer(0.25, self.watchdog_callback, clock=self.steady)
        self.pace_due: int | None = None
        if self.lockstep and self.rtf > 0:
            self.create_timer(5e-4, self.pace_callback, clock=self.steady)
        self.tick_timer = None
        self._publish_clock(0)
        self.get_logger().info(
            f'scenario {sc.name!r}: {len(self.ids)} robots, '
            f'{"lockstep" if self.lockstep else "real time"}, {duration:g} s at '
            f'{sc.control_rate:g} Hz control; waiting for {", ".join(self.wait_nodes) or "nobody"}'
        )

    # -- start-up gate ---------------------------------------------------------------------
    def _missing_nodes(self) -> list[str]:
        present = {
            (ns.rstrip('/') + '/' + name) for name, ns in self.get_node_names_and_namespaces()
        }
        return [n for n in self.wait_nodes if n not in present]

    def recorder_ready_callback(self, msg: String) -> None:
        if not self.recorder_ready:
            self.recorder_ready = True
            self.get_logger().info(f'the recorder is ready ({msg.data})')

    def _unmatched(self) -> list[str]:
        unmatched = [] if self.recorder_ready else ['/recorder/ready']
        for pub in (self.clock_pub, self.event_pub, *self.odom_pubs.values()):
            if pub.get_subscription_count() < self.count_subscribers(pub.topic_name):
                unmatched.append(pub.topic_name)
            elif '/recorder' in self.wait_nodes and not any(
                info.node_name == 'recorder' and info.node_namespace == '/'
                for info in self.get_subscriptions_info_by_topic(pub.topic_name)
            ):
                unmatched.append(f'{pub.topic_name} (recorder)')
        for i, sub in zip(self.ids, self.cmd_subs, strict=True):
            if f'/robot{i}/controller' in self.wait_nodes and sub.get_publisher_count() < 1:
                unmatched.append(sub.topic_name)
        return unmatched

    def gate_callback(self) -> None:
        missing = self._missing_nodes()
        unmatched = [] if missing else self._unmatched()
        if not missing and not unmatched:
            self.gate_timer.cancel()
            self._start()
            return
        waited = (self.steady.now().nanoseconds - self.gate_since) * 1e-9
        if waited > float(self._param('startup_timeout')):
            self._fail(
                EXIT_PARTICIPANT_MISSING,
                f'start-up: gave up after {waited:.0f} s; not in the graph: '
                f'{", ".join(missing) or "-"}; not matched yet: {", ".join(unmatched) or "-"}',
            )

    def _start(self) -> None:
        self.started = True
        self.wall_start = self.steady.now().nanoseconds
        self.last_progress_wall = self.wall_start
        self.last_step_wall = self.wall_start
        self.get_logger().info('every participant is up: the run starts (t = 0)')
        self._publish_step()

    def _start_ticking(self) -> None:
        """Real time: every robot has its first command; the wall clock takes over."""
        self.tick_timer = self.create_timer(
            self.step_ns * 1e-9 / self.rtf, self.tick_callback, clock=self.steady
        )
        if self.deadline_ns > 0:
            self.create_timer(
                max(self.deadline_ns * 1e-9 / 4, 2e-4),
                self.deadline_callback,
                clock=self.steady,
            )

    # -- publishing ------------------------------------------------------------------------
    def _publish_clock(self, t_ns: int) -> None:
        msg = ClockMsg()
        msg.clock = time_msg(t_ns)
        self.clock_pub.publish(msg)

    def _publish_state(self, t_ns: int, clock: bool = True) -> None:
        self.t_ns = t_ns
        if clock:
            self._publish_clock(t_ns)
        poses = self.fleet.poses
        commands = self.fleet.commands if self.lockstep else self.held
        for col, i in enumerate(self.ids):
            msg = fill_odometry(
                self.odom_msgs[i], t_ns, poses[:, col], commands[0, col], commands[1, col]
            )
            self.odom_pubs[i].publish(msg)

    def _apply(self, robot_id: int, dx: float, dy: float, dtheta: float, source: str) -> tuple:
        pose = self.fleet.displace(robot_id, dx, dy, dtheta)
        event = PerturbationEvent(
            robot_id=robot_id,
            step=self.k,
            dx=dx,
            dy=dy,
            dtheta=dtheta,
            x=float(pose[0]),
            y=float(pose[1]),
            theta=float(pose[2]),
            source=source,
        )
        event.header.stamp = time_msg(self.t_ns)
        event.header.frame_id = 'world'
        self.event_pub.publish(event)
        self.get_logger().info(
            f'{source} perturbation of robot {robot_id} by ({dx:g}, {dy:g}, {dtheta:g}) '
            f'at t = {self.t_ns * 1e-9:.3f} s -> pose '
            f'({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f})'
        )
        return pose

    # -- lockstep --------------------------------------------------------------------------
    def _publish_step(self) -> None:
        """Apply what acts on step k (scheduled, then requested perturbations) and publish it."""
        self.t_ns = self.k * self.step_ns
        for q in self.scheduled_steps.get(self.k, ()):
            self._apply(q.robot, q.dx, q.dy, q.dtheta, 'scheduled')
        self._apply_queued()
        for c in self.proximity.update(self.t_ns * 1e-9, self.fleet.poses):
            self.get_logger().warn(
                f'contact: robots {c.pair[0]} and {c.pair[1]} are {c.min_distance:.3f} m apart '
                f'(< contact_distance {self.proximity.limit:g} m) at t = {self.t_ns * 1e-9:.3f} s'
                f'{"" if c.episodes == 1 else f" (episode {c.episodes})"}'
            )
        self._publish_state(self.t_ns, clock=self.k % self.clock_every == 0)
        self.last_step_wall = self.steady.now().nanoseconds

    def _apply_queued(self) -> None:
        queued, self.queued = self.queued, []
        for robot_id, dx, dy, dtheta in queued:
            self._apply(robot_id, dx, dy, dtheta, 'service')

    def step_command_callback(self, msg: StepCommand) -> None:
        if not self.lockstep:
            self._real_time_command(msg.robot_id, msg.v, msg.omega, msg.step)
            return
        if not self.started or self.finished or msg.step != self.k:
            return
        if msg.robot_id not in self.fleet.robot_ids:
            return
        if not (math.isfinite(msg.v) and math.isfinite(msg.omega)):
            self._fail(
                EXIT_BAD_INPUT,
                f'robot {msg.robot_id} sent a non-finite command v={msg.v!r}, '
                f'omega={msg.omega!r} for step {msg.step}',
            )
            return
        self.pending[msg.robot_id] = (msg.v, msg.omega)
        if len(self.pending) == len(self.ids):
            self._advance_when_due()

    def _advance_when_due(self) -> None:
        if self.rtf > 0.0:
            due = int(self.wall_start + ((self.k + 1) * self.period_ns) / self.rtf)
            if due > self.steady.now().nanoseconds:
                self.pace_due = due
                return
        self._advance()

    def pace_callback(self) -> None:
        """Paced lockstep: take the step whose commands are in once its wall time is due."""
        if self.pace_due is not None and self.steady.now().nanoseconds >= self.pace_due:
            self.pace_due = None
            self._advance()

    def _advance(self) -> None:
        commands = [[self.pending[i][k] for i in self.ids] for k in range(2)]
        self.pending = {}
        self.fleet.step(commands, self.period_ns * 1e-9)
        self.k += 1
        self.steps_done += 1
        self._publish_step()
        if self.k >= self.final_step:
            self._finish()

    # -- real time -------------------------------------------------------------------------
    def cmd_vel_callback(self, msg: Twist, robot_id: int) -> None:
        self._real_time_command(robot_id, msg.linear.x, msg.angular.z, None)

    def _real_time_command(self, robot_id: int, v: float, omega: float, step: int | None) -> None:
        """Hold a command; it is fresh for the due step if it was computed for it.

        ``step`` is the control step the command was computed for (None for a Twist, which is
        taken as fresh on arrival). A late command (for an earlier step) is still held, as the
        newest known, but the due step keeps waiting (up to its deadline) for its own.
        """
        if not self.started or self.finished or robot_id not in self.fleet.robot_ids:
            return
        if not (math.isfinite(v) and math.isfinite(omega)):
            if robot_id not in self.bad_command_logged:
                self.bad_command_logged.add(robot_id)
                self.get_logger().error(
                    f'robot {robot_id}: ignoring non-finite command v={v!r}, omega={omega!r} '
                    '(logged once)'
                )
            return
        col = self.fleet.column(robot_id)
        newest = self.held_step.get(robot_id, -1)
        if step is not None and step < newest:
            return  # an older command overtaken by a newer one
        self.held[0, col] = v
        self.held[1, col] = omega
        if step is not None:
            self.held_step[robot_id] = step
        due = (self.k * self.step_ns) // self.period_ns
        if step is None or step >= due:
            self.fresh.add(robot_id)
        now = self.steady.now().nanoseconds
        self.last_cmd_wall[robot_id] = now
        all_in = all(i in self.fresh or i in self.stopped_robots for i in self.ids)
        if self.tick_timer is None and all_in:
            self._start_ticking()
        elif self.deadline_wall is not None and all_in:
            self._real_time_step(now)
        if robot_id in self.stopped_robots:
            self.stopped_robots.discard(robot_id)
            self.get_logger().info(f'robot {robot_id}: commands again, moving')

    def tick_callback(self) -> None:
        """A step is due: take it now if every robot's command is in, else within the deadline."""
        now = self.steady.now().nanoseconds
        self.tick_walls.append(now)
        waiting = [i for i in self.ids if i not in self.fresh and i not in self.stopped_robots]
        if waiting and self.deadline_ns > 0 and self.last_cmd_wall:
            self.deadline_wall = now + self.deadline_ns
            return
        self._real_time_step(now)

    def _real_time_step(self, now: int) -> None:
        """One fixed step of sim time under the commands held now (zero-order hold)."""
        self.deadline_wall = None
        timeout_ns = self.cmd_timeout * 1e9
        for col, i in enumerate(self.ids):
            last = self.last_cmd_wall.get(i)
            if last is None or i in self.stopped_robots:
                continue
            if now - last > timeout_ns:
                self.held[:, col] = 0.0
                self.stopped_robots.add(i)
                self.get_logger().warn(
                    f'robot {i}: no command for {self.cmd_timeout:g} s, stopped (cmd_timeout)'
                )
            elif i not in self.fresh:
                self.misses += 1
        self.fresh = set()
        self.fleet.step(self.held, self.step_ns * 1e-9)
        self.k += 1
        self.steps_done += 1
        self._publish_step()
        if self.k >= self.final_step:
            self._finish()

    def deadline_callback(self) -> None:
        if self.deadline_wall is not None and self.steady.now().nanoseconds >= self.deadline_wall:
            self._real_time_step(self.steady.now().nanoseconds)

    # -- service ---------------------------------------------------------------------------
    def perturb_callback(self, request: Perturb.Request, response: Perturb.Response):
        try:
            robot_id, dx, dy, dtheta = check_perturbation(
                self.ids, request.robot_id, request.dx, request.dy, request.dtheta
            )
        except PerturbationError as err:
            response.success = False
            response.message = f'rejected: {err}; nothing changed'
            return response
        if self.finished:
            response.success = False
            response.message = 'rejected: the run has ended; nothing changed'
            return response
        # The displacement acts on the state of the next step, before any controller sees it,
        # so the run stays a well-defined sampled-data run (and lockstep stays deterministic).
        self.queued.append((robot_id, dx, dy, dtheta))
        step = self.k + 1 if self.started else 0
        t = step * self.step_ns * 1e-9
        pose = self.fleet.pose(robot_id) + (dx, dy, dtheta)
        response.x, response.y, response.theta = (float(v) for v in pose)
        response.time = t
        response.success = True
        response.message = (
            f'robot {robot_id} displaced by ({dx:g}, {dy:g}, {dtheta:g}); it acts on the state '
            f'of step {step} (t = {t:.3f} s); the pose above is the current pose plus the '
            'displacement, /perturbations reports the pose it took effect on'
        )
        return response

    # -- supervision -----------------------------------------------------------------------
    def progress_callback(self) -> None:
        if not self.started or self.finished:
            return
        now = self.steady.now().nanoseconds
        wall = (now - self.wall_start) * 1e-9
        t = self.t_ns * 1e-9
        rate = self.steps_done / max(wall, 1e-9)
        self.get_logger().info(
            f'progress: t = {t:.2f} / {self.duration:g} s ({100 * t / self.duration:.0f} %), '
            f'{rate:.0f} steps/s, real-time factor {t / max(wall, 1e-9):.2f}'
        )

    def watchdog_callback(self) -> None:
        if not self.started or self.finished:
            return
        if not self.lockstep:
            waited = (self.steady.now().nanoseconds - self.wall_start) * 1e-9
            if self.tick_timer is None and waited > float(self._param('startup_timeout')):
                silent = [str(i) for i in self.ids if i not in self.fresh]
                self._fail(
                    EXIT_PARTICIPANT_MISSING,
                    f'no first command from robot(s) {", ".join(silent)} after {waited:.0f} s',
                )
            return
        waited = (self.steady.now().nanoseconds - self.last_step_wall) * 1e-9
        if waited <= float(self._param('step_timeout')) or self.pace_due is not None:
            return
        robots = [i for i in self.ids if i not in self.pending]
        absent = [n for n in self._missing_nodes()]
        self._fail(
            EXIT_PARTICIPANT_MISSING,
            f'step {self.k} (t = {self.k * self.period_ns * 1e-9:.3f} s): no command from '
            f'robot(s) {", ".join(map(str, robots))} for {waited:.1f} s; '
            f'not in the graph: {", ".join(absent) or "nobody (alive but silent)"}',
        )

    def _fail(self, code: int, message: str) -> None:
        self.get_logger().error(message)
        self.exit_code = code
        self._stop()

    def _finish(self) -> None:
        wall = (self.steady.now().nanoseconds - self.wall_start) * 1e-9
        t = self.t_ns * 1e-9
        rate = self.steps_done / max(wall, 1e-9)
        self.get_logger().info(
            f'run complete: t = {t:.3f} s, {self.steps_done} steps in {wall:.2f} s wall '
            f'({rate:.0f} steps/s, real-time factor {t / max(wall, 1e-9):.2f})'
        )
        closest = self.proximity.closest()
        if closest is not None:
            touching = [c for c in self.proximity.contacts.values() if c.steps_in_contact]
            self.get_logger().info(
                f'proximity: closest approach {closest.min_distance:.3f} m (robots '
                f'{closest.pair[0]} and {closest.pair[1]} at t = {closest.min_time:.3f} s); '
                + (
                    ', '.join(
                        f'{c.pair[0]}-{c.pair[1]}: {c.steps_in_contact} steps in contact'
                        for c in touching
                    )
                    if touching
                    else f'no pair closer than {self.proximity.limit:g} m'
                )
            )
        if not self.lockstep and len(self.tick_walls) > 1:
            gaps = np.diff(np.array(self.tick_walls)) * 1e-6
            self.get_logger().info(
                f'real-time steps: period mean {gaps.mean():.3f} ms, p99 '
                f'{np.percentile(gaps, 99):.3f} ms, max {gaps.max():.3f} ms; deadline misses '
                f'{self.misses} of {self.steps_done * len(self.ids)} robot steps (a command that '
                'had not arrived by the next step was held one step longer)'
            )
        self._stop()

    def _stop(self) -> None:
        self.finished = True
        if self.queued:
            self.get_logger().warn(
                f'the run ended before {len(self.queued)} requested displacement(s) took effect'
            )
        # Let every subscriber acknowledge the last states before the publishers go away.
        for pub in (self.event_pub, *self.odom_pubs.values()):
            pub.wait_for_all_acked(Duration(seconds=2.0))
        self.context.try_shutdown()


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    try:
        node = UnicycleSimNode()
    except (ScenarioError, ParameterException) as err:
        print(f'unicycle_sim: {err}', file=sys.stderr)
        rclpy.try_shutdown()
        sys.exit(EXIT_BAD_INPUT)
    # An executor of our own, shut down before destroy_node: a spin interrupted by a signal
    # can leave the node's handles held by the executor's suspended wait, and destroy_node
    # would then spin forever waiting for them.
    executor = SingleThreadedExecutor()
    try:
        rclpy.spin(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        code = node.exit_code
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


if __name__ == '__main__':
    main()
