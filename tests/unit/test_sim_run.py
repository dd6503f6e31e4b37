"""One simulator run without ROS: step boundaries, displacements, the watchdog, the summary."""

from __future__ import annotations

import functools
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
