"""The stack's interface table: every topic and service, its type and its QoS (no rclpy).

One source of truth for the nodes (which create their publishers and subscriptions from it),
the recorder and the replayer (which record and replay exactly these topics), the tests and
the docs. Names follow ROS conventions:

* robot topics (:data:`ROBOT_TOPICS`) are **relative** names resolved in the robot's namespace
  ``robot{i}`` (a controller runs in ``/robot{i}`` and publishes ``tracking_error``, which
  resolves to ``/robot{i}/tracking_error``; the simulator, in the stack namespace, publishes
  ``robot{i}/odom``);
* stack topics (:data:`STACK_TOPICS`) are relative names resolved in the stack namespace (``/``
  by default, so ``virtual_center`` is ``/virtual_center``); ``/clock`` is absolute, as ROS
  time sources expect.

QoS is described here as data (:class:`QosSpec`, rosbag2's spelling) so that the recording
code, which must not import rclpy, states the same profiles the nodes use;
:mod:`formation_ctrl.ros.qos` turns them into rclpy profiles.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

__all__ = [
    'CONTROLLER_NODE',
    'OBSERVER_NODE',
    'RECORDER_NODE',
    'VIEWER_NODE',
    'SIM_NODE',
    'VIRTUAL_CENTER_NODE',
    'controller_node_name',
    'stack_node_name',
    'CLOCK',
    'CMD_VEL',
    'COORDINATION_ERRORS',
    'DIAGNOSTICS',
    'LYAPUNOV',
    'MAP_FRAME',
    'MARKERS',
    'TF',
    'TF_QOS',
    'TF_STATIC',
    'VIEWER_QOS',
    'VIEWER_TOPICS',
    'VIRTUAL_CENTRE_FRAME',
    'WORLD_FRAME',
    'base_link_frame',
    'desired_frame',
    'LATEST',
    'ODOM',
    'PERTURB',
    'PERTURBATIONS',
    'ROBOT_TOPICS',
    'STACK',
    'STACK_TOPICS',
    'STATUS',
    'STEP_CMD',
    'TRACKING_ERROR',
    'VIRTUAL_CENTER',
    'QosSpec',
    'Service',
    'Topic',
    'parse_robot_topic',
    'robot_namespace',
    'robot_topic',
    'stack_namespace_of',
    'stack_topic',
    'stack_topic_table',
    'topic_of',
]


#: Node names (the controllers run in their robot's namespace, the others in the stack's).
SIM_NODE = 'unicycle_sim'
VIRTUAL_CENTER_NODE = 'virtual_center'
CONTROLLER_NODE = 'controller'
RECORDER_NODE = 'recorder'
#: The viewer's nodes (stack namespace): markers for RViz/Foxglove, and the Foxglove bridge.
OBSERVER_NODE = 'observer'
VIEWER_NODE = 'viewer'


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as data (rosbag2 v9 spelling: lower case, underscores)."""

    reliability: str = 'reliable'
    durability: str = 'volatile'
    history: str = 'keep_last'
    depth: int = 10


#: Stack topics: reliable, and transient local so that a late-matching subscriber (a recorder,
#: a neighbour that discovered us a moment later) still receives the first messages. The
#: history is deep because a reliable KEEP_LAST writer drops samples a slow reader (a
#: recorder, a test probe on a busy machine) has not acknowledged once the history is full:
#: 20000 samples are 100 s of a 200 Hz topic (memory is allocated as samples arrive).
STACK = QosSpec('reliable', 'transient_local', 'keep_last', 20000)
#: The newest sample only, reliable and transient local (a late subscriber still gets it):
#: /clock (rclpy's time source, best effort and volatile, matches it), real-time inputs (a
#: backlog would feed the loop stale data) and one-shot state (a recorder's "ready").
LATEST = QosSpec('reliable', 'transient_local', 'keep_last', 1)


@dataclass(frozen=True)
class Topic:
    """One topic of the stack.

    ``name`` is relative (to the robot namespace if ``per_robot``, else to the stack namespace)
    or absolute (``/clock``); ``type_name`` as ``pkg/msg/Name``; ``qos`` what publishers
    offer; ``publisher`` the node that publishes it; ``description`` one line for the docs.
    """

    name: str
    type_name: str
    qos: QosSpec
    per_robot: bool
    publisher: str
    description: str


@dataclass(frozen=True)
class Service:
    """One service of the stack (``name`` relative to the stack namespace)."""

    name: str
    type_name: str
    server: str
    description: str


ODOM = Topic(
    'odom',
    'nav_msgs/msg/Odometry',
    STACK,
    True,
    'unicycle_sim',
    'pose [m, rad; world] and body twist of the held command, every step (stamp = t_k)',
)
TRACKING_ERROR = Topic(
    'tracking_error',
    'formation_msgs/msg/TrackingError',
    STACK,
    True,
    'controller',
    'e_i = p_i^d - p_i [m; world] and theta_i^e [rad] of step k, for the neighbours',
)
STEP_CMD = Topic(
    'step_cmd',
    'formation_msgs/msg/StepCommand',
    STACK,
    True,
    'controller',
    '(v, omega) computed for step k (the simulator uses it)',
)
CMD_VEL = Topic(
    'cmd_vel',
    'geometry_msgs/msg/Twist',
    STACK,
    True,
    'controller',
    'the same command as Twist (TwistStamped with cmd_vel_stamped), real time only, for drivers',
)
STATUS = Topic(
    'status',
    'formation_msgs/msg/ControllerStatus',
    STACK,
    True,
    'controller',
    'v, omega, desired values, mu_i, share of V, missing neighbours, saturation, safety '
    'filter, rejected and stray messages (decimated)',
)
VIRTUAL_CENTER = Topic(
    'virtual_center',
    'formation_msgs/msg/VirtualCenter',
    STACK,
    False,
    'virtual_center',
    'the virtual-centre state with derivatives of every control step, ahead of /clock',
)
PERTURBATIONS = Topic(
    'perturbations',
    'formation_msgs/msg/PerturbationEvent',
    STACK,
    False,
    'unicycle_sim',
    'every displacement applied (scheduled or by service) and the pose it took effect on',
)
CLOCK = Topic(
    '/clock',
    'rosgraph_msgs/msg/Clock',
    LATEST,
    False,
    'unicycle_sim',
    'simulation time (decimated); every other node runs with use_sim_time',
)
FORMATION_CHANGES = Topic(
    'formation_changes',
    'formation_msgs/msg/FormationChange',
    STACK,
    False,
    'virtual_center',
    'every formation change accepted at run time (step, canonical entry), latched, in order',
)
PERTURB = Service(
    'perturb',
    'formation_msgs/srv/Perturb',
    'unicycle_sim',
    'displace one robot at the next step; replies with the pose, success and a message',
)
CHANGE_FORMATION = Service(
    'change_formation',
    'formation_msgs/srv/ChangeFormation',
    'virtual_center',
    'change offsets, gains or edges from a step on; replies with the step, success, message',
)

#: Per-robot topics, in the order the docs list them.
ROBOT_TOPICS: tuple[Topic, ...] = (ODOM, TRACKING_ERROR, STEP_CMD, CMD_VEL, STATUS)
#: Topics of the stack as a whole.
STACK_TOPICS: tuple[Topic, ...] = (CLOCK, VIRTUAL_CENTER, PERTURBATIONS, FORMATION_CHANGES)

#: Coordinate frames (tf2 names: no leading slash). ``world`` is the fixed frame every pose,
#: error and marker is expressed in; ``map`` -> ``world`` is a static identity (so that tools
#: whose default fixed frame is ``map``, as RViz's, work unchanged); ``world`` ->
#: ``robot{i}/base_link`` is robot i's pose (the simulator, every step, or decimated);
#: ``world`` -> ``virtual_centre`` the virtual centre and ``virtual_centre`` ->
#: ``robot{i}/desired`` robot i's desired pose p_i^d, theta_i^d (the virtual centre, at a
#: viewer rate). Every transform is stamped with the sim time of the state it describes.
WORLD_FRAME = 'world'
MAP_FRAME = 'map'
VIRTUAL_CENTRE_FRAME = 'virtual_centre'


def base_link_frame(robot_id: int) -> str:
    """Robot ``robot_id``'s body frame: ``robot{i}/base_link`` (x forward, z up)."""
    return f'robot{int(robot_id)}/base_link'


def desired_frame(robot_id: int) -> str:
    """Robot ``robot_id``'s desired pose (x along the desired heading): ``robot{i}/desired``."""
    return f'robot{int(robot_id)}/desired'


#: tf2's own profiles: /tf as tf2_ros' TransformBroadcaster offers it (reliable, volatile, 100
#: deep), /tf_static as its StaticTransformBroadcaster (reliable, transient local, 1 deep:
#: exactly LATEST), so tf2 listeners, RViz and Foxglove match them as they match tf2_ros.
TF_QOS = QosSpec('reliable', 'volatile', 'keep_last', 100)
TF = Topic(
    '/tf',
    'tf2_msgs/msg/TFMessage',
    TF_QOS,
    False,
    'unicycle_sim, virtual_center',
    'world -> robot{i}/base_link (simulator); world -> virtual_centre -> robot{i}/desired '
    '(virtual centre, viewer rate); stamps = sim time of the state',
)
TF_STATIC = Topic(
    '/tf_static',
    'tf2_msgs/msg/TFMessage',
    LATEST,
    False,
    'virtual_center',
    'map -> world (identity), once, latched',
)
MARKERS = Topic(
    'markers',
    'visualization_msgs/msg/MarkerArray',
    LATEST,
    False,
    'observer',
    'robots, desired positions, virtual centre, graph edges coloured by |sigma_ij|, trails '
    '(viewer rate, frame world)',
)
LYAPUNOV = Topic(
    'lyapunov',
    'std_msgs/msg/Float64',
    LATEST,
    False,
    'observer',
    'V of eq. (9), the sum of the shares in status, of the newest complete step (viewer rate)',
)
COORDINATION_ERRORS = Topic(
    'coordination_errors',
    'std_msgs/msg/Float64MultiArray',
    LATEST,
    False,
    'observer',
    '|sigma_ij| [m] of each communication edge in scenario order (dim[0].label names them: '
    "'1-2,2-3'), of the step the markers show",
)
DIAGNOSTICS = Topic(
    '/diagnostics',
    'diagnostic_msgs/msg/DiagnosticArray',
    QosSpec(),
    False,
    'unicycle_sim, controller',
    'health at 1 Hz (formation_ctrl.ros.diagnostics): OK/WARN/ERROR per simulator and controller',
)
#: What viewers (the observer, the Foxglove bridge) subscribe to the stack's topics with: best
#: effort and volatile, so that a slow viewer costs the publishers no acknowledgements, no
#: repairs and no backlog (it matches every reliable, transient local publisher).
VIEWER_QOS = QosSpec('best_effort', 'volatile', 'keep_last', 10)
#: Topics for viewers and monitors (not part of the control loop; not recorded by default).
VIEWER_TOPICS: tuple[Topic, ...] = (
    TF,
    TF_STATIC,
    MARKERS,
    LYAPUNOV,
    COORDINATION_ERRORS,
    DIAGNOSTICS,
)

_ROBOT_NAME = re.compile(r'^robot(\d+)/(\w+)$')


def robot_namespace(robot_id: int) -> str:
    """The namespace of robot ``robot_id``'s nodes and topics, relative: ``robot{i}``."""
    return f'robot{int(robot_id)}'


def _join(namespace: str, name: str) -> str:
    if name.startswith('/'):
        return name
    namespace = namespace.rstrip('/')
    return f'{namespace}/{name}' if namespace else f'/{name}'


def stack_topic(topic: Topic, stack_ns: str = '/') -> str:
    """The absolute name of a stack topic in a stack namespace."""
    if topic.per_robot:
        raise ValueError(f'{topic.name} is a robot topic: use robot_topic')
    return _join(stack_ns, topic.name)


def robot_topic(topic: Topic, robot_id: int, stack_ns: str = '/') -> str:
    """The absolute name of robot ``robot_id``'s topic in a stack namespace."""
    if not topic.per_robot:
        raise ValueError(f'{topic.name} is not a robot topic: use stack_topic')
    return _join(_join(stack_ns, robot_namespace(robot_id)), topic.name)


def controller_node_name(robot_id: int, stack_ns: str = '/') -> str:
    """The fully qualified name of robot ``robot_id``'s controller: ``/robot{i}/controller``."""
    return _join(_join(stack_ns, robot_namespace(robot_id)), CONTROLLER_NODE)


def stack_node_name(node: str, stack_ns: str = '/') -> str:
    """The fully qualified name of a node of the stack namespace (``/virtual_center``)."""
    return _join(stack_ns, node)


def stack_namespace_of(robot_node_namespace: str) -> str:
    """The stack namespace of a node running in a robot namespace (``/a/robot3`` -> ``/a``).

    A controller runs in ``<stack>/robot{i}``; its neighbours' topics and the stack topics are
    found relative to ``<stack>``, so pushing the whole stack into a namespace moves them all.
    """
    ns = robot_node_namespace.rstrip('/')
    head, _, last = ns.rpartition('/')
    if not re.fullmatch(r'robot\d+', last):
        raise ValueError(f'{robot_node_namespace!r} is not a robot namespace (.../robot<i>)')
    return head or '/'


def stack_topic_table(robot_ids: Iterable[int], stack_ns: str = '/') -> dict[str, Topic]:
    """Absolute topic name -> :class:`Topic` of every topic of a stack with these robots."""
    table = {stack_topic(t, stack_ns): t for t in STACK_TOPICS}
    for i in robot_ids:
        for t in ROBOT_TOPICS:
            table[robot_topic(t, i, stack_ns)] = t
    return table


def parse_robot_topic(name: str, stack_ns: str = '/') -> tuple[int, Topic] | None:
    """``(robot id, Topic)`` of an absolute robot topic name, or None if it is not one."""
    prefix = stack_ns.rstrip('/') + '/'
    if not name.startswith(prefix):
        return None
    match = _ROBOT_NAME.match(name[len(prefix) :])
    if match is None:
        return None
    for t in ROBOT_TOPICS:
        if t.name == match.group(2):
            return int(match.group(1)), t
    return None


def topic_of(name: str, stack_ns: str = '/') -> Topic | None:
    """The :class:`Topic` an absolute name belongs to (any robot id), or None."""
    for t in STACK_TOPICS + VIEWER_TOPICS:
        if stack_topic(t, stack_ns) == name:
            return t
    parsed = parse_robot_topic(name, stack_ns)
    return None if parsed is None else parsed[1]
