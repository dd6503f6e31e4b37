"""Which neighbour messages a controller trusts (core.trust): reasons, counts, intruders."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_ctrl.core.controller_core import LinkImpairment
from formation_ctrl.core.neighbours import BUFFER_STEPS, NeighbourBuffer, NeighbourPolicy, Trigger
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

W = BUFFER_STEPS


def check(trust: NeighbourTrust, **fields: float) -> str | None:
    """``trust.check`` of a message on robot 1's topic at own step 100; fields override a
    trusted one (robot 1, run 0, step 100, finite errors)."""
    msg = {'robot_id': 1, 'run_id': 0, 'step': 100, 'ex': 0.5, 'ey': -0.5, 'theta_e': 0.1}
    msg.update(fields)
    return trust.check(
        1,
        100,
        int(msg['robot_id']),
        int(msg['run_id']),
        int(msg['step']),
        msg['ex'],
        msg['ey'],
        msg['theta_e'],
    )


@pytest.mark.parametrize(
    ('own_run', 'fields'),
    [
        (0, {}),
        (0, {'run_id': 7}),
        (7, {'run_id': 0}),
        (7, {'run_id': 7}),
        (0, {'step': 100 - W}),
        (0, {'step': 100 + W}),
        (0, {'ex': 1e308, 'ey': -1e308, 'theta_e': 1e308}),
    ],
)
def test_a_message_of_the_topics_robot_and_run_with_finite_values_in_the_window_is_trusted(
    own_run, fields
):
    trust = NeighbourTrust(own_run)
    assert check(trust, **fields) is None
    assert (trust.rejected, trust.stray, trust.counts) == (0, 0, {})


@pytest.mark.parametrize(
    ('fields', 'reason'),
    [
        ({'robot_id': 3}, ROBOT_ID),
        ({'robot_id': 3, 'ex': math.nan, 'run_id': 9}, ROBOT_ID),
        ({'run_id': 9}, RUN_ID),
        ({'run_id': 9, 'ex': math.nan}, RUN_ID),
        ({'ex': math.nan}, NON_FINITE),
        ({'ey': math.inf}, NON_FINITE),
        ({'theta_e': -math.inf}, NON_FINITE),
        ({'ex': math.nan, 'step': 10**9}, NON_FINITE),
        ({'step': 100 - W - 1}, OLD_STEP),
        ({'step': 0}, OLD_STEP),
        ({'step': 100 + W + 1}, STEP),
        ({'step': 10**9}, STEP),
        ({'step': 2**64 - 1}, STEP),
    ],
)
def test_an_untrusted_message_is_dropped_for_its_first_failed_check(fields, reason):
    trust = NeighbourTrust(7)
    assert check(trust, **fields) == reason
    assert trust.counts == {(1, reason): 1}
    assert trust.count(1, reason) == 1 and trust.count(3, reason) == 0
    totals = {RUN_ID: (0, 1), OLD_STEP: (0, 0)}.get(reason, (1, 0))
    assert (trust.rejected, trust.stray) == totals


def test_counts_add_up_per_neighbour_and_reason_and_strays_are_counted_apart():
    trust = NeighbourTrust(5)
    for _ in range(3):
        trust.check(1, 0, 3, 5, 0, 0.0, 0.0, 0.0)
    trust.check(3, 0, 3, 6, 0, 0.0, 0.0, 0.0)
    trust.check(3, 0, 3, 5, 0, math.nan, 0.0, 0.0)
    assert trust.count_stray() == 2
    assert trust.counts == {(1, ROBOT_ID): 3, (3, RUN_ID): 1, (3, NON_FINITE): 1, (0, RUN_ID): 1}
    assert (trust.rejected, trust.stray) == (4, 2)


def test_malformed_bytes_and_reasons_found_elsewhere_count_as_rejected():
    trust = NeighbourTrust()
    assert trust.malformed(3) == MALFORMED and trust.reject(0, NON_FINITE) == NON_FINITE
    assert trust.counts == {(3, MALFORMED): 1, (0, NON_FINITE): 1}
    assert (trust.rejected, trust.stray) == (2, 0)
    assert REASONS == (MALFORMED, ROBOT_ID, RUN_ID, NON_FINITE, STEP, OLD_STEP)


@pytest.mark.parametrize(
    ('own', 'other', 'same'),
    [(0, 0, True), (0, 5, True), (5, 0, True), (5, 5, True), (5, 6, False)],
)
def test_run_id_zero_matches_any_run(own, other, same):
    assert same_run(own, other) is same


def test_a_burst_of_far_future_steps_no_longer_evicts_the_step_lockstep_waits_for():
    """Before: the buffer kept the newest 64 steps, so 200 messages of steps 10**9.. pushed out
    step 5 and lockstep waited forever. Now they are dropped, and a buffer of KEPT_STEPS keeps
    every step inside the window even when the window is full."""
    trust = NeighbourTrust()
    buf = NeighbourBuffer(2, (1,), LinkImpairment(), NeighbourPolicy(True), KEPT_STEPS)

    def offer(step: int) -> None:
        if trust.check(1, 5, 1, 0, step, 0.0, 0.0, 0.0) is None:
            buf.receive(1, step, 0.0, np.array((float(step), 0.0)))

    offer(5)
    for n in range(200):
        offer(10**9 + n)
    for step in range(5 - W, 5 + W + 1):
        offer(step)
    selection = buf.select(5, 0.025, Trigger.OWN_SAMPLE)
    assert selection.errors is not None and float(selection.errors[1][0]) == 5.0
    assert trust.count(1, STEP) == 200


def test_the_same_burst_evicts_the_waited_for_step_from_an_unguarded_64_step_buffer():
    buf = NeighbourBuffer(2, (1,), LinkImpairment(), NeighbourPolicy(True), BUFFER_STEPS)
    buf.receive(1, 5, 0.0, np.zeros(2))
    for n in range(200):
        buf.receive(1, 10**9 + n, 0.0, np.zeros(2))
    assert buf.select(5, 0.025, Trigger.OWN_SAMPLE).errors is None


def test_publishers_other_than_the_expected_node_are_intruders_in_order():
    found = [
        Endpoint('/robot1', 'controller', '01'),
        Endpoint('/', 'forger', '02'),
        Endpoint('/robot1', 'forger', '03'),
        Endpoint('/fleet/robot1', 'controller', '04'),
    ]
    assert intruders(found, '/robot1/controller') == (found[1], found[2], found[3])
    assert [e.node for e in intruders(found, '/fleet/robot1/controller')] == [
        '/robot1/controller',
        '/forger',
        '/robot1/forger',
    ]


def test_a_throttled_report_goes_out_once_per_period_per_key():
    throttle = LogThrottle(5.0)
    due = [throttle.due('a', t) for t in (0.0, 1.0, 4.9, 5.0, 9.9, 10.0)]
    assert due == [True, False, False, True, False, True]
    assert throttle.due('b', 1.0)


@pytest.mark.parametrize(
    ('fields', 'level', 'text'),
    [
        ({}, 0, 'OK'),
        ({'filtered_steps': 40}, 0, 'OK'),
        ({'rejected_messages': 3}, 1, '3 neighbour messages rejected, 0 of another run ignored'),
        ({'stray_messages': 2}, 1, '0 neighbour messages rejected, 2 of another run ignored'),
        ({'fallback_steps': 4}, 1, 'safety filter braked at 4 of 50 steps'),
    ],
)
def test_a_controller_window_with_dropped_messages_or_a_safety_fallback_is_a_warning(
    fields, level, text
):
    from formation_ctrl.ros.diagnostics import ControllerHealth, controller_status

    health = ControllerHealth(2, 1.0, 50, 1.0, 0.0, (1, 3), **fields)
    status = controller_status(health)
    assert (status.level, status.message) == (bytes([level]), text)
    values = {kv.key: kv.value for kv in status.values}
    for key in ('rejected_messages', 'stray_messages', 'filtered_steps', 'fallback_steps'):
        assert values[key] == str(fields.get(key, 0))


def test_a_publisher_whose_node_the_graph_does_not_know_yet_is_judged_later():
    unknown = Endpoint('_NODE_NAMESPACE_UNKNOWN_', '_NODE_NAME_UNKNOWN_', '01ab')
    forger = Endpoint('/', 'forger', '02cd')
    own = Endpoint('/robot1', 'controller', '03ef')
    assert intruders([unknown, own], '/robot1/controller') == ()
    assert intruders([unknown, forger, own], '/robot1/controller') == (forger,)
