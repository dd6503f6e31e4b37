"""Markers of the formation for RViz and Foxglove: pure builders and the observer's sampling.

:class:`ViewSampler` is the observer's timing policy (no messages): it is fed each robot's
odometry poses and tracking errors (and the virtual centre and the robots' shares of V) as they
arrive, and hands out a :class:`Snapshot` once per viewer tick of sim time: the newest step
at which every robot's pose and error are known, with each robot's trail of recent positions.
:func:`formation_markers` turns a snapshot into a ``visualization_msgs/MarkerArray`` in the
``world`` frame, namespaces:

* ``robots``: one ARROW per robot at its pose (x along the heading), in the robot's colour
  (matplotlib's tab10 cycle, as the figures of :mod:`formation_ctrl.analysis.plotting`);
* ``desired``: a SPHERE at each desired position p_i^d = p_i + e_i, the robot's colour,
  translucent;
* ``virtual_centre``: an ARROW at the virtual centre's pose (grey), when known;
* ``edges``: one LINE_LIST, a segment per communication edge between the two robots,
  coloured by the coordination error |sigma_ij| = |e_i - e_j| (:func:`sigma_colour`: green
  at or below ``MarkerStyle.sigma_good``, red at or above ``sigma_bad``, log scale between);
* ``edge_labels``: the value of |sigma_ij| at each edge's midpoint (TEXT_VIEW_FACING);
* ``trails``: a LINE_STRIP per robot through its recent positions;
* ``labels``: the robot's id above it; ``info``: sim time and V at the virtual centre.

:func:`coordination_errors` gives the edges' |sigma_ij| as a plottable array. All markers
are stamped with the snapshot's sim time and never expire (a newer array replaces
them: same namespace and id); :func:`clear_markers` deletes every marker (sent at start-up).
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import Point
from numpy.typing import NDArray
from std_msgs.msg import ColorRGBA, Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from . import interfaces as ifc
from .convert import time_msg

__all__ = [
    'MarkerStyle',
    'header_stamp_ns',
    'odometry_pose',
    'Snapshot',
    'ViewSampler',
    'clear_markers',
    'coordination_errors',
    'formation_markers',
    'robot_colour',
    'sigma_colour',
]

Array = NDArray[np.float64]
Colour = tuple[float, float, float]

#: matplotlib's tab10 colours (C0..C9), the robots' colours in the figures too.
TAB10: tuple[Colour, ...] = (
    (0.122, 0.467, 0.706),
    (1.000, 0.498, 0.055),
    (0.173, 0.627, 0.173),
    (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741),
    (0.549, 0.337, 0.294),
    (0.890, 0.467, 0.761),
    (0.498, 0.498, 0.498),
    (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812),
)
_CENTRE_COLOUR: Colour = (0.35, 0.35, 0.35)
_TEXT_COLOUR: Colour = (0.1, 0.1, 0.1)


@dataclass(frozen=True)
class MarkerStyle:
    """Sizes [m] and the colour scale of the coordination error [m]."""

    robot_length: float = 0.35
    robot_width: float = 0.08
    desired_diameter: float = 0.12
    centre_length: float = 0.25
    edge_width: float = 0.025
    trail_width: float = 0.015
    text_height: float = 0.12
    desired_alpha: float = 0.45
    sigma_good: float = 0.01
    sigma_bad: float = 1.0


@dataclass(frozen=True, eq=False)
class Snapshot:
    """The formation at one step, for the markers.

    ``t_ns`` the step's sim time [ns]; ``poses (3, N)`` [m, m, rad; world] and ``errors (2, N)``
    e_i = p_i^d - p_i [m; world], column j robot ``robot_ids[j]``; ``centre`` the virtual
    centre's (x, y, theta) [m, m, rad; world] at that step or None; ``edges`` the
    communication graph's pairs (i, j); ``trails`` one ``(2, M_j)`` array of recent positions
    [m; world] per robot, oldest first; ``lyapunov`` V of eq. (9) at that step or None.
    """

    t_ns: int
    robot_ids: tuple[int, ...]
    poses: Array
    errors: Array
    centre: tuple[float, float, float] | None
    edges: tuple[tuple[int, int], ...]
    trails: tuple[Array, ...]
    lyapunov: float | None = None

    @property
    def desired(self) -> Array:
        """Desired positions p_i^d = p_i + e_i, ``(2, N)`` [m; world]."""
        return np.asarray(self.poses[:2] + self.errors, dtype=np.float64)

    def sigma(self, i: int, j: int) -> float:
        """|sigma_ij| = |e_i - e_j| [m]."""
        a = self.errors[:, self.robot_ids.index(i)]
        b = self.errors[:, self.robot_ids.index(j)]
        return math.hypot(float(a[0] - b[0]), float(a[1] - b[1]))


def robot_colour(column: int) -> Colour:
    """The colour of the robot in column ``column`` (tab10, cycling)."""
    return TAB10[column % len(TAB10)]


def sigma_colour(value: float, style: MarkerStyle = MarkerStyle()) -> Colour:  # noqa: B008
    """Green (|sigma| <= sigma_good) through yellow to red (>= sigma_bad), log scale [m]."""
    if not math.isfinite(value) or value >= style.sigma_bad:
        return (1.0, 0.0, 0.0)
    if value <= style.sigma_good:
        return (0.0, 0.8, 0.0)
    low, high = math.log10(style.sigma_good), math.log10(style.sigma_bad)
    share = (math.log10(value) - low) / (high - low)
    return (min(1.0, 2.0 * share), 0.8 * min(1.0, 2.0 * (1.0 - share)), 0.0)


def _rgba(colour: Colour, alpha: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(colour[0]), g=float(colour[1]), b=float(colour[2]), a=float(alpha))


def _point(x: float, y: float, z: float = 0.0) -> Point:
    return Point(x=float(x), y=float(y), z=float(z))


def _marker(ns: str, marker_id: int, kind: int, t_ns: int) -> Marker:
    m = Marker()
    m.header.stamp = time_msg(t_ns)
    m.header.frame_id = ifc.WORLD_FRAME
    m.ns = ns
    m.id = marker_id
    m.type = kind
    m.action = Marker.ADD
    m.pose.orientation.w = 1.0
    return m


def _set_pose(m: Marker, x: float, y: float, theta: float) -> None:
    m.pose.position.x = float(x)
    m.pose.position.y = float(y)
    m.pose.orientation.z = math.sin(0.5 * theta)
    m.pose.orientation.w = math.cos(0.5 * theta)


def _arrow(
    ns: str, marker_id: int, t_ns: int, pose: Sequence[float], length: float, width: float
) -> Marker:
    m = _marker(ns, marker_id, Marker.ARROW, t_ns)
    _set_pose(m, pose[0], pose[1], pose[2])
    m.scale.x, m.scale.y, m.scale.z = float(length), float(width), float(width)
    return m


def _text(ns: str, marker_id: int, t_ns: int, x: float, y: float, text: str, h: float) -> Marker:
    m = _marker(ns, marker_id, Marker.TEXT_VIEW_FACING, t_ns)
    _set_pose(m, x, y, 0.0)
    m.pose.position.z = float(h)
    m.scale.z = float(h)
    m.color = _rgba(_TEXT_COLOUR)
    m.text = text
    return m


def formation_markers(
    snapshot: Snapshot,
    style: MarkerStyle = MarkerStyle(),  # noqa: B008 (frozen)
) -> MarkerArray:
    """The MarkerArray of ``snapshot`` (namespaces and colours: see the module docstring)."""
    s, t_ns = snapshot, snapshot.t_ns
    markers: list[Marker] = []
    desired = s.desired
    for col, i in enumerate(s.robot_ids):
        colour = robot_colour(col)
        pose = [float(v) for v in s.poses[:, col]]
        arrow = _arrow('robots', i, t_ns, pose, style.robot_length, style.robot_width)
        arrow.color = _rgba(colour)
        markers.append(arrow)
        sphere = _marker('desired', i, Marker.SPHERE, t_ns)
        _set_pose(sphere, float(desired[0, col]), float(desired[1, col]), 0.0)
        d = style.desired_diameter
        sphere.scale.x, sphere.scale.y, sphere.scale.z = d, d, d
        sphere.color = _rgba(colour, style.desired_alpha)
        markers.append(sphere)
        trail = _marker('trails', i, Marker.LINE_STRIP, t_ns)
        trail.scale.x = style.trail_width
        trail.color = _rgba(colour, 0.8)
        points = s.trails[col] if col < len(s.trails) else np.empty((2, 0))
        trail.points = [_point(x, y) for x, y in np.asarray(points).T.tolist()]
        markers.append(trail)
        label = _text('labels', i, t_ns, pose[0], pose[1], str(i), style.text_height)
        label.pose.position.z = 2.0 * style.text_height
        markers.append(label)
    if s.centre is not None:
        centre = _arrow(
            'virtual_centre', 0, t_ns, s.centre, style.centre_length, style.robot_width
        )
        centre.color = _rgba(_CENTRE_COLOUR, 0.8)
        markers.append(centre)
    edges = _marker('edges', 0, Marker.LINE_LIST, t_ns)
    edges.scale.x = style.edge_width
    edges.color = _rgba((0.0, 0.8, 0.0))
    for n, (i, j) in enumerate(s.edges):
        a, b = s.robot_ids.index(i), s.robot_ids.index(j)
        value = s.sigma(i, j)
        colour = _rgba(sigma_colour(value, style))
        pa = _point(s.poses[0, a], s.poses[1, a])
        pb = _point(s.poses[0, b], s.poses[1, b])
        edges.points.extend([pa, pb])
        edges.colors.extend([colour, colour])
        mx, my = 0.5 * (pa.x + pb.x), 0.5 * (pa.y + pb.y)
        markers.append(_text('edge_labels', n, t_ns, mx, my, f'{value:.3g} m', style.text_height))
    markers.append(edges)
    info = f't = {t_ns * 1e-9:.2f} s'
    if s.lyapunov is not None:
        info += f', V = {s.lyapunov:.3g}'
    x, y = (s.centre[0], s.centre[1]) if s.centre is not None else desired.mean(axis=1)
    text = _text('info', 0, t_ns, float(x), float(y), info, style.text_height)
    text.pose.position.z = 4.0 * style.text_height
    markers.append(text)
    return MarkerArray(markers=markers)


def coordination_errors(snapshot: Snapshot) -> Float64MultiArray:
    """|sigma_ij| [m] of the snapshot's edges, in their order; ``layout.dim[0].label`` names
    them (``'1-2,2-3'``)."""
    labels = ','.join(f'{i}-{j}' for i, j in snapshot.edges)
    msg = Float64MultiArray(data=[snapshot.sigma(i, j) for i, j in snapshot.edges])
    msg.layout.dim = [
        MultiArrayDimension(label=labels, size=len(snapshot.edges), stride=len(snapshot.edges))
    ]
    return msg


def clear_markers() -> MarkerArray:
    """One DELETEALL marker: removes every marker a viewer holds (of any namespace)."""
    m = Marker()
    m.header.frame_id = ifc.WORLD_FRAME
    m.action = Marker.DELETEALL
    return MarkerArray(markers=[m])


_STAMP = {0: struct.Struct('>iI'), 1: struct.Struct('<iI')}


def header_stamp_ns(data: bytes | memoryview) -> int:
    """The header stamp [ns] of a CDR-serialized message whose first field is a
    ``std_msgs/Header``, read without deserializing it (the ``int32 sec, uint32 nanosec``
    after the 4-byte encapsulation header, in the byte order it names; the recording layer's
    :func:`formation_ctrl.recording.types.stamp_ns` reads bags the same way)."""
    if len(data) < 12:
        raise ValueError(f'a {len(data)}-byte message is too short to hold a stamp')
    sec, nanosec = _STAMP[data[1] & 1].unpack_from(data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


_DOUBLES = {0: struct.Struct('>7d'), 1: struct.Struct('<7d')}
_LENGTH = {0: struct.Struct('>I'), 1: struct.Struct('<I')}


def odometry_pose(data: bytes | memoryview) -> tuple[int, float, float, float]:
    """``(t_ns, x [m], y [m], yaw [rad])`` of a CDR-serialized ``nav_msgs/Odometry``, read
    from the bytes (decoding the whole message, covariances and all, costs a hundred times
    more). Plain CDR after the 4-byte encapsulation header: the stamp, two strings (a length
    that counts the final NUL, then the bytes, each length aligned to 4), then the pose's
    seven doubles aligned to 8 from the start of the payload."""
    little = data[1] & 1
    t_ns = header_stamp_ns(data)
    at = 8
    for _ in range(2):  # header.frame_id, child_frame_id
        at += -at % 4
        (length,) = _LENGTH[little].unpack_from(data, 4 + at)
        at += 4 + length
    at += -at % 8
    x, y, _, _, _, qz, qw = _DOUBLES[little].unpack_from(data, 4 + at)
    return t_ns, x, y, 2.0 * math.atan2(qz, qw)


class _Series:
    """Values by step, at most ``keep`` of them (the oldest are dropped first)."""

    def __init__(self, keep: int) -> None:
        self.keep = keep
        self.values: dict[int, tuple[float, ...]] = {}

    def put(self, k: int, value: tuple[float, ...]) -> None:
        self.values[k] = value
        if len(self.values) > self.keep:
            del self.values[min(self.values)]

    def drop_before(self, k: int) -> None:
        for old in [s for s in self.values if s < k]:
            del self.values[old]


class ViewSampler:
    """When the observer publishes, and what (the timing policy; no messages, no clock).

    Viewer ticks are the control steps whose number is a multiple of ``every`` (a tick every
    ``every * period_ns`` ns of sim time). Once every robot's pose and error of a step at or
    after the next tick are in, :meth:`snapshot` returns a :class:`Snapshot` of the newest tick
    so reached: of the tick step itself when it is complete, else of the first complete step
    after it (a sample lost or late); else None. So the view follows the run at the viewer
    rate, skipping ticks it is too late for, whatever arrives in which batch. Its V is that of
    the newest step, up to the snapshot's, with every robot's share (the controllers publish
    their status every few steps). Trails hold the positions of the last ``trail_ticks``
    snapshots. Samples of steps before the last snapshot are dropped; at most ``keep`` steps
    are held per series. Stamps that are no step time are ignored.
    """

    def __init__(
        self,
        robot_ids: Sequence[int],
        edges: Iterable[tuple[int, int]],
        period_ns: int,
        every: int,
        trail_ticks: int = 100,
        keep: int = 2000,
    ) -> None:
        if every < 1 or period_ns < 1:
            raise ValueError(f'every ({every}) and period_ns ({period_ns}) must be >= 1')
        self.robot_ids = tuple(int(i) for i in robot_ids)
        known = set(self.robot_ids)
        self.edges = tuple((int(i), int(j)) for i, j in edges if i in known and j in known)
        self.period_ns = int(period_ns)
        self.every = int(every)
        self._poses = {i: _Series(keep) for i in self.robot_ids}
        self._errors = {i: _Series(keep) for i in self.robot_ids}
        self._shares = {i: _Series(keep) for i in self.robot_ids}
        self._centre = _Series(keep)
        self._trails: dict[int, deque[tuple[float, float]]] = {
            i: deque(maxlen=max(1, int(trail_ticks))) for i in self.robot_ids
        }
        self.last_step = -1
        self.next_tick = 0

    def wants(self, t_ns: int) -> bool:
        """Whether a pose or error stamped ``t_ns`` can still be shown (a step time at or after
        the next tick): the observer decodes only those messages."""
        k, rest = divmod(int(t_ns), self.period_ns)
        return rest == 0 and k >= self.next_tick

    def wants_centre(self, t_ns: int) -> bool:
        """Whether the virtual centre stamped ``t_ns`` is one a snapshot shows (a tick step
        not shown yet; the centre of a snapshot taken off a tick is left out)."""
        k, rest = divmod(int(t_ns), self.period_ns)
        return rest == 0 and k % self.every == 0 and k > self.last_step

    def _put(self, series: _Series | None, t_ns: int, value: tuple[float, ...]) -> None:
        k, rest = divmod(int(t_ns), self.period_ns)
        if series is not None and rest == 0 and k > self.last_step:
            series.put(k, value)

    def add_pose(self, robot_id: int, t_ns: int, x: float, y: float, theta: float) -> None:
        """Robot ``robot_id``'s pose [m, m, rad; world] at ``t_ns`` (its odometry)."""
        self._put(self._poses.get(robot_id), t_ns, (x, y, theta))

    def add_error(self, robot_id: int, t_ns: int, ex: float, ey: float) -> None:
        """Robot ``robot_id``'s tracking error e_i [m; world] at ``t_ns``."""
        self._put(self._errors.get(robot_id), t_ns, (ex, ey))

    def add_share(self, robot_id: int, t_ns: int, share: float) -> None:
        """Robot ``robot_id``'s share of V at ``t_ns`` (its status)."""
        series = self._shares.get(robot_id)
        k, rest = divmod(int(t_ns), self.period_ns)
        if series is not None and rest == 0:
            series.put(k, (share,))

    def add_centre(self, t_ns: int, x: float, y: float, theta: float) -> None:
        """The virtual centre's pose [m, m, rad; world] at ``t_ns`` (published ahead)."""
        self._put(self._centre, t_ns, (x, y, theta))

    def lyapunov(self, up_to: int | None = None) -> tuple[int, float] | None:
        """``(step, V)`` of the newest step (at most ``up_to``) with every robot's share."""
        common: set[int] | None = None
        for series in self._shares.values():
            common = set(series.values) if common is None else common & series.values.keys()
        steps = [k for k in common or () if up_to is None or k <= up_to]
        if not steps:
            return None
        k = max(steps)
        return k, float(sum(self._shares[i].values[k][0] for i in self.robot_ids))

    def snapshot(self) -> Snapshot | None:
        """The snapshot due now, or None (see the class docstring)."""
        common: set[int] | None = None
        for i in self.robot_ids:
            have = self._poses[i].values.keys() & self._errors[i].values.keys()
            common = have if common is None else common & have
        if not common or max(common) < self.next_tick:
            return None
        tick = max(common) // self.every * self.every
        k = min(s for s in common if s >= max(tick, self.next_tick))
        poses = np.array([self._poses[i].values[k] for i in self.robot_ids], dtype=np.float64).T
        errors = np.array([self._errors[i].values[k] for i in self.robot_ids]).T
        for col, i in enumerate(self.robot_ids):
            self._trails[i].append((float(poses[0, col]), float(poses[1, col])))
        centre = self._centre.values.get(k)
        lyapunov = self.lyapunov(k)
        snap = Snapshot(
            t_ns=k * self.period_ns,
            robot_ids=self.robot_ids,
            poses=poses,
            errors=np.asarray(errors, dtype=np.float64),
            centre=None if centre is None else (centre[0], centre[1], centre[2]),
            edges=self.edges,
            trails=tuple(
                np.array(self._trails[i], dtype=np.float64).reshape(-1, 2).T
                for i in self.robot_ids
            ),
            lyapunov=None if lyapunov is None else lyapunov[1],
        )
        self.last_step = k
        self.next_tick = (k // self.every + 1) * self.every
        for series in [self._centre, *self._poses.values(), *self._errors.values()]:
            series.drop_before(k + 1)
        if lyapunov is not None:
            for series in self._shares.values():
                series.drop_before(lyapunov[0])
        return snap
