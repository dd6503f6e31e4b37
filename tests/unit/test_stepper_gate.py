"""The simulator's start-up gate without ROS: who is waited for, start, keep waiting, give up."""

from __future__ import annotations

import pytest

from unicycle_sim.gate import (
    MATCHED_TOPIC,
    READY_TOPIC,
    RECORDER,
    CommandLink,
    Gate,
    PublisherLink,
    RecordedLink,
    StartupGate,
    wait_list,
)

S = 1_000_000_000
STACK = ['/robot1/controller', '/robot2/controller', '/virtual_center']
TIMEOUT = 120 * S


def pubs(*, matched: int = 1, subscribers: int = 1, recorder: bool = True) -> list[PublisherLink]:
    return [
        PublisherLink(topic, matched, subscribers, recorder)
        for topic in ('/clock', '/perturbations', '/robot1/odom', '/robot2/odom')
    ]


def cmds(publishers: tuple[int, int] = (1, 1)) -> list[CommandLink]:
    return [
        CommandLink(f'/robot{i}/step_cmd', f'/robot{i}/controller', n)
        for i, n in zip((1, 2), publishers, strict=True)
    ]


def test_recorder_and_ready_topic_names_are_those_of_the_stack_namespace() -> None:
    assert (RECORDER, READY_TOPIC) == ('/recorder', '/recorder/ready')
    assert MATCHED_TOPIC == '/recorder/matched'
    from formation_ctrl.recording.recorder_node import MATCHED_TOPIC as RECORDERS

    assert RECORDERS == MATCHED_TOPIC


@pytest.mark.parametrize(
    ('extra', 'stack', 'expected'),
    [
        ([''], True, STACK),
        ([], False, []),
        ([''], False, []),
        (['/recorder', ''], True, ['/recorder', *STACK]),
        (['/virtual_center', '/test_probe'], True, ['/virtual_center', '/test_probe', *STACK[:2]]),
        (['/a', '/a', '', '/b'], False, ['/a', '/b']),
    ],
)
def test_the_wait_list_is_the_named_nodes_then_the_stack_each_once(
    extra: list[str], stack: bool, expected: list[str]
) -> None:
    assert wait_list(extra, (1, 2), stack=stack) == expected


def test_a_simulator_in_a_stack_namespace_waits_for_the_stack_of_that_namespace() -> None:
    assert wait_list(['/recorder'], (1, 2), stack=True, stack_ns='/fleet_a') == [
        '/recorder',
        '/fleet_a/robot1/controller',
        '/fleet_a/robot2/controller',
        '/fleet_a/virtual_center',
    ]


def test_the_run_starts_when_every_node_is_present_and_every_link_is_matched() -> None:
    gate = StartupGate(STACK, TIMEOUT)
    decision = gate.decide(S, {*STACK, '/unicycle_sim'}, pubs(), cmds(), True)
    assert decision.action is Gate.START and decision.message == ''


def test_a_gate_that_waits_for_nobody_starts_at_once() -> None:
    decision = StartupGate([], TIMEOUT).decide(0, set(), [], [], True)
    assert decision.action is Gate.START


def test_while_a_node_is_missing_the_links_are_not_judged() -> None:
    gate = StartupGate(STACK, TIMEOUT)
    decision = gate.decide(S, {'/robot2/controller'}, pubs(matched=0), cmds((0, 0)), False)
    assert decision.action is Gate.WAIT
    assert decision.missing == ('/robot1/controller', '/virtual_center')
    assert decision.unmatched == ()


@pytest.mark.parametrize(
    ('links', 'unmatched'),
    [
        # A subscriber the graph shows but the publisher has not matched yet.
        ((pubs(matched=1, subscribers=2), cmds()), ['/clock', '/perturbations', '/robot1/odom',
                                                    '/robot2/odom']),
        ((pubs()[:2] + [PublisherLink('/robot1/odom', 0, 1)], cmds()), ['/robot1/odom']),
        # More matched than the graph shows yet is fine.
        ((pubs(matched=3, subscribers=2), cmds()), []),
        ((pubs(), cmds((0, 1))), ['/robot1/step_cmd']),
        ((pubs(), cmds((0, 0))), ['/robot1/step_cmd', '/robot2/step_cmd']),
    ],
)  # fmt: skip
def test_once_every_node_is_present_the_gate_waits_for_every_unmatched_link(
    links: tuple[list[PublisherLink], list[CommandLink]], unmatched: list[str]
) -> None:
    gate = StartupGate(STACK, TIMEOUT)
    decision = gate.decide(S, set(STACK), *links, True)
    assert decision.action is (Gate.WAIT if unmatched else Gate.START)
    assert list(decision.unmatched) == unmatched and decision.missing == ()


def test_a_command_topic_of_a_controller_not_waited_for_need_not_be_matched() -> None:
    gate = StartupGate(['/virtual_center'], TIMEOUT)
    decision = gate.decide(S, {'/virtual_center'}, pubs(), cmds((0, 0)), True)
    assert decision.action is Gate.START


@pytest.mark.parametrize(
    ('ready', 'recorder', 'unmatched'),
    [
        (False, True, [READY_TOPIC]),
        (True, False, [f'{t} (recorder)' for t in ('/clock', '/perturbations', '/robot1/odom',
                                                   '/robot2/odom')]),
        (False, False, [READY_TOPIC] + [f'{t} (recorder)' for t in ('/clock', '/perturbations',
                                                                    '/robot1/odom',
                                                                    '/robot2/odom')]),
        (True, True, []),
    ],
)  # fmt: skip
def test_a_recorder_waited_for_must_be_ready_and_subscribed_to_every_topic(
    ready: bool, recorder: bool, unmatched: list[str]
) -> None:
    gate = StartupGate(['/recorder', *STACK], TIMEOUT)
    assert gate.needs_recorder
    decision = gate.decide(S, {'/recorder', *STACK}, pubs(recorder=recorder), cmds(), ready)
    assert list(decision.unmatched) == unmatched


def test_a_recorder_not_waited_for_is_neither_required_ready_nor_subscribed() -> None:
    gate = StartupGate(STACK, TIMEOUT)
    assert not gate.needs_recorder
    assert gate.decide(S, set(STACK), pubs(recorder=False), cmds(), False).action is Gate.START


def recorded(*matched: tuple[int, int]) -> list[RecordedLink]:
    return [
        RecordedLink(f'/robot{i}/tracking_error', m, n)
        for i, (m, n) in enumerate(matched, start=1)
    ]


@pytest.mark.parametrize(
    ('links', 'unmatched'),
    [
        (None, [MATCHED_TOPIC]),
        (recorded((1, 1), (0, 1)), ['/robot2/tracking_error (recorder: 0 of 1 publishers)']),
        (recorded((0, 2), (1, 1)), ['/robot1/tracking_error (recorder: 0 of 2 publishers)']),
        (recorded((1, 1), (2, 1)), []),
        (recorded((0, 0)), []),
        ([], []),
    ],
)
def test_a_recorder_waited_for_must_have_matched_every_publisher_of_the_stack_it_records(
    links: list[RecordedLink] | None, unmatched: list[str]
) -> None:
    """A controller's tracking_error writer the recorder never matched was missing from a
    recorded run's bag altogether (fresh CI, test_real_run): the run now waits for it."""
    gate = StartupGate(['/recorder', *STACK], TIMEOUT)
    decision = gate.decide(S, {'/recorder', *STACK}, pubs(), cmds(), True, links)
    assert list(decision.unmatched) == unmatched
    assert decision.action is (Gate.WAIT if unmatched else Gate.START)


def test_the_recorded_topics_are_not_judged_without_a_recorder_or_while_a_node_is_missing() -> (
    None
):
    without = StartupGate(STACK, TIMEOUT)
    assert without.decide(S, set(STACK), pubs(), cmds(), False, None).action is Gate.START
    waiting = StartupGate(['/recorder', *STACK], TIMEOUT)
    decision = waiting.decide(S, set(STACK), pubs(), cmds(), True, recorded((0, 1)))
    assert decision.missing == ('/recorder',) and decision.unmatched == ()


def test_an_unmatched_publisher_is_named_once_not_also_for_the_recorder() -> None:
    gate = StartupGate(['/recorder'], TIMEOUT)
    links = [PublisherLink('/clock', 0, 1, False), PublisherLink('/perturbations', 1, 1, False)]
    decision = gate.decide(S, {'/recorder'}, links, [], True)
    assert decision.unmatched == ('/clock', '/perturbations (recorder)')


@pytest.mark.parametrize(('waited', 'action'), [(TIMEOUT, Gate.WAIT), (TIMEOUT + 1, Gate.GIVE_UP)])
def test_the_gate_gives_up_only_once_it_waited_longer_than_the_timeout(
    waited: int, action: Gate
) -> None:
    gate = StartupGate(STACK, TIMEOUT)
    assert gate.decide(waited, set(), pubs(), cmds(), True).action is action


@pytest.mark.parametrize(
    ('present', 'links', 'message'),
    [
        (
            {'/robot1/controller'},
            (pubs(), cmds()),
            'start-up: gave up after 121 s; not in the graph: /robot2/controller, '
            '/virtual_center; not matched yet: -',
        ),
        (
            set(STACK),
            (pubs(matched=0)[:1], cmds((1, 0))),
            'start-up: gave up after 121 s; not in the graph: -; '
            'not matched yet: /clock, /robot2/step_cmd',
        ),
    ],
)
def test_giving_up_names_the_nodes_not_in_the_graph_and_the_links_not_matched(
    present: set[str], links: tuple[list[PublisherLink], list[CommandLink]], message: str
) -> None:
    decision = StartupGate(STACK, TIMEOUT).decide(121 * S, present, *links, True)
    assert decision.action is Gate.GIVE_UP and decision.message == message
