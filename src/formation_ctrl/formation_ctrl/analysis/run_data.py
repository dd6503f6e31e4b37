"""The arrays plots and metrics work on, from a recorded bag or from a reference-simulator run.

:class:`RunData` holds one run at K sample times; arrays over robots follow ``robot_ids``:
``t (K,)`` [s]; ``poses (K, 3, N)`` [m, m, rad; world]; ``errors (K, 2, N)`` e_i = p_i^d - p_i
[m; world]; ``heading_errors (K, N)`` theta_i^e [rad]; ``inputs (K, 2, N)`` (v [m/s], omega
[rad/s]); ``V (K,)`` eq. (9); ``desired (K, 2, N)`` p_i^d [m; world].

From a bag (:func:`from_bag`) the sample times are the stamps (control steps) at which every
robot published a tracking error: poses come from /robot{i}/odom at the same stamp (heading
unwrapped), errors from /robot{i}/tracking_error, inputs and V (the sum of the robots'
``lyapunov_share``) from /robot{i}/status (inputs from /robot{i}/step_cmd if status is
missing; V from eq. (9) of the recorded errors if a share is missing), perturbations from
/perturbations (else from the scenario). Desired positions come from the scenario
(Scenario.sample_desired), or are p_i + e_i without one. ``saturated (K, N)`` (1.0 where a
limit changed the law's command, 0.0 where not, NaN where unknown) and ``missing (K, N)`` (the
number of neighbours whose error was missing or stale) come from /robot{i}/status (NaN at the
steps without a status message) or from a reference run (no missing neighbours there).
"""

from __future__ import annotations

import itertools
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from formation_ctrl.core.errors import FormationError
from formation_ctrl.core.laws import ControlLaw, law_lyapunov
from formation_ctrl.core.paths import repository_root
from formation_ctrl.core.progress import Progress as ProgressLine
from formation_ctrl.core.reference import RunResult
from formation_ctrl.core.scenario import Scenario, load_scenario, parse_scenario
from formation_ctrl.core.timebase import step_time
from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.reader import BagInfo, MessageDecoder, open_bag, read_messages

__all__ = [
    'PerturbationMark',
    'RunData',
    'from_bag',
    'from_run_result',
    'load_run',
    'scenario_of_bag',
]

Array = NDArray[np.float64]
Progress = Callable[[str], None]


@dataclass(frozen=True)
class PerturbationMark:
    """A perturbation as it acted: at ``time`` [s] robot ``robot`` moved by (dx, dy) [m; world]
    and dtheta [rad]."""

    time: float
    robot: int
    dx: float
    dy: float
    dtheta: float


@dataclass(frozen=True, eq=False)
class RunData:
    """One run (see the module docstring for shapes and units).

    ``edges``: robot pairs with a non-zero coupling gain; ``components``: connected components
    of that graph; ``coordination``: True when every C_i^e = 0 (law (13)-(14)).
    """

    name: str
    source: str
    t: Array
    poses: Array
    errors: Array
    heading_errors: Array
    inputs: Array
    V: Array  # noqa: N815 (the paper's name)
    robot_ids: tuple[int, ...]
    perturbations: tuple[PerturbationMark, ...]
    edges: tuple[tuple[int, int], ...]
    components: tuple[tuple[int, ...], ...]
    coordination: bool
    desired: Array
    saturated: Array | None = None
    missing: Array | None = None
    control_law: str = 'paper'

    def column(self, robot_id: int) -> int:
        """Column of robot ``robot_id`` in the arrays."""
        try:
            return self.robot_ids.index(robot_id)
        except ValueError:
            raise FormationError(f'{self.source}: no robot {robot_id} in this run') from None

    @property
    def all_pairs(self) -> tuple[tuple[int, int], ...]:
        return tuple(itertools.combinations(self.robot_ids, 2))

    @property
    def plotted_pairs(self) -> tuple[tuple[int, int], ...]:
        """The communication edges, or every pair when the graph has no edge."""
        return self.edges or self.all_pairs


def _graph(scenario: Scenario | None, robot_ids: Sequence[int]) -> dict[str, Any]:
    if scenario is None:
        return {
            'edges': (),
            'components': tuple((i,) for i in robot_ids),
            'coordination': False,
        }
    return {
        'edges': tuple((e.i, e.j) for e in scenario.edges if e.c_x != 0.0 or e.c_y != 0.0),
        'components': tuple(scenario.components()),
        'coordination': scenario.is_coordination,
    }


def _scheduled(scenario: Scenario | None) -> tuple[PerturbationMark, ...]:
    """The scenario's perturbations at the step time they act (first t_k >= time)."""
    if scenario is None:
        return ()
    marks = []
    for k, items in sorted(scenario.perturbation_steps().items()):
        for p in items:
            marks.append(
                PerturbationMark(step_time(k, scenario.period_ns), p.robot, p.dx, p.dy, p.dtheta)
            )
    return tuple(marks)


def _within(marks: Sequence[PerturbationMark], t: Array) -> tuple[PerturbationMark, ...]:
    """The perturbations that happened during the samples ``t`` (a shortened run has fewer)."""
    return tuple(m for m in marks if t.size and t[0] <= m.time <= t[-1])


def desired_positions(scenario: Scenario, t: Array, robot_ids: Sequence[int]) -> Array:
    """p_i^d(t) of every robot, shape (K, 2, N) [m; world] (Scenario.sample_desired)."""
    out = np.empty((t.size, 2, len(robot_ids)))
    for col, i in enumerate(robot_ids):
        out[:, :, col] = scenario.sample_desired(i, t).position.T
    return out


def from_run_result(result: RunResult, scenario: Scenario | None, source: str = '') -> RunData:
    """RunData of a reference-simulator run (scenario: graph, perturbations, desired paths)."""
    ids = tuple(int(i) for i in result.robot_ids)
    if scenario is not None and tuple(scenario.robot_ids) != ids:
        raise BagError(
            f'{source}: the run has robots {ids} but scenario {scenario.source} has '
            f'{tuple(scenario.robot_ids)}'
        )
    t = np.asarray(result.t, dtype=np.float64)
    poses = np.asarray(result.poses, dtype=np.float64)
    errors = np.asarray(result.errors, dtype=np.float64)
    desired = (
        desired_positions(scenario, t, ids) if scenario is not None else poses[:, :2, :] + errors
    )
    return RunData(
        name=result.scenario_name or (scenario.name if scenario else Path(source).stem),
        source=source,
        t=t,
        poses=poses,
        errors=errors,
        heading_errors=np.asarray(result.heading_errors, dtype=np.float64),
        inputs=np.asarray(result.inputs, dtype=np.float64),
        V=np.asarray(result.V, dtype=np.float64),
        robot_ids=ids,
        perturbations=_within(_scheduled(scenario), t),
        desired=desired,
        saturated=None if result.saturated is None else result.saturated.astype(np.float64),
        missing=np.zeros((t.size, len(ids))),
        control_law=scenario.control_law if scenario is not None else 'paper',
        **_graph(scenario, ids),
    )


def scenario_of_bag(info: BagInfo) -> Scenario | None:
    """The scenario stored in a bag (its scenario.yaml copy, else custom_data), or None."""
    copy = info.mcap_path.parent / 'scenario.yaml'
    if copy.is_file():
        return load_scenario(copy, check_period=False)
    text = info.custom_data.get('scenario_yaml')
    if not text:
        return None
    return parse_scenario(
        yaml.safe_load(text), f'{info.path} (custom_data)', text=text, check_period=False
    )


def stderr_progress(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def from_bag(
    path: Path | str, scenario: Scenario | None = None, progress: Progress | None = None
) -> RunData:
    """RunData of a recorded run (see the module docstring); ``scenario`` defaults to the one
    stored in the bag. Raises :class:`BagError` if the bag has no tracking errors."""
    info = open_bag(path)
    if scenario is None:
        scenario = scenario_of_bag(info)
    ids = _robot_ids(info, scenario)
    decoder = MessageDecoder(info)
    wanted = ['/perturbations'] + [
        f'/robot{i}/{name}'
        for i in ids
        for name in ('odom', 'tracking_error', 'status', 'step_cmd')
    ]
    wanted = [w for w in wanted if w in info.topics]
    per: dict[str, dict[int, Any]] = {w: {} for w in wanted}
    events = []
    total = sum(info.topics[w].count for w in wanted)
    job = (
        None
        if progress is None
        else ProgressLine(f'read {info.path}', total, 'messages', sink=progress)
    )
    for n, msg in enumerate(read_messages(info, wanted)):
        if job is not None:
            job.update(n)
        decoded = decoder.decode(msg.data, msg.type_name)
        stamp = decoded.header.stamp.sec * 1_000_000_000 + decoded.header.stamp.nanosec
        if msg.topic == '/perturbations':
            events.append(
                PerturbationMark(
                    stamp * 1e-9, decoded.robot_id, decoded.dx, decoded.dy, decoded.dtheta
                )
            )
        else:
            per[msg.topic][stamp] = decoded
    if job is not None:
        job.finish()
    errors_by_robot = [per.get(f'/robot{i}/tracking_error', {}) for i in ids]
    stamps = sorted(set.intersection(*(set(e) for e in errors_by_robot)))
    if not stamps:
        raise BagError(f'bag {info.path} has no step with a tracking error of every robot {ids}')
    odom = [per.get(f'/robot{i}/odom', {}) for i in ids]
    stamps = [s for s in stamps if all(s in o for o in odom)]
    if not stamps:
        raise BagError(f'bag {info.path} has no step with odometry and errors of every robot')
    k_count, n_count = len(stamps), len(ids)
    poses = np.full((k_count, 3, n_count), np.nan)
    errors = np.full((k_count, 2, n_count), np.nan)
    heading = np.full((k_count, n_count), np.nan)
    inputs = np.full((k_count, 2, n_count), np.nan)
    shares = np.full((k_count, n_count), np.nan)
    saturated = np.full((k_count, n_count), np.nan)
    missing = np.full((k_count, n_count), np.nan)
    for col, i in enumerate(ids):
        status = per.get(f'/robot{i}/status', {})
        commands = per.get(f'/robot{i}/step_cmd', {})
        for k, s in enumerate(stamps):
            o = odom[col][s].pose.pose
            poses[k, :, col] = (
                o.position.x,
                o.position.y,
                2.0 * np.arctan2(o.orientation.z, o.orientation.w),
            )
            e = errors_by_robot[col][s]
            errors[k, :, col] = (e.ex, e.ey)
            heading[k, col] = e.theta_e
            source = status.get(s)
            if source is None:
                source = commands.get(s)
            if source is not None:
                inputs[k, :, col] = (source.v, source.omega)
            if s in status:
                shares[k, col] = status[s].lyapunov_share
                saturated[k, col] = float(status[s].saturated)
                missing[k, col] = status[s].missing_neighbours
        poses[:, 2, col] = np.unwrap(poses[:, 2, col])
    t = np.array(stamps, dtype=np.float64) * 1e-9
    if np.all(np.isfinite(shares)) or scenario is None:
        v_total = shares.sum(axis=1)
    else:
        law = ControlLaw(scenario.control_law, 1.0 if scenario.control_law == 'bounded' else 0.0)
        v_total = np.array(
            [
                law_lyapunov(
                    law, errors[k], heading[k], scenario.gains, scenario.edges, robot_ids=ids
                )
                for k in range(k_count)
            ]
        )
    desired = (
        desired_positions(scenario, t, ids) if scenario is not None else poses[:, :2, :] + errors
    )
    name = scenario.name if scenario is not None else info.custom_data.get('scenario_name', '')
    return RunData(
        name=name or info.path.name,
        source=str(info.path),
        t=t,
        poses=poses,
        errors=errors,
        heading_errors=heading,
        inputs=inputs,
        V=v_total,
        robot_ids=ids,
        perturbations=_within(sorted(events, key=lambda m: m.time) or _scheduled(scenario), t),
        desired=desired,
        saturated=saturated,
        missing=missing,
        control_law=scenario.control_law if scenario is not None else 'paper',
        **_graph(scenario, ids),
    )


def _robot_ids(info: BagInfo, scenario: Scenario | None) -> tuple[int, ...]:
    if scenario is not None:
        return tuple(scenario.robot_ids)
    ids = info.custom_data.get('robot_ids')
    if ids:
        return tuple(int(i) for i in ids.split(','))
    found = sorted(
        {
            int(name.split('/')[1][len('robot') :])
            for name in info.topics
            if name.startswith('/robot') and name.endswith('/tracking_error')
        }
    )
    if not found:
        raise BagError(f'bag {info.path} has no /robot{{i}}/tracking_error topic')
    return tuple(found)


def load_run(
    path: Path | str, scenario_path: Path | str | None = None, progress: Progress | None = None
) -> RunData:
    """RunData of a bag (directory or .mcap) or of a reference run (.npz, RunResult.save).

    ``scenario_path`` overrides the scenario stored in a bag; for an .npz it defaults to
    ``config/<scenario_name>.yaml`` of this workspace when that file exists.
    """
    path = Path(path)
    scenario = load_scenario(scenario_path, check_period=False) if scenario_path else None
    if path.suffix == '.npz':
        result = RunResult.load(path)
        if scenario is None and result.scenario_name:
            guess = repository_root() / 'config' / f'{result.scenario_name}.yaml'
            if guess.is_file():
                scenario = load_scenario(guess, check_period=False)
        return from_run_result(result, scenario, str(path))
    return from_bag(path, scenario, progress)
