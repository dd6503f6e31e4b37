"""The stack fuzzer (tests/fuzz/test_stack_fuzz.py): random /perturb requests and forged
neighbour messages while a lockstep run goes on, every choice from one seeded generator.

usage: fuzz_stack_peer.py SCENARIO SEED RUN_ID STEPS OUT_JSON LISTENERS [KINDS]
  Node ``/fuzz_peer``, for the robots of the scenario file SCENARIO. It follows the run
  through /robot1/odom (its progress ``k``: the newest step seen) and from step 5 (once its
  publisher on robot j's topic has matched LISTENERS[j - 1] subscriptions, a comma-separated
  count per robot: forged messages must reach every listener) until ``STEPS - 60``, every
  10 ms:

  * sends a batch of forged messages on the robots' ``robot{j}/tracking_error`` topics (with
    the stack's QoS: the controllers' transient-local subscriptions match no volatile writer;
    KINDS, comma-separated, default all of :data:`FORGERIES`), each of which the controllers'
    trust checks (formation_ctrl.core.trust) must drop: another robot's id, another run's id,
    a non-finite value, a step far in the future or (from step 100) far in the past, random
    fields behind a valid header and frame id (the robot id never j), random bytes of a
    TrackingError's size;
  * with probability 1/4, a /perturb request: valid (one of the robots, |dx|, |dy| <= 1.5 m,
    |dtheta| <= HEADING_KICK; or dx or dy at the limit of formation_ctrl.core.perturbation,
    1000 m) or not (ids 0, one past the last, 99, 2^32 - 1; NaN or infinite fields; just
    beyond the limit; 1e300), with the answer it must get.

  It stops early when no odometry came for 15 s (the run stopped short). Then it waits for
  every reply (30 s) and for every forged message to be acknowledged, and writes OUT_JSON:
  ``requests`` (each with the request, ``expected``, the reply or null), ``forged`` (topic ->
  kind -> count) and ``counts`` (with ``matched``: the subscriptions each forging publisher
  had matched when forging began); prints the counts; exits 0.
"""

from __future__ import annotations

import json
import math
import random
import struct
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import rclpy
from nav_msgs.msg import Odometry
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import serialize_message

from formation_ctrl.core.perturbation import (
    MAX_SHIFT,
    MAX_TURN,
    PerturbationRangeError,
    check_displacement,
    check_robot_id,
)
from formation_ctrl.core.scenario import Scenario, load_scenario
from formation_ctrl.ros import interfaces as ifc
from formation_ctrl.ros.qos import profile
from formation_msgs.msg import TrackingError
from formation_msgs.srv import Perturb

START, STOP_BEFORE, FAR_PAST_FROM = 5, 60, 100
#: Steps of the trusted window (core.trust: 64) and a margin.
PAST_MARGIN = 80
TICK = 0.01
#: The run counts as stopped short after this long without odometry [s].
STALL = 15.0
BATCH = 8
REQUEST_CHANCE = 0.25
MAX_U32 = 2**32 - 1
MAX_U64 = 2**64 - 1
#: Valid heading kicks are small (0.5 rad each, rarely more than one per step): the range rule
#: (core.perturbation) allows 3 rad per robot and step in total, which the simulator enforces
#: across requests, so the expected replies here stay those of check_displacement alone.
HEADING_KICK = 0.5
FORGERIES = (
    'robot_id',
    'run_id',
    'non_finite',
    'future_step',
    'past_step',
    'random_fields',
    'random_bytes',
)


def expected_success(
    robots: tuple[int, ...], robot_id: int, dx: float, dy: float, dtheta: float
) -> bool:
    """Whether the simulator must accept the request (the range rule, then a known robot)."""
    try:
        check_displacement(check_robot_id(robot_id), dx, dy, dtheta)
    except PerturbationRangeError:
        return False
    return robot_id in robots


class Fuzzer:
    def __init__(
        self,
        scenario: Scenario,
        seed: int,
        run_id: int,
        steps: int,
        listeners: tuple[int, ...],
        kinds: tuple[str, ...],
    ) -> None:
        self.robots, self.period_ns = scenario.robot_ids, scenario.period_ns
        self.rng = random.Random(seed)
        self.listeners = dict(zip(self.robots, listeners, strict=True))
        self.run_id, self.steps, self.kinds = run_id, steps, kinds
        self.node = rclpy.create_node('fuzz_peer')
        self.k = -1
        self.last_odom = time.monotonic()
        self.node.create_subscription(
            Odometry, '/robot1/odom', self.odom_callback, profile(ifc.ODOM), raw=True
        )
        self.pubs = {
            j: self.node.create_publisher(
                TrackingError, f'/robot{j}/tracking_error', profile(ifc.TRACKING_ERROR)
            )
            for j in self.robots
        }
        self.client = self.node.create_client(Perturb, '/perturb')
        self.requests: list[dict[str, Any]] = []
        self.forged: dict[str, Counter[str]] = {
            f'/robot{j}/tracking_error': Counter() for j in self.robots
        }
        self.sending = True
        #: Subscriptions each forging publisher had matched when forging began.
        self.matched: dict[str, int] = {}
        self.node.create_timer(TICK, self.tick_callback)
        probe = self.error(1, step=0)
        probe.robot_id = 0xA1B2C3D4
        data = serialize_message(probe)
        self.size = len(data)
        self.id_at = data.index(struct.pack('<I', 0xA1B2C3D4))

    def odom_callback(self, data: bytes) -> None:
        self.k += 1
        self.last_odom = time.monotonic()

    def stalled(self) -> bool:
        """Whether the run stopped short (no odometry for STALL s since the first)."""
        return self.k >= 0 and time.monotonic() - self.last_odom > STALL

    def error(self, j: int, step: int) -> TrackingError:
        msg = TrackingError()
        msg.header.frame_id = 'world'
        sec, nanosec = divmod(step * self.period_ns, 10**9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec % 2**31, nanosec
        msg.robot_id, msg.run_id, msg.step = j, self.run_id, step
        msg.ex, msg.ey = self.rng.uniform(-5, 5), self.rng.uniform(-5, 5)
        msg.theta_e = self.rng.uniform(-math.pi, math.pi)
        return msg

    def forge(self, j: int, kind: str) -> bytes:
        rng, k = self.rng, self.k
        msg = self.error(j, step=k)
        if kind == 'robot_id':
            msg.robot_id = rng.choice([0, *(i for i in self.robots if i != j), j + 3, MAX_U32])
        elif kind == 'run_id':
            msg.run_id = rng.choice([x for x in (1, self.run_id + 1, MAX_U32) if x != self.run_id])
        elif kind == 'non_finite':
            setattr(
                msg,
                rng.choice(['ex', 'ey', 'theta_e']),
                rng.choice([math.nan, math.inf, -math.inf]),
            )
        elif kind == 'future_step':
            msg.step = rng.choice([self.steps + 200 + rng.randrange(10**6), 2**63, MAX_U64])
        elif kind == 'past_step':
            msg.step = rng.randrange(0, k - PAST_MARGIN + 1)
        data = serialize_message(msg)
        if kind == 'random_fields':
            body = bytearray(data[: self.id_at] + rng.randbytes(self.size - self.id_at))
            if struct.unpack_from('<I', body, self.id_at)[0] == j:
                struct.pack_into('<I', body, self.id_at, j + 3)
            data = bytes(body)
        elif kind == 'random_bytes':
            data = rng.randbytes(self.size)
        return data

    def request(self) -> None:
        rng = self.rng
        robot, dx, dy, dtheta = rng.choice(self.robots), 0.0, 0.0, 0.0
        what = rng.choice(['valid', 'valid', 'valid', 'edge', 'robot', 'non_finite', 'huge'])
        if what == 'valid':
            dx, dy, dtheta = (
                rng.uniform(-1.5, 1.5),
                rng.uniform(-1.5, 1.5),
                rng.uniform(-HEADING_KICK, HEADING_KICK),
            )
        elif what == 'robot':
            robot, dx = rng.choice([0, max(self.robots) + 1, 99, MAX_U32]), rng.uniform(-1, 1)
        else:
            fields = [rng.uniform(-HEADING_KICK, HEADING_KICK) for _ in range(3)]
            # No heading kick at the limit (3 rad): two in one step would add up beyond it.
            field = rng.randrange(2 if what == 'edge' else 3)
            bound = MAX_TURN if field == 2 else MAX_SHIFT
            fields[field] = rng.choice(
                {
                    'edge': [bound, -bound],
                    'non_finite': [math.nan, math.inf, -math.inf],
                    'huge': [bound * (1 + 1e-12), -bound * (1 + 1e-12), -1e300, 1e308],
                }[what]
            )
            dx, dy, dtheta = fields
        entry: dict[str, Any] = {
            'kind': what,
            'robot_id': robot,
            'dx': dx,
            'dy': dy,
            'dtheta': dtheta,
            'expected': expected_success(self.robots, robot, dx, dy, dtheta),
            'sent_at_step': self.k,
            'reply': None,
        }
        self.requests.append(entry)
        future = self.client.call_async(
            Perturb.Request(robot_id=robot, dx=dx, dy=dy, dtheta=dtheta)
        )
        future.add_done_callback(lambda f, e=entry: e.update(reply=self.reply_of(f)))

    @staticmethod
    def reply_of(future: Any) -> dict[str, Any]:
        r = future.result()
        return {'success': r.success, 'message': r.message, 'time': r.time}

    def tick_callback(self) -> None:
        if not self.sending or self.k < START:
            return
        if not self.matched:
            if any(p.get_subscription_count() < self.listeners[j] for j, p in self.pubs.items()):
                return
            self.matched = {p.topic_name: p.get_subscription_count() for p in self.pubs.values()}
        if self.k >= self.steps - STOP_BEFORE:
            self.sending = False
            return
        for _ in range(BATCH):
            j = self.rng.choice(self.robots)
            kinds = [x for x in self.kinds if x != 'past_step' or self.k >= FAR_PAST_FROM]
            kind = self.rng.choice(kinds)
            self.pubs[j].publish(self.forge(j, kind))
            self.forged[f'/robot{j}/tracking_error'][kind] += 1
        if self.client.service_is_ready() and self.rng.random() < REQUEST_CHANCE:
            self.request()

    def spin_until(self, executor: Any, condition: Any, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > end:
                return False
            executor.spin_once(timeout_sec=0.05)
        return True


def main() -> int:
    scenario = load_scenario(sys.argv[1])
    seed, run_id, steps, out = int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
    listeners = tuple(int(n) for n in sys.argv[6].split(','))
    kinds = tuple(sys.argv[7].split(',')) if len(sys.argv) > 7 and sys.argv[7] else FORGERIES
    rclpy.init()
    fuzzer = Fuzzer(scenario, seed, run_id, steps, listeners, kinds)
    executor = SingleThreadedExecutor()
    executor.add_node(fuzzer.node)
    print(f'fuzz_peer: seed {seed}, run id {run_id}, kinds {",".join(kinds)}', flush=True)
    fuzzer.spin_until(executor, lambda: not fuzzer.sending or fuzzer.stalled(), 600)
    replied = fuzzer.spin_until(
        executor, lambda: all(r['reply'] is not None for r in fuzzer.requests), 30
    )
    acked = all(pub.wait_for_all_acked(Duration(seconds=10)) for pub in fuzzer.pubs.values())
    requests = fuzzer.requests
    counts = {
        'requests': len(requests),
        'expected_accepted': sum(r['expected'] for r in requests),
        'requests_by_kind': dict(Counter(r['kind'] for r in requests)),
        'accepted': sum(bool(r['reply'] and r['reply']['success']) for r in requests),
        'refused': sum(bool(r['reply'] and not r['reply']['success']) for r in requests),
        'unanswered': sum(r['reply'] is None for r in requests),
        'forged': sum(sum(c.values()) for c in fuzzer.forged.values()),
        'forged_by_kind': dict(sum(fuzzer.forged.values(), Counter())),
        'all_replied': replied,
        'all_acked': acked,
        'last_step_seen': fuzzer.k,
        'stalled': fuzzer.stalled(),
        'matched': fuzzer.matched,
    }
    Path(out).write_text(
        json.dumps(
            {
                'requests': requests,
                'forged': {t: dict(c) for t, c in fuzzer.forged.items()},
                'counts': counts,
            },
            indent=1,
        )
    )
    print(f'fuzz_peer: {json.dumps(counts)}', flush=True)
    executor.shutdown()
    fuzzer.node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    try:
        sys.exit(main())
    except KeyboardInterrupt:  # stopped by the test's teardown before the end
        sys.exit(130)
