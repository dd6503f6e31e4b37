"""The stack under fuzz: random /perturb requests and forged neighbour messages in a lockstep run.

Seeded (FORMATION_FUZZ_SEED, default below: the peer's every choice comes from it;
FORMATION_FUZZ_KINDS=robot_id,run_id,... narrows the forgeries) and time-bounded (every wait
has a generous bound). A small scenario (3 robots, 400 steps, paced so that the fuzzer acts
throughout) runs in lockstep with a run id while tests/process/peers/fuzz_stack_peer.py sends
random /perturb requests (valid, at the limits and invalid) and forged TrackingErrors on the
robots' topics (another robot's id, another run's id, non-finite values, far-future and
far-past steps, random fields, random bytes). Then:

* no node printed a traceback, and the run ended within its bound;
* every /perturb request got a reply, and the reply says what the range rule says;
* the simulator reported (/perturbations) exactly the accepted requests, in order;
* the run equals the reference simulator fed exactly those displacements at their steps, to
  1e-9 (a forged message that got through, or a request applied twice or not at all, would
  change it);
* each controller dropped exactly the forged messages on its neighbours' topics, each counted
  for its reason, and nothing else (its end-of-run line).

The counts are printed (``-s``) for the record.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from formation_ctrl.core import trust
from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import Perturbation, load_scenario
from formation_ctrl.core.timebase import step_time
from tests.process.conftest import CONFIG, PEERS, Probe, Stack
from tests.process.domains import lease_domain
from tests.process.stack_helpers import StackRecorder, run_to_end, start_stack

pytestmark = pytest.mark.process

SEED = int(os.environ.get('FORMATION_FUZZ_SEED', '20261215'))
#: The kinds of forged messages (the peer's FORGERIES; empty: all), e.g. to narrow a failure.
KINDS = os.environ.get('FORMATION_FUZZ_KINDS', '')
RUN_ID = 1 + SEED % (2**32 - 2)
#: Kobuki-class robots with the bounded law and actuator limits at 50 Hz: a closed loop that
#: stays well conditioned under a stream of kicks. (The paper's gains, up to 120 1/s at 200 Hz,
#: are near the sampled loop's stability limit: a few 0.5 m kicks in a row give 100 m errors
#: and 26 km/s commands, and the reference itself then turns a 1e-14 change of one kick into
#: 8e-8, so that rounding differences between the nodes and the reference exceed 1e-9.)
SCENARIO = CONFIG / 'kobuki_tracking_connected_bounded.yaml'
DURATION = 8.0
#: Real time: 400 steps in 8 s, for the fuzzer to act all along (even on a busy machine).
PACE = 1.0
TOLERANCE = 1e-9
#: The reason a controller counts (core.trust) for each kind of forged message.
REASON = {
    'robot_id': trust.ROBOT_ID,
    'run_id': trust.RUN_ID,
    'non_finite': trust.NON_FINITE,
    'future_step': trust.STEP,
    'past_step': trust.OLD_STEP,
    'random_fields': trust.ROBOT_ID,
    'random_bytes': trust.MALFORMED,
}
_EXCEPTION = re.compile(r'^[\w.]+(Error|Exception|Interrupt)\b')
_DROPPED = re.compile(rf'robot (\d+) ({"|".join(map(re.escape, trust.REASONS))}) (\d+)')


@pytest.fixture
def domain_id() -> Iterator[int]:
    lease = lease_domain()
    try:
        yield lease.domain_id
    finally:
        lease.release()


@pytest.fixture
def stack(tmp_path: Path, domain_id: int) -> Iterator[Stack]:
    s = Stack(tmp_path, domain_id)
    yield s
    s.stop_all()
    assert not s.survivors(), f'processes survived the test: {s.survivors()}'


@pytest.fixture
def probe(domain_id: int) -> Iterator[Probe]:
    p = Probe(domain_id)
    yield p
    p.close()


def tracebacks(stack: Stack) -> dict[str, list[str]]:
    """Process name -> the exception lines of its log, for every process that printed a
    traceback."""
    out = {}
    for name in stack.procs:
        log = stack.log(name)
        if 'Traceback' in log:
            lines = log.split('Traceback', 1)[1].splitlines()
            out[name] = list(dict.fromkeys(x for x in lines if _EXCEPTION.match(x)))
    return out


def dropped_counts(log: str) -> Counter[tuple[int, str]]:
    """``(neighbour, reason) -> count`` from a controller's end-of-run line."""
    lines = [x for x in log.splitlines() if re.match(r'controller \d+: ', x)]
    assert lines, f'no end-of-run line in\n{log[-2000:]}'
    return Counter({(int(j), r): int(n) for j, r, n in _DROPPED.findall(lines[-1])})


def test_fuzzed_requests_and_forged_messages_leave_exactly_the_reference_run(
    stack, probe, tmp_path
):
    scenario = dataclasses.replace(load_scenario(SCENARIO), perturbations=())
    steps = round(DURATION * scenario.control_rate)
    out = tmp_path / 'fuzz.json'
    # On robot j's topic: every controller that has j as a neighbour, and the probe.
    listeners = [
        1 + sum(j in {c.neighbour for c in scenario.couplings(i)} for i in scenario.robot_ids)
        for j in scenario.robot_ids
    ]
    recorder = StackRecorder(probe, scenario.robot_ids, lockstep=True)
    stack.python(
        'fuzz_peer',
        PEERS / 'fuzz_stack_peer.py',
        *(str(x) for x in (SCENARIO, SEED, RUN_ID, steps, out)),
        ','.join(map(str, listeners)),
        KINDS,
    )
    start_stack(
        stack,
        SCENARIO,
        scenario,
        lockstep=True,
        duration=DURATION,
        rate=PACE,
        wait_for=('/test_probe', '/fuzz_peer'),
        run_id=RUN_ID,
    )
    code = run_to_end(stack, probe, 300, recorder, None)
    crashed = tracebacks(stack)
    assert not crashed, f'tracebacks: {crashed}\n{stack.logs()}'
    assert code == 0, stack.logs()
    run_to_end(stack, probe, 10, recorder, steps + 1)
    assert stack.wait('fuzz_peer', 120) == 0, stack.log('fuzz_peer')
    for i in scenario.robot_ids:  # the end-of-run lines with the drop counts
        stack.signal(f'controller{i}', signal.SIGINT)
        stack.wait(f'controller{i}', 60)
    stack.signal('virtual_center', signal.SIGINT)
    stack.wait('virtual_center', 60)
    result = json.loads(out.read_text())
    requests, forged, counts = result['requests'], result['forged'], result['counts']
    print(f'\nstack fuzz, seed {SEED}, run id {RUN_ID}: {json.dumps(counts)}')

    crashed = tracebacks(stack)
    assert not crashed, f'tracebacks: {crashed}\n{stack.logs()}'

    assert counts['requests'] >= 10 and counts['forged'] >= 300, counts
    assert [r for r in requests if r['reply'] is None] == [], 'requests without a reply'
    wrong = [r for r in requests if r['reply']['success'] != r['expected']]
    assert wrong == [], f'{len(wrong)} replies say what the range rule does not'

    accepted = [r for r in requests if r['reply']['success']]
    events = recorder.messages('/perturbations')
    assert [(e.robot_id, e.dx, e.dy, e.dtheta, e.source) for e in events] == [
        (r['robot_id'], r['dx'], r['dy'], r['dtheta'], 'service') for r in accepted
    ], 'the displacements applied are not the requests accepted, in order'
    for event, r in zip(events, accepted, strict=True):
        assert r['reply']['time'] == pytest.approx(step_time(event.step, scenario.period_ns))

    applied = tuple(
        Perturbation(step_time(e.step, scenario.period_ns), e.robot_id, e.dx, e.dy, e.dtheta)
        for e in events
    )
    fed = dataclasses.replace(scenario, perturbations=applied)
    by_step = fed.perturbation_steps()
    assert sorted(by_step) == sorted({e.step for e in events})
    reference = simulate_sampled(fed, t_end=DURATION)
    worst = 0.0
    for col, i in enumerate(scenario.robot_ids):
        _, poses = recorder.poses(i)
        assert len(poses) == len(reference.t), f'robot {i}: {len(poses)} states'
        difference = poses - reference.poses[:, :, col]
        # Odometry carries the heading as a quaternion: compared modulo a turn.
        difference[:, 2] = np.angle(np.exp(1j * difference[:, 2]))
        deviation = np.max(np.abs(difference), axis=0)
        worst = max(worst, float(np.max(deviation)))
        assert np.all(deviation < TOLERANCE), (
            f'robot {i}: largest x, y, heading deviation {deviation}'
        )
    print(f'largest pose deviation from the reference: {worst:.3g}')

    for j, n in zip(scenario.robot_ids, listeners, strict=True):
        assert counts['matched'][f'/robot{j}/tracking_error'] >= n, counts['matched']
    for i in scenario.robot_ids:
        expected: Counter[tuple[int, str]] = Counter()
        for j in {c.neighbour for c in scenario.couplings(i)}:
            for kind, n in forged[f'/robot{j}/tracking_error'].items():
                expected[(j, REASON[kind])] += n
        assert dropped_counts(stack.log(f'controller{i}')) == expected, f'controller {i}'
