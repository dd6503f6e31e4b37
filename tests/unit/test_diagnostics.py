"""Health records -> diagnostic_msgs (formation_ctrl.ros.diagnostics): levels, names, values."""

from __future__ import annotations

import math

import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from formation_ctrl.ros.diagnostics import (
    ControllerHealth,
    SimulatorHealth,
    Thresholds,
    component_name,
    controller_status,
    diagnostic_array,
    simulator_status,
)


def sim(**changes: object) -> SimulatorHealth:
    fields: dict[str, object] = {
        'sim_time': 12.0,
        'steps': 200,
        'window': 1.0,
        'target_rate': 200.0,
        'robot_steps': 600,
        'contact_distance': 0.1,
        'min_distance': 1.0,
        'closest_pair': (1, 2),
    }
    fields.update(changes)
    return SimulatorHealth(**fields)  # type: ignore[arg-type]


def controller(**changes: object) -> ControllerHealth:
    fields: dict[str, object] = {
        'robot_id': 3,
        'sim_time': 12.0,
        'steps': 200,
        'window': 1.0,
        'target_rate': 200.0,
        'neighbours': (2, 4),
    }
    fields.update(changes)
    return ControllerHealth(**fields)  # type: ignore[arg-type]


def level(status: DiagnosticStatus) -> int:
    return status.level[0]


def values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_a_healthy_simulator_is_ok_with_every_field_as_a_key_value() -> None:
    status = simulator_status(sim())
    assert (level(status), status.message) == (DiagnosticStatus.OK[0], 'OK')
    assert (status.name, status.hardware_id) == ('formation/simulator', 'simulator')
    kv = values(status)
    assert kv['step_rate [1/s]'] == '200'
    assert kv['min_distance [m]'] == '1'
    assert kv['closest_pair'] == '1, 2'
    assert kv['deadline_misses'] == '0'
    assert {'sim_time [s]', 'window [s]', 'target_rate [1/s]', 'waiting_for'} <= set(kv)


@pytest.mark.parametrize(
    ('changes', 'expected', 'text'),
    [
        ({'steps': 185}, 0, ''),  # 92 % of the target: above 90 %
        ({'steps': 170}, 1, 'step rate 170.0/s is 85 % of the target 200/s'),
        ({'steps': 90}, 2, 'step rate 90.0/s is 45 %'),
        ({'steps': 90, 'target_rate': 0.0}, 0, ''),  # lockstep as fast as possible
        ({'deadline_misses': 3}, 1, '3 deadline misses (0.5 % of 600)'),
        ({'deadline_misses': 30}, 2, '30 deadline misses (5.0 % of 600)'),
        ({'min_distance': 0.15}, 1, 'closest approach 0.15 m (robots 1, 2) within 2 x'),
        ({'min_distance': 0.05}, 2, 'below the contact distance 0.1 m'),
        ({'min_distance': math.inf}, 0, ''),
        ({'stopped_robots': (2,)}, 1, 'robots 2 stopped (no command)'),
        ({'waiting_for': (1, 3), 'waiting_time': 2.5}, 1, 'waiting 2.5 s for the commands'),
        ({'waiting_for': (1,), 'waiting_time': 0.2}, 0, ''),
    ],
)
def test_each_simulator_check_raises_its_level_at_its_threshold(
    changes: dict, expected: int, text: str
) -> None:
    status = simulator_status(sim(**changes))
    assert level(status) == expected
    assert (text in status.message) if text else status.message == 'OK'


def test_the_worst_check_sets_the_level_and_every_problem_is_named() -> None:
    status = simulator_status(sim(deadline_misses=3, min_distance=0.05))
    assert level(status) == 2
    assert status.message.startswith('3 deadline misses')
    assert 'below the contact distance' in status.message


def test_thresholds_are_the_callers_to_choose() -> None:
    strict = Thresholds(rate_warn=0.99, rate_error=0.95)
    assert level(simulator_status(sim(steps=195), strict)) == 1
    assert level(simulator_status(sim(steps=180), strict)) == 2


def test_an_idle_window_is_ok_and_says_so() -> None:
    status = simulator_status(sim(steps=0, robot_steps=0))
    assert (level(status), status.message) == (0, 'idle')


@pytest.mark.parametrize(
    ('changes', 'expected', 'text'),
    [
        ({}, 0, 'OK'),
        ({'missing_now': (4,), 'missing_steps': 3}, 1, 'at 3 of 200 steps (now: 4)'),
        (
            {'missing_steps': 200, 'missing_now': (2, 4)},
            2,
            'neighbours 2, 4 missing at every step',
        ),
        ({'saturated_steps': 150}, 1, 'saturated at 150 of 200 steps'),
        ({'saturated_steps': 20}, 0, 'OK'),
        ({'deadline_misses': 20}, 2, '20 deadline misses (10.0 % of 200)'),
        ({'steps': 0}, 0, 'idle'),
        ({'neighbours': (), 'missing_steps': 0}, 0, 'OK'),
    ],
)
def test_each_controller_check_raises_its_level(changes: dict, expected: int, text: str) -> None:
    status = controller_status(controller(**changes))
    assert level(status) == expected
    assert text in status.message
    assert (status.name, status.hardware_id) == ('formation/robot3/controller', 'robot3')
    assert values(status)['neighbours'] == ', '.join(map(str, changes.get('neighbours', (2, 4))))


@pytest.mark.parametrize(
    ('stack', 'name'),
    [('/', 'formation/robot3/controller'), ('/a/b', 'formation/a/b/robot3/controller')],
)
def test_names_follow_the_stack_namespace(stack: str, name: str) -> None:
    assert component_name('robot3/controller', stack) == name
    assert controller_status(controller(), stack_ns=stack).name == name


def test_the_array_is_stamped_with_sim_time_and_holds_the_statuses_in_order() -> None:
    statuses = [simulator_status(sim()), controller_status(controller())]
    msg = diagnostic_array(statuses, 12_500_000_000)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 500_000_000)
    assert [s.name for s in msg.status] == ['formation/simulator', 'formation/robot3/controller']
