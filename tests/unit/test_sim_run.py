"""One simulator run without ROS: step boundaries, displacements, the watchdog, the summary."""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
import pytest

from formation_ctrl.core.kinematics import arc_step
from formation_ctrl.core.scenario import Perturbation, Scenario, parse_scenario
from unicycle_sim.perturbations import Displacement, PerturbationQueue
from unicycle_sim.simulation import Simulation
from unicycle_sim.stepper import Step, StepTiming

from .conftest import paper_mapping

MS = 1_000_000
S = 1_000_000_000
INITIAL = np.array([[4.65, -2.24, -2.43], [-1.28, -3.73, 0.97], [0.43, 0.62, 0.52]])
U = np.array([[0.4, -0.7, 1.0], [0.13, 2.5, 0.0]])


@functools.cache
def scenario(perturbation_time: float = 25.0) -> Scenario:
    data = paper_mapping('paper_tracking_connected')
    data['perturbations'][0]['time'] = perturbation_time
    return parse_scenario(data, 'tracking.yaml')


def simulation(
    lockstep: bool = True, perturbation_time: float = 25.0, **timing: Any
) -> Simulation:
    args: dict[str, Any] = dict(
        lockstep=lockstep,
        rate=0.0,
        real_time_factor=0.0 if lockstep else 1.0,
        duration=0.05,
        clock_period=0.05,
        deadline=0.5,
        cmd_timeout=0.5,
    )
    args.update(timing)
    sc = scenario(perturbation_time)
    tm = StepTiming.of(
        period_ns=sc.period_ns, control_rate=sc.control_rate, scenario_duration=sc.duration, **args
    )
    return Simulation(sc, tm, 0.1)


def take(sim: Simulation, commands: np.ndarray = U) -> Any:
    return sim.take(Step(sim.k + 1, commands))


# --- PerturbationQueue -------------------------------------------------------------------------


def test_the_queue_hands_out_a_steps_scheduled_displacements_then_every_request_once() -> None:
    queue = PerturbationQueue({2: [Perturbation(0.01, 3, 1.0, 0.0, 0.5)]})
    queue.request(1, 0.1, 0.2, 0.3)
    queue.request(2, -0.1, 0.0, 0.0)
    assert queue.waiting == 2
    assert queue.due(2) == [
        Displacement(3, 1.0, 0.0, 0.5, 'scheduled'),
        Displacement(1, 0.1, 0.2, 0.3, 'service'),
        Displacement(2, -0.1, 0.0, 0.0, 'service'),
    ]
    assert queue.waiting == 0 and queue.due(3) == []
    assert queue.due(2) == [Displacement(3, 1.0, 0.0, 0.5, 'scheduled')]


# --- boundaries --------------------------------------------------------------------------------


def test_the_start_is_the_boundary_of_step_0_with_the_initial_poses() -> None:
    sim = simulation()
    b = sim.start(7 * S)
    assert (b.k, b.t_ns, b.clock, b.displaced, b.contacts) == (0, 0, True, (), ())
    np.testing.assert_array_equal(b.poses, INITIAL)
    np.testing.assert_array_equal(b.commands, np.zeros((2, 3)))
    assert sim.started and sim.started_at == 7 * S and not sim.complete


def test_a_step_holds_its_commands_over_one_period_and_publishes_the_clock_every_10th() -> None:
    sim = simulation()
    sim.start(0)
    expected = INITIAL
    for k in range(1, 11):
        b = take(sim)
        expected = arc_step(expected, U[0], U[1], 0.005)
        assert (b.k, b.t_ns, b.clock) == (k, k * 5 * MS, k == 10)
        np.testing.assert_allclose(b.poses, expected, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(b.commands, U)
    assert sim.complete and sim.t == pytest.approx(0.05)


def test_a_scheduled_displacement_acts_on_the_state_of_the_first_step_at_or_after_it() -> None:
    sim = simulation(perturbation_time=0.012)  # t_3 = 0.015 s
    sim.start(0)
    assert [take(sim).displaced for _ in range(2)] == [(), ()]
    b = take(sim)
    ((d, pose),) = b.displaced
    assert d == Displacement(1, 1.0, -0.5, 0.0, 'scheduled')
    moved = arc_step(arc_step(arc_step(INITIAL, U[0], U[1], 0.005), U[0], U[1], 0.005), U[0],
                     U[1], 0.005)  # fmt: skip
    np.testing.assert_allclose(pose, moved[:, 0] + (1.0, -0.5, 0.0), atol=1e-15)
    np.testing.assert_array_equal(np.asarray(b.poses)[:, 0], pose)


def test_a_request_before_the_start_acts_on_step_0() -> None:
    sim = simulation()
    reply = sim.request(2, 0.5, -0.25, 0.1)
    assert reply.success and reply.time == 0.0
    assert reply.pose == pytest.approx(tuple(INITIAL[:, 1] + (0.5, -0.25, 0.1)))
    assert (
        'robot 2 displaced by (0.5, -0.25, 0.1); it acts on the state of step 0 (t = 0.000 s)'
        in (reply.message)
    )
    ((d, pose),) = sim.start(0).displaced
    assert d.source == 'service'
    np.testing.assert_allclose(pose, reply.pose, atol=0)


def test_a_request_during_the_run_acts_on_the_next_step_after_the_scheduled_ones() -> None:
    sim = simulation(perturbation_time=0.01)  # step 2
    sim.start(0)
    take(sim)
    reply = sim.request(3, 0.0, 1.0, 0.0)
    assert reply.success and reply.time == pytest.approx(0.01) and sim.perturbations.waiting == 1
    b = take(sim)
    assert [(d.robot, d.source) for d, _ in b.displaced] == [(1, 'scheduled'), (3, 'service')]
    assert sim.perturbations.waiting == 0


@pytest.mark.parametrize(
    ('request_args', 'message'),
    [
        ((9, 1.0, 0.0, 0.0), 'rejected: unknown robot 9 (this simulation has robots 1, 2, 3); '
                             'nothing changed'),
        ((1, float('nan'), 0.0, 0.0), 'rejected: dx=nan is not a finite number; nothing changed'),
        ((True, 1.0, 0.0, 0.0), 'rejected: robot_id=True is not an integer; nothing changed'),
    ],
)  # fmt: skip
def test_a_bad_request_is_refused_and_queues_nothing(
    request_args: tuple[Any, ...], message: str
) -> None:
    sim = simulation()
    reply = sim.request(*request_args)
    assert (reply.success, reply.message, reply.time, reply.pose) == (
        False,
        message,
        0.0,
        (0.0, 0.0, 0.0),
    )
    assert sim.perturbations.waiting == 0


def test_the_turns_of_one_robot_at_one_step_add_up_to_at_most_the_largest_turn() -> None:
    # A controller sees its heading modulo 2 pi: more than MAX_TURN (3 rad) at once at one step
    # would be read as the complementary turn (core.perturbation), however it was split up.
    sim = simulation()
    sim.start(0)
    assert sim.request(1, 0.0, 0.0, 2.0).success
    assert sim.request(2, 0.0, 0.0, 3.0).success  # another robot: its own budget
    refused = sim.request(1, 0.0, 0.0, 1.5)
    assert not refused.success
    assert refused.message == (
        'rejected: robot 1 would turn by 3.5 rad at step 1 with the requests before this one: '
        'at most 3 rad per step (a controller sees its heading modulo 2 pi); nothing changed'
    )
    assert sim.request(1, 0.0, 0.0, -3.0).success  # back to -1 rad in total
    assert sim.perturbations.waiting == 3
    boundary = take(sim)
    turned = {d.robot: 0.0 for d, _ in boundary.displaced}
    for d, _ in boundary.displaced:
        turned[d.robot] += d.dtheta
    assert turned == {1: -1.0, 2: 3.0}
    assert sim.request(1, 0.0, 0.0, 3.0).success  # the next step has a budget of its own


def test_a_request_after_the_end_is_refused() -> None:
    sim = simulation()
    sim.start(0)
    sim.end(S)
    reply = sim.request(1, 1.0, 0.0, 0.0)
    assert not reply.success and reply.message == 'rejected: the run has ended; nothing changed'
    assert sim.perturbations.waiting == 0


# --- wall time, progress, watchdog, summary ----------------------------------------------------


def test_the_wall_time_runs_from_the_start_to_the_end() -> None:
    sim = simulation()
    assert sim.wall(5 * S) == 0.0
    sim.start(2 * S)
    assert sim.wall(3 * S) == 1.0
    sim.end(4 * S)
    sim.end(9 * S)
    assert sim.wall(10 * S) == 2.0


def test_the_progress_line_gives_sim_time_rate_and_real_time_factor() -> None:
    sim = simulation(duration=0.1)
    sim.start(0)
    for _ in range(4):
        take(sim)
    assert sim.progress(S // 10) == (
        'progress: t = 0.02 / 0.1 s (20 %), 40 steps/s, real-time factor 0.20'
    )


def test_lockstep_the_watchdog_names_the_silent_robots_and_absent_nodes_after_step_timeout() -> (
    None
):
    sim = simulation()
    sim.start(0)
    sim.barrier.offer(2, 0, 0.1, 0.0, MS)

    def overdue(now: int, absent: list[str]) -> str | None:
        return sim.overdue(now, step_timeout=2.0, startup_timeout=120.0, absent=lambda: absent)

    assert overdue(2 * S, ['/robot1/controller']) is None
    assert overdue(2 * S + 1, ['/robot1/controller', '/robot3/controller']) == (
        'step 0 (t = 0.000 s): no command from robot(s) 1, 3 for 2.0 s; not in the graph: '
        '/robot1/controller, /robot3/controller'
    )
    assert str(overdue(3 * S, [])).endswith(
        'for 3.0 s; not in the graph: nobody (alive but silent)'
    )


def test_lockstep_a_paced_wait_is_not_overdue() -> None:
    sim = simulation(real_time_factor=1e-6)
    sim.start(0)
    for robot in (1, 2, 3):
        sim.barrier.offer(robot, 0, 0.1, 0.0, MS)
    assert sim.barrier.pace_due is not None
    assert sim.overdue(60 * S, step_timeout=2.0, startup_timeout=1.0, absent=list) is None


def test_real_time_the_watchdog_gives_up_without_every_first_command_after_startup_timeout() -> (
    None
):
    sim = simulation(lockstep=False)
    sim.start(0)
    sim.stepper.command(2, 0.1, 0.0, 0, MS)
    assert sim.overdue(119 * S, step_timeout=1.0, startup_timeout=120.0, absent=list) is None
    assert sim.overdue(121 * S, step_timeout=1.0, startup_timeout=120.0, absent=list) == (
        'no first command from robot(s) 1, 3 after 121 s'
    )
    for robot in (1, 3):
        sim.stepper.command(robot, 0.1, 0.0, 0, 121 * S)
    assert sim.overdue(999 * S, step_timeout=1.0, startup_timeout=120.0, absent=list) is None


def test_the_summary_of_a_lockstep_run_counts_its_steps_and_has_no_real_time_figures() -> None:
    sim = simulation()
    sim.start(0)
    for _ in range(10):
        take(sim)
    sim.end(S // 2)
    s = sim.summary(S, 0, '')
    assert (s.mode, s.steps, s.robot_steps, s.wall_time) == ('lockstep', 10, 30, 0.5)
    assert s.sim_time == pytest.approx(0.05) and s.steps_per_second == 20.0
    assert (s.period_ms, s.deadline_misses, s.stopped_robots) == (None, 0, ())
    assert s.proximity is not None and s.proximity.closest_pair == (2, 3)


def test_the_summary_of_a_real_time_run_has_its_misses_stops_and_period() -> None:
    sim = simulation(lockstep=False)
    sim.start(0)
    st = sim.stepper
    for robot in (1, 2, 3):
        st.command(robot, 0.1, 0.0, 0, 0)
    first = st.tick(5 * MS)
    assert first is not None
    sim.take(first)
    st.command(1, 0.1, 0.0, 1, 6 * MS)
    st.command(2, 0.1, 0.0, 1, 6 * MS)
    assert st.tick(10 * MS) is None
    second = st.deadline(10 * MS + 2_500_000)  # robot 3 missed this step
    assert second is not None
    sim.take(second)
    s = sim.summary(S, 2, 'failed')
    assert (s.mode, s.exit_code, s.reason, s.steps) == ('real_time', 2, 'failed', 2)
    assert (s.deadline_misses, s.robot_steps) == (1, 6)
    assert s.period_ms is not None and s.period_ms.mean == pytest.approx(5.0)
    st.ever_stopped.add(3)
    assert sim.summary(S, 0, '').stopped_robots == (3,)


# --- robot limits, stray commands, health windows, /tf steps -----------------------------------


@functools.cache
def limited(wheels: bool = False) -> Scenario:
    """The tracking scenario with Kobuki-class limits (0.7 m/s, pi rad/s; optionally wheels)."""
    data = paper_mapping('paper_tracking_connected')
    data['limits'] = {'v_max': 0.7, 'omega_max': 'pi'}
    if wheels:
        data['limits']['wheels'] = {'radius': 0.035, 'track_width': 0.23, 'max_speed': 20.0}
    return parse_scenario(data, 'limited.yaml')


def limited_simulation(wheels: bool = False, **timing: Any) -> Simulation:
    sc = limited(wheels)
    args: dict[str, Any] = dict(
        lockstep=True, rate=0.0, real_time_factor=0.0, duration=1.0, clock_period=0.05,
        deadline=0.5, cmd_timeout=0.5,
    )  # fmt: skip
    args.update(timing)
    tm = StepTiming.of(
        period_ns=sc.period_ns, control_rate=sc.control_rate, scenario_duration=sc.duration, **args
    )
    return Simulation(sc, tm, 0.1)


@pytest.mark.parametrize('wheels', [False, True])
def test_a_command_above_the_limits_moves_the_robot_only_as_fast_as_it_can(wheels: bool) -> None:
    sim = limited_simulation(wheels)
    sim.start(0)
    fast = np.array([[5.0, -0.7, 0.3], [0.1, 9.0, -0.2]])
    b = sim.take(Step(1, fast))
    held, acted = limited(wheels).fleet_limits().apply(fast)
    dt = sim.timing.step_ns * 1e-9
    np.testing.assert_array_equal(np.asarray(b.commands), held)
    np.testing.assert_array_equal(np.asarray(b.poses), arc_step(INITIAL, held[0], held[1], dt))
    assert abs(b.commands[0][0]) <= 0.7 and abs(b.commands[1][1]) <= np.pi
    travelled = np.hypot(*(np.asarray(b.poses)[:2] - INITIAL[:2]))
    assert np.all(travelled <= 0.7 * dt * (1 + 1e-12))
    assert acted.tolist() == [True, True, False]
    summary = sim.summary(S, 0, '')
    assert summary.saturation is not None
    assert (summary.saturation.steps, summary.saturation.robots) == (1, ((1, 1), (2, 1), (3, 0)))


def test_commands_inside_the_limits_are_held_bit_for_bit_and_counted_as_not_saturated() -> None:
    sim = limited_simulation()
    sim.start(0)
    inside = np.array([[0.4, -0.7, 0.0], [np.pi, 0.13, -1e-300]])
    for _ in range(3):
        b = sim.take(Step(sim.k + 1, inside))
        np.testing.assert_array_equal(np.asarray(b.commands), inside)
    assert sim.saturation.to_dict() == {'steps': 3, 'robots': {'1': 0, '2': 0, '3': 0}}


def test_without_limits_every_step_is_counted_and_none_saturated() -> None:
    sim = simulation()
    sim.start(0)
    b = take(sim, np.array([[50.0, 0.0, 0.0], [0.0, 40.0, 0.0]]))
    assert b.commands[0][0] == 50.0 and b.commands[1][1] == 40.0
    assert sim.saturation.steps == 1 and not sim.saturation.counts.any()


@pytest.mark.parametrize(
    ('own', 'theirs', 'stray'),
    [(0, 0, False), (0, 7, False), (7, 0, False), (7, 7, False), (7, 8, True),
     (7, 2**32 - 1, True)],
)  # fmt: skip
def test_a_command_of_another_run_id_is_stray_only_when_both_ids_are_set(
    own: int, theirs: int, stray: bool
) -> None:
    sc = scenario()
    tm = simulation().timing
    sim = Simulation(sc, tm, 0.1, run_id=own)
    answer = sim.stray(2, theirs)
    assert (answer is not None) is stray
    assert sim.strays == int(stray)


def test_a_stray_robot_and_run_id_is_warned_about_once_and_counted_every_time() -> None:
    sim = Simulation(scenario(), simulation().timing, 0.1, run_id=41)
    first = sim.stray(2, 99)
    assert first is not None and 'robot 2' in first and 'run 99' in first and '41' in first
    assert sim.stray(2, 99) == '' and sim.stray(2, 99) == ''
    assert sim.stray(3, 99)  # another robot: warned again
    assert sim.stray(2, 98)  # another foreign run: warned again
    assert sim.strays == 5
    assert sim.summary(S, 0, '').stray_messages == 5


def test_a_health_window_counts_steps_saturation_and_the_closest_approach_since_the_last() -> None:
    from formation_ctrl.ros.diagnostics import WARN, SimulatorHealth, simulator_status

    sim = limited_simulation(real_time_factor=1.0)
    idle = sim.health(0)
    assert (idle['steps'], idle['target_rate'], idle['saturated_steps']) == (0, 0.0, 0)
    boundaries = [sim.start(0)]
    for _ in range(4):
        boundaries.append(sim.take(Step(sim.k + 1, np.array([[5.0, 0.1, 0.1], [0.0, 0.0, 0.0]]))))
    sim.stray(1, 5)
    window = sim.health(20 * MS)  # 4 steps of 5 ms in 20 ms: on pace
    assert window['steps'] == 4 and window['robot_steps'] == 12 and window['window'] == 0.02
    assert window['target_rate'] == 200.0  # paced at 1x: 200 steps per wall second
    assert (window['saturated_steps'], window['saturated_robots']) == (4, (1,))
    assert window['stray_messages'] == 0  # run id 0: nothing is stray
    xs, ys = (np.array([b.poses[c] for b in boundaries]) for c in (0, 1))
    closest = min(
        (math.sqrt((xs[k, i] - xs[k, j]) ** 2 + (ys[k, i] - ys[k, j]) ** 2), (i + 1, j + 1))
        for k in range(len(boundaries))
        for i, j in ((0, 1), (0, 2), (1, 2))
    )
    assert (window['min_distance'], window['closest_pair']) == closest
    assert window['waiting_for'] == (1, 2, 3)
    status = simulator_status(SimulatorHealth(**window))
    assert (
        status.level == bytes([WARN]) and 'robots 1 saturated by the simulator' in status.message
    )
    later = sim.health(40 * MS)
    assert (later['steps'], later['saturated_steps'], later['min_distance']) == (0, 0, np.inf)


def test_tf_goes_out_at_step_0_and_every_tf_every_steps_and_never_at_rate_0() -> None:
    sim = simulation(duration=0.1, tf_rate=20.0)
    assert sim.timing.tf_every == 10
    frames = [sim.start(0).frames] + [take(sim).frames for _ in range(20)]
    assert [k for k, f in enumerate(frames) if f] == [0, 10, 20]
    off = simulation(duration=0.1, tf_rate=0.0)
    assert off.timing.tf_every == 0
    assert not off.start(0).frames and not take(off).frames


def test_the_first_health_window_after_the_start_runs_from_the_start() -> None:
    sim = simulation()
    assert sim.health(0)['steps'] == 0
    sim.start(S)
    take(sim)
    take(sim)
    first = sim.health(2 * S)
    assert (first['steps'], first['window']) == (2, 1.0)
