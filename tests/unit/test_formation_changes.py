"""Formation changes: the ``changes`` key, the schedule, run-time requests, and every part
switching at the same step (controllers, neighbour buffers, reference simulator)."""

from __future__ import annotations

import copy
import functools
import json
import math
from typing import Any

import numpy as np
import pytest

from formation_ctrl.core.control_law import Coupling, RobotGains
from formation_ctrl.core.controller_core import ControllerConfig, LinkImpairment, RobotController
from formation_ctrl.core.errors import FormationError, ScenarioError
from formation_ctrl.core.kinematics import arc_step
from formation_ctrl.core.neighbours import NeighbourBuffer, NeighbourPolicy, Trigger
from formation_ctrl.core.reference import simulate_continuous, simulate_sampled
from formation_ctrl.core.scenario import (
    Scenario,
    load_scenario,
    parse_scenario,
    request_change,
    scenario_digest,
    schedule_of,
)
from formation_ctrl.core.timebase import step_time

from .conftest import CONFIG, paper_mapping

NAME = 'formation_change'


@functools.cache
def _changing() -> Scenario:
    return load_scenario(CONFIG / f'{NAME}.yaml')


def _mapping(**top: Any) -> dict[str, Any]:
    data = paper_mapping(NAME)
    data.update(top)
    return data


def _one_change(change: dict[str, Any], **top: Any) -> dict[str, Any]:
    return _mapping(changes=[change], **top)


# --- the key and its schedule --------------------------------------------------------------------


def test_each_change_takes_effect_at_the_first_control_step_at_or_after_its_time() -> None:
    data = _one_change({'time': 10.01, 'gains': {2: {'c_theta': 0.6}}})
    sc = parse_scenario(data, 'x.yaml')
    (change,) = sc.changes
    assert change.step == 201 and change.time == step_time(201, sc.period_ns)
    data = _one_change({'step': 57, 'gains': {2: {'c_theta': 0.6}}})
    assert parse_scenario(data, 'x.yaml').changes[0].step == 57


def test_the_schedule_answers_every_node_alike() -> None:
    schedule = schedule_of(_changing())
    assert schedule.steps == (400, 800)
    assert schedule.change_times == (20.0, 40.0)
    assert [schedule.index(k) for k in (0, 399, 400, 799, 800, 1200)] == [0, 0, 1, 1, 2, 2]
    assert schedule.neighbours(1, 399) == (2,)
    assert schedule.neighbours(1, 400) == (2, 3)
    assert schedule.neighbours(1, 800) == (3,)
    assert schedule.neighbours(2, 800) == (3,)
    assert schedule.all_neighbours(1) == (2, 3)
    assert [schedule.next_change_step(k) for k in (0, 399, 400, 800)] == [400, 400, 800, None]
    late = schedule.robot_configuration(2, 900)
    assert (late.first_step, late.gains) == (800, RobotGains(3.0, 3.0, 0.5))
    assert late.couplings == (Coupling(3, 1.0, 1.0),)
    assert late.offset is schedule.configuration(400).robot(2).offset


def test_a_robot_whose_offset_does_not_change_keeps_its_heading_track_object() -> None:
    schedule = schedule_of(_changing())
    first, line, stiff = schedule.configurations
    for rid in (1, 2, 3):
        assert line.heading_track(rid) is not first.heading_track(rid)
        assert stiff.heading_track(rid) is line.heading_track(rid)


def test_a_new_offsets_heading_track_continues_on_the_nearest_branch() -> None:
    schedule = schedule_of(_changing())
    before, after = schedule.configurations[:2]
    for rid in (1, 2, 3):
        old = before.heading_track(rid).headings[400]
        new = after.heading_track(rid).headings[400]
        assert abs(new - old) <= math.pi


def test_the_configuration_controllers_use_is_the_one_in_effect_at_the_samples_step() -> None:
    sc = _changing()
    config = ControllerConfig.from_scenario(sc, 1)
    controller = RobotController(config)
    assert config.all_neighbours == (2, 3)
    assert [config.neighbours_at(k) for k in (0, 400, 800)] == [(2,), (2, 3), (3,)]
    assert config.next_change_step(10) == 400
    for k, expected in ((399, (2,)), (400, (2, 3)), (800, (3,))):
        _gains, couplings, offset, heading, _law = controller.configuration(k)
        assert tuple(c.neighbour for c in couplings) == expected
        assert heading is schedule_of(sc).configuration(k).heading_track(1)
        assert offset is schedule_of(sc).configuration(k).robot(1).offset


def test_changes_in_a_trusted_load_give_the_same_tracks_as_a_full_validation() -> None:
    path = CONFIG / f'{NAME}.yaml'
    full = _changing()
    trusted = load_scenario(path, trusted_digest=scenario_digest(full.text))
    assert trusted.trusted
    for rid in full.robot_ids:
        for a, b in zip(
            schedule_of(full).robot_configurations(rid),
            schedule_of(trusted).robot_configurations(rid),
            strict=True,
        ):
            assert a.first_step == b.first_step and a.couplings == b.couplings
            np.testing.assert_array_equal(a.heading.headings, b.heading.headings)


# --- the reference follows the schedule ----------------------------------------------------------


def _change_at_10(**change: Any) -> dict[str, Any]:
    data = paper_mapping('kobuki_tracking_connected_bounded')
    data['duration'] = 20.0
    data['perturbations'] = []
    data['changes'] = [
        {
            'time': 10.0,
            'offsets': {1: {'x': '-0.4', 'y': '-0.2'}},
            'gains': {3: {'c_xe': 2.5, 'c_ye': 2.5}},
            'edges': {'add': [{'between': [1, 3], 'c_x': 1.0, 'c_y': 1.0}]},
            **change,
        }
    ]
    return data


def test_from_the_change_on_a_run_equals_one_started_there_with_the_changed_configuration() -> (
    None
):
    sc = parse_scenario(_change_at_10(), 'change.yaml')
    whole = simulate_sampled(sc)
    k = sc.changes[0].step
    assert k == 500
    changed = schedule_of(sc).configuration(k)
    restarted = simulate_sampled(changed, first_step=k, initial_poses=whole.poses[k])
    for key in ('t', 'poses', 'errors', 'heading_errors', 'inputs', 'V', 'law_inputs'):
        np.testing.assert_array_equal(getattr(whole, key)[k:], getattr(restarted, key), key)
    before = simulate_sampled(parse_scenario(_change_at_10() | {'changes': []}, 'same.yaml'))
    np.testing.assert_array_equal(whole.poses[: k + 1], before.poses[: k + 1])
    assert not np.array_equal(whole.inputs[k], before.inputs[k])
    np.testing.assert_array_equal(whole.change_times, [10.0])


def test_a_scenario_written_with_the_changed_configuration_agrees_from_the_change_on() -> None:
    data = _change_at_10()
    sc = parse_scenario(data, 'change.yaml')
    whole = simulate_sampled(sc)
    k = sc.changes[0].step
    written = copy.deepcopy(data)
    written['changes'] = []
    written['robots'][0]['offset'] = {'x': '-0.4', 'y': '-0.2'}
    written['robots'][2]['gains'].update(c_xe=2.5, c_ye=2.5)
    written['edges'].append({'between': [1, 3], 'c_x': 1.0, 'c_y': 1.0})
    other = parse_scenario(written, 'written.yaml')
    restarted = simulate_sampled(other, first_step=k, initial_poses=whole.poses[k])
    np.testing.assert_allclose(whole.poses[k:], restarted.poses, rtol=0, atol=1e-9)
    np.testing.assert_allclose(whole.inputs[k:], restarted.inputs, rtol=0, atol=1e-9)


def test_extra_changes_passed_in_are_replayed_by_the_reference() -> None:
    sc = parse_scenario(_change_at_10() | {'changes': []}, 'none.yaml')
    request = {'step': 500, 'offsets': {1: {'x': '-0.4', 'y': '-0.2'}}}
    accepted = request_change(schedule_of(sc), request, earliest_step=300)
    replayed = simulate_sampled(sc, schedule=accepted.schedule)
    data = _change_at_10()
    data['changes'][0] = {'time': 10.0, 'offsets': {1: {'x': '-0.4', 'y': '-0.2'}}}
    scheduled = simulate_sampled(parse_scenario(data, 'scheduled.yaml'))
    np.testing.assert_array_equal(replayed.poses, scheduled.poses)


def test_the_continuous_reference_switches_at_the_change_time() -> None:
    sc = parse_scenario(_change_at_10(), 'change.yaml')
    run = simulate_continuous(sc, 12.0, output_period_ns=100_000_000)
    plain = simulate_continuous(
        parse_scenario(_change_at_10() | {'changes': []}, 'plain.yaml'),
        12.0,
        output_period_ns=100_000_000,
    )
    np.testing.assert_allclose(run.poses[:101], plain.poses[:101], rtol=0, atol=1e-7)
    assert np.max(np.abs(run.poses[110] - plain.poses[110])) > 1e-3
    np.testing.assert_array_equal(run.change_times, [10.0])


def test_a_lockstep_loop_of_controllers_equals_the_reference_through_the_changes() -> None:
    sc = parse_scenario(_mapping(duration=45.0), 'c.yaml')
    reference = simulate_sampled(sc)
    controllers = {
        rid: RobotController(ControllerConfig.from_scenario(sc, rid)) for rid in sc.robot_ids
    }
    buffers = {
        rid: NeighbourBuffer(
            rid,
            c.config.all_neighbours,
            LinkImpairment(),
            NeighbourPolicy(lockstep=True),
            neighbours_at=c.config.neighbours_at,
        )
        for rid, c in controllers.items()
    }
    q = np.stack([r.initial_pose for r in sc.robots], axis=1)
    for k in range(sc.step_count + 1):
        t = step_time(k, sc.period_ns)
        ref = sc.virtual_centre.reference(t)
        samples = {
            rid: controllers[rid].observe(k, t, q[0, col], q[1, col], q[2, col], ref, t)
            for col, rid in enumerate(sc.robot_ids)
        }
        for rid, buffer in buffers.items():
            for j in controllers[rid].config.all_neighbours:
                buffer.receive(j, k, t, samples[j].e)
        u = np.empty((2, len(sc.robots)))
        for col, rid in enumerate(sc.robot_ids):
            chosen = buffers[rid].select(k, t, Trigger.OWN_SAMPLE).errors
            assert chosen is not None
            assert tuple(sorted(chosen)) == tuple(sorted(controllers[rid].config.neighbours_at(k)))
            command = controllers[rid].command(samples[rid], chosen)
            u[:, col] = command.v, command.omega
        np.testing.assert_allclose(u, reference.inputs[k], rtol=0, atol=1e-9)
        q = arc_step(q, u[0], u[1], sc.period)


# --- refusals ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ('change', 'match'),
    [
        ({'gains': {2: {'c_theta': 0.6}}}, r'changes\[0\]\.time: missing: a change needs a time'),
        (
            {'time': 5, 'step': 100, 'gains': {2: {'c_theta': 0.6}}},
            r'changes\[0\]: give the time or the step of a change, not both',
        ),
        ({'time': 61, 'gains': {2: {'c_theta': 0.6}}}, r'changes\[0\]\.time: time must be within'),
        ({'step': 1201, 'gains': {2: {'c_theta': 0.6}}}, r'changes\[0\]\.step: step must be'),
        ({'time': 5}, r'changes\[0\]: the change changes nothing'),
        ({'time': 5, 'shape': 'line'}, r'changes\[0\]\.shape: unknown key'),
        ({'time': 5, 'gains': {9: {'c_theta': 1}}}, r'changes\[0\]\.gains\.9: unknown robot id'),
        ({'time': 5, 'gains': {2: {'c_theta': 0}}}, r'changes\[0\]\.gains\.2\.c_theta: gain must'),
        ({'time': 5, 'gains': {2: {'k': 1}}}, r'changes\[0\]\.gains\.2\.k: unknown key'),
        ({'time': 5, 'offsets': {2: {}}}, r'changes\[0\]\.offsets\.2: give x and/or y'),
        (
            {'time': 5, 'offsets': {2: {'x': 'sqrt(-1-t)'}}},
            r'changes\[0\] \(from step 100, t = 5 s\)',
        ),
        (
            {'time': 5, 'edges': {'cut': [[1, 3]]}},
            r'changes\[0\]\.edges\.cut\[0\]: 1-3 is not an edge at step 100 \(t = 5 s\) '
            r'\(edges then: 1-2, 2-3\)',
        ),
        (
            {'time': 5, 'edges': {'add': [{'between': [2, 1], 'c_x': 1, 'c_y': 1}]}},
            r'changes\[0\]\.edges\.add\[0\]: 2-1 is already an edge at step 100',
        ),
        (
            {'time': 5, 'edges': {'set': [{'between': [1, 3], 'c_x': 1, 'c_y': 1}]}},
            r'changes\[0\]\.edges\.set\[0\]: 1-3 is not an edge',
        ),
        (
            {'time': 5, 'edges': {'add': [{'between': [1, 1], 'c_x': 1, 'c_y': 1}]}},
            r'changes\[0\]\.edges\.add\[0\]\.between: self-loop',
        ),
        (
            {'time': 5, 'edges': {'add': [{'between': [1, 3], 'c_x': 1, 'c_y': 2}]}},
            r'changes\[0\]\.edges\.add\[0\]: the bounded law needs isotropic coupling gains',
        ),
        (
            {'time': 5, 'gains': {2: {'c_xe': 1.0}}},
            r'changes\[0\]\.gains\.2: the bounded law needs isotropic tracking gains',
        ),
        (
            {'time': 5, 'offsets': {1: {'x': '0', 'y': '3'}}, 'gains': {1: {'c_theta': 5}}},
            r'changes\[0\] \(from step 100, t = 5 s\): robots\[0\] \(id 1\): bounded law: the '
            r'a-priori bound \|omega\|',
        ),
        (
            {'time': 5, 'offsets': {1: {'x': '-0.3*t', 'y': '0'}}},
            r'changes\[0\] \(from step 100, t = 5 s\): robots\[0\] \(id 1\): desired speed '
            r'v\^d = 0 m/s',
        ),
        (
            {'time': 5, 'offsets': {1: {'x': '0.5*t', 'y': '0'}}},
            r'robots\[0\] \(id 1\): desired speed v\^d = 0\.8 m/s at t = 5 s exceeds the '
            r"robot's v_max",
        ),
    ],
)
def test_an_invalid_change_is_refused_naming_the_change_and_the_key(
    change: dict[str, Any], match: str
) -> None:
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(_one_change(change), 'x.yaml')


def test_the_period_bound_of_a_changed_configuration_is_checked() -> None:
    data = paper_mapping('paper_tracking_connected')
    data['duration'] = 10.0
    data['perturbations'] = []
    data['changes'] = [{'time': 5, 'gains': {1: {'c_xe': 500.0}}}]
    with pytest.raises(
        ScenarioError,
        match=r'changes\[0\] \(from step 1000, t = 5 s\): control_rate: control period 5 ms is '
        r'too long for the gains',
    ):
        parse_scenario(data, 'x.yaml')
    assert parse_scenario(data, 'x.yaml', check_period=False).changes[0].step == 1000


def test_a_changed_configuration_outside_the_theorems_loads_with_its_warning() -> None:
    sc = parse_scenario(_one_change({'time': 5, 'gains': {2: {'c_xe': 0, 'c_ye': 0}}}), 'x.yaml')
    assert any(
        w.startswith(
            'x.yaml: changes[0] (from step 100, t = 5 s): robots[1].gains (id 2): C^e = 0'
        )
        for w in sc.warnings
    )


# --- run-time requests ---------------------------------------------------------------------


def test_a_request_applies_at_the_earliest_step_when_it_gives_no_time() -> None:
    schedule = schedule_of(_changing())
    accepted = request_change(schedule, {'gains': {1: {'c_theta': 0.7}}}, earliest_step=123)
    assert accepted.change.step == 123
    assert accepted.schedule.steps == (123, 400, 800)
    assert accepted.schedule.robot_configuration(1, 123).gains.c_theta == 0.7
    assert accepted.schedule.robot_configuration(1, 900).gains.c_theta == 0.7
    assert schedule.steps == (400, 800)
    assert json.loads(accepted.change.entry) == {'gains': {'1': {'c_theta': 0.7}}, 'step': 123}


def test_a_broadcast_entry_gives_every_node_the_same_configurations() -> None:
    sc = _changing()
    request = {'time': 30, 'offsets': {2: {'x': '0.2', 'y': '0'}}}
    accepted = request_change(schedule_of(sc), request, earliest_step=500)
    node = load_scenario(CONFIG / f'{NAME}.yaml', trusted_digest=sc.digest)
    applied = schedule_of(node).with_entry(accepted.change.entry)
    assert applied.steps == accepted.schedule.steps == (400, 600, 800)
    mine = accepted.schedule.robot_configuration(2, 700)
    theirs = applied.robot_configuration(2, 700)
    np.testing.assert_array_equal(mine.heading.headings, theirs.heading.headings)
    assert mine.couplings == theirs.couplings and mine.gains == theirs.gains


@pytest.mark.parametrize(
    ('request_', 'earliest', 'match'),
    [
        ({'step': 100, 'gains': {1: {'c_theta': 1}}}, 200, r'step 100 \(t = 5 s\) is before the '),
        ({'gains': {1: {'c_theta': 1}}}, 1300, r'too late: the earliest step .* is 1300'),
        (
            {'step': 300, 'edges': {'cut': [[1, 3]]}},
            0,
            r'refused: .*: edges\.cut\[0\]: 1-3 is not an edge at step 300 \(t = 15 s\)',
        ),
        (
            {'time': 30, 'edges': {'cut': [[1, 2]]}},
            0,
            r'refused: .*changes\[1\]\.edges\.cut\[0\]: 1-2 is not an edge at step 800',
        ),
        ({'time': 30, 'offsets': {1: {'x': '-0.3*t'}}}, 0, r'refused: .*desired speed v\^d = 0'),
        (
            {'time': 30, 'offsets': {7: {'x': '1'}}},
            0,
            r'change request: offsets\.7: unknown robot',
        ),
        ('cut 1-2', 0, r'change request: \(top level\): expected a mapping'),
    ],
)
def test_a_refused_request_says_why_and_changes_nothing(
    request_: object, earliest: int, match: str
) -> None:
    schedule = schedule_of(_changing())
    before = (schedule.steps, schedule.configurations)
    with pytest.raises(ScenarioError, match=match):
        request_change(schedule, request_, earliest)
    assert (schedule.steps, schedule.configurations) == before


def test_a_controller_takes_a_new_schedule_but_not_one_that_rewrites_its_past() -> None:
    sc = _changing()
    controller = RobotController(ControllerConfig.from_scenario(sc, 1))
    ref = sc.virtual_centre.reference(0.0)
    x, y, yaw = sc.robots[0].initial_pose
    sample = controller.observe(0, 0.0, x, y, yaw, ref, 0.0)
    controller.command(sample, {2: np.zeros(2)})
    later = request_change(schedule_of(sc), {'gains': {1: {'c_theta': 0.9}}}, 10).schedule
    controller.reschedule(later)
    assert controller.configuration(10)[0].c_theta == 0.9
    assert controller.configuration(0)[0].c_theta == 0.5
    past = request_change(schedule_of(sc), {'gains': {1: {'c_theta': 0.8}}}, 0).schedule
    with pytest.raises(FormationError, match='changes the configuration of step 0'):
        controller.reschedule(past)
    assert controller.configuration(0)[0].c_theta == 0.5


def test_a_request_keeps_the_configurations_before_its_step_as_the_same_objects() -> None:
    sc = _changing()
    schedule = schedule_of(sc)
    controller = RobotController(ControllerConfig.from_scenario(sc, 1))
    ref = sc.virtual_centre.reference(step_time(450, sc.period_ns))
    x, y, yaw = sc.robots[0].initial_pose
    sample = controller.observe(450, step_time(450, sc.period_ns), x, y, yaw, ref, 22.5)
    controller.command(sample, {2: np.zeros(2), 3: np.zeros(2)})
    accepted = request_change(schedule, {'gains': {3: {'c_theta': 0.7}}}, earliest_step=600)
    assert accepted.schedule.configurations[1] is schedule.configurations[1]
    assert accepted.schedule.structures[0] is schedule.structures[0]
    controller.reschedule(accepted.schedule)
    assert controller.configuration(450)[3] is schedule.configuration(450).heading_track(1)
    assert accepted.schedule.configuration(700).robot(3).gains.c_theta == 0.7
    assert accepted.schedule.configuration(900).robot(3).gains.c_theta == 0.7


def test_a_neighbour_added_by_a_change_has_its_grace_period_from_then() -> None:
    buffer = NeighbourBuffer(
        1,
        (2, 3),
        LinkImpairment(),
        NeighbourPolicy(lockstep=False, stale_after=0.25),
        neighbours_at=lambda k: (2,) if k < 100 else (2, 3),
    )
    for k in range(0, 110):
        t = k / 20
        buffer.receive(2, k, t, np.zeros(2))
        selection = buffer.select(k, t, Trigger.OWN_SAMPLE)
        assert selection.errors is not None
        assert set(selection.errors) == {2}
        assert selection.dropped == ((3,) if k == 106 else ())
