"""The stack spread over several hosts: network namespaces joined by veth pairs.

Each "host" is a network namespace with one veth interface on a private subnet, plugged into a
bridge in a further namespace (the switch); nothing is added to the machine's own interfaces,
and every namespace is removed at the end of the test, failed or not. The simulator, the
virtual centre and the recorder run on one host, robots 1 and 2 (one process) on a second,
robot 3 on a third. The nodes find each other by static peers (``--discovery static:...``:
unicast to the hosts' addresses, no multicast) and talk over UDP only
(``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: the namespaces share /dev/shm, so Fast DDS's
shared-memory transport would otherwise bypass the links).

* lockstep: the paper case run across the hosts equals the sampled reference to 1e-9;
* real time (a generated 3-robot path at 50 Hz whose gains leave the period a wide margin,
  so that the deadline misses of a busy machine do not matter; the paper case at 200 Hz has
  little margin): robot 3's host loses its link for 2 s (``ip link set eth0 down``): its neighbour
  (robot 2) leaves it out (stale), the simulator stops robot 3 after cmd_timeout; with the
  link back, robot 3 moves again, robot 2 hears it again and the formation recovers.

Needs root (CAP_NET_ADMIN) and iproute2; otherwise every test here is skipped, saying why.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message

from formation_ctrl.core.generate import GenerateSpec, GraphSpec, TrajectorySpec, generate
from formation_ctrl.core.reference import simulate_sampled
from formation_ctrl.core.scenario import load_scenario
from formation_ctrl.launch.spec import ProcessSpec, StackSpec, processes
from formation_ctrl.recording.reader import open_bag, read_messages
from formation_msgs.msg import TrackingError

from .conftest import CONFIG, Stack, wait_until

POSE_TOLERANCE = 1e-9
PAPER = CONFIG / 'paper_tracking_connected.yaml'
#: The hosts and what runs on each (process names of the launcher's description, K = 2).
PLACEMENT = {
    'recorder': 'sim',
    'virtual_center': 'sim',
    'sim': 'sim',
    'controllers1-2': 'a',
    'controller3': 'b',
}
HOSTS = ('sim', 'a', 'b')
SUBNET = '10.77.0'
IP = shutil.which('ip')
_counter = itertools.count()


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    assert IP is not None
    return subprocess.run([IP, *args], capture_output=True, text=True, timeout=30, check=False)


def _cannot_make_namespaces() -> str | None:
    """Why network namespaces cannot be made here (None: they can)."""
    if IP is None:
        return 'iproute2 (ip) is not installed'
    if os.geteuid() != 0:
        return 'needs root (CAP_NET_ADMIN) to create network namespaces and veth pairs'
    probe = f'fcprobe{os.getpid()}'
    made = _run('netns', 'add', probe)
    if made.returncode != 0:
        return f'ip netns add failed: {made.stderr.strip()}'
    bridge = _run('-n', probe, 'link', 'add', 'br0', 'type', 'bridge')
    _run('netns', 'del', probe)
    if bridge.returncode != 0:
        return f'no bridge device in a network namespace: {bridge.stderr.strip()}'
    return None


class Hosts:
    """Network namespaces ``<prefix>-<host>`` on a bridge in ``<prefix>-sw``."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix
        self.made: list[str] = []

    def ns(self, host: str) -> str:
        return f'{self.prefix}-{host}'

    def address(self, host: str) -> str:
        return f'{SUBNET}.{HOSTS.index(host) + 1}'

    def _must(self, *args: str) -> None:
        done = _run(*args)
        if done.returncode != 0:
            raise RuntimeError(f'ip {" ".join(args)}: {done.stderr.strip()}')

    def create(self) -> None:
        switch = self.ns('sw')
        for name in (switch, *(self.ns(h) for h in HOSTS)):
            self._must('netns', 'add', name)
            self.made.append(name)
            self._must('-n', name, 'link', 'set', 'lo', 'up')
        self._must('-n', switch, 'link', 'add', 'br0', 'type', 'bridge')
        self._must('-n', switch, 'link', 'set', 'br0', 'up')
        for k, host in enumerate(HOSTS):
            port = f'p{k}'
            self._must(
                '-n', switch, 'link', 'add', port, 'type', 'veth',
                'peer', 'name', 'eth0', 'netns', self.ns(host),
            )  # fmt: skip
            self._must('-n', switch, 'link', 'set', port, 'master', 'br0')
            self._must('-n', switch, 'link', 'set', port, 'up')
            self._must(
                '-n', self.ns(host), 'addr', 'add', f'{self.address(host)}/24', 'dev', 'eth0'
            )
            self.link(host, up=True)

    def link(self, host: str, *, up: bool) -> None:
        self._must('-n', self.ns(host), 'link', 'set', 'eth0', 'up' if up else 'down')

    def sent_bytes(self, host: str) -> int:
        """Bytes ``host`` has sent on its link so far."""
        done = _run('-n', self.ns(host), '-s', '-j', 'link', 'show', 'eth0')
        return int(json.loads(done.stdout)[0]['stats64']['tx']['bytes'])

    def remove(self) -> list[str]:
        """Delete every namespace made; the names that could not be deleted."""
        left = [name for name in reversed(self.made) if _run('netns', 'del', name).returncode]
        self.made = left
        return left

    def place(self, spec: StackSpec) -> list[ProcessSpec]:
        """The processes of ``spec``, each run inside its host's namespace over UDP only."""
        assert IP is not None
        out = []
        for proc in processes(spec):
            host = PLACEMENT[proc.name]
            out.append(
                dataclasses.replace(
                    proc,
                    argv=(IP, 'netns', 'exec', self.ns(host), *proc.argv),
                    env=(*proc.env, ('FASTDDS_BUILTIN_TRANSPORTS', 'UDPv4')),
                )
            )
        return out


@pytest.fixture
def hosts(stack: Stack) -> Iterator[Hosts]:
    """Three hosts on a switch; at teardown every process is stopped, then the namespaces go."""
    reason = _cannot_make_namespaces()
    if reason:
        pytest.skip(f'network namespaces unavailable: {reason}')
    made = Hosts(f'fc{os.getpid() % 100_000}{next(_counter)}')
    try:
        made.create()
        yield made
    finally:
        stack.stop_all()
        left = made.remove()
        assert not left, f'network namespaces left behind: {left}'


def spread_spec(
    hosts: Hosts, tmp_path: Path, scenario: Path = PAPER, **options: object
) -> StackSpec:
    peers = ','.join(hosts.address(h) for h in HOSTS)
    return StackSpec.create(
        scenario,
        record=True,
        bag=tmp_path / 'bag',
        logs=tmp_path,
        summary=tmp_path / 'summary.json',
        robots_per_process=2,
        discovery=f'static:{peers}',
        **options,  # type: ignore[arg-type]
    )


def finish(stack: Stack, timeout: float) -> None:
    """Wait for the simulator to end the run, then stop the recorder (it closes the bag)."""
    assert stack.wait('sim', timeout) == 0, stack.logs()
    stack.signal('recorder', signal.SIGINT)
    assert stack.wait('recorder', 60) == 0, stack.log('recorder')


def recorded(bag: Path, topic: str, msg_type: type) -> list:
    return [deserialize_message(m.data, msg_type) for m in read_messages(open_bag(bag), [topic])]


def poses(bag: Path, i: int) -> np.ndarray:
    """Robot i's poses ``(K, 3)`` from its recorded odometry (heading unwrapped)."""
    msgs = recorded(bag, f'/robot{i}/odom', Odometry)
    xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in msgs])
    yaw = np.unwrap(
        [2 * np.arctan2(m.pose.pose.orientation.z, m.pose.pose.orientation.w) for m in msgs]
    )
    return np.column_stack((xy, yaw))


def test_a_lockstep_run_across_three_hosts_equals_the_reference(hosts, stack, tmp_path):
    duration = 8.0
    spec = spread_spec(hosts, tmp_path, lockstep=True, duration=duration)
    stack.launch(hosts.place(spec))
    finish(stack, 300)
    for host in HOSTS:  # the data went over the links (1601 steps of messages each way)
        assert hosts.sent_bytes(host) > 200_000, host
    scenario = load_scenario(PAPER)
    reference = simulate_sampled(scenario, t_end=duration)
    for col, i in enumerate(scenario.robot_ids):
        got = poses(tmp_path / 'bag', i)
        assert got.shape == reference.poses[:, :, col].shape, f'robot {i}: {got.shape}'
        deviation = np.max(np.abs(got - reference.poses[:, :, col]))
        assert deviation < POSE_TOLERANCE, f'robot {i}: largest pose deviation {deviation:.3g}'
        errors = recorded(tmp_path / 'bag', f'/robot{i}/tracking_error', TrackingError)
        e = np.array([(m.ex, m.ey) for m in errors])
        assert np.max(np.abs(e - reference.errors[:, :, col])) < POSE_TOLERANCE


_PROGRESS = re.compile(r'progress: t = ([0-9.]+) /')


def sim_time(stack: Stack) -> float:
    """The simulator's latest progress line's sim time [s] (0 before the first)."""
    found = _PROGRESS.findall(stack.log('sim'))
    return float(found[-1]) if found else 0.0


def wait_while_running(condition, timeout: float, what: str, stack: Stack) -> None:
    """Poll ``condition()`` (log files of the stack) until true; fail naming ``what``, at once
    if the simulator ended."""

    def between() -> None:
        if stack.procs['sim'].poll() is not None:
            raise AssertionError(f'the simulator ended while waiting for {what}\n{stack.logs()}')
        time.sleep(0.1)

    wait_until(condition, timeout, what, between, lambda: f'\n{stack.logs()}')


def robust_path_scenario(folder: Path, duration: float) -> Path:
    """Three robots on a path graph at 50 Hz, the period at most 0.3 x the sampled-data bound."""
    spec = GenerateSpec(
        robots=3,
        duration=duration,
        graph=GraphSpec('path'),
        trajectory=TrajectorySpec('line'),
        period_margin=0.3,
        name='path_3_robust',
    )
    path = folder / 'path_3.yaml'
    path.write_text(generate(spec, str(path)).text)
    return path


def test_a_host_cut_off_for_2_s_is_dropped_stopped_and_then_rejoins(hosts, stack, tmp_path):
    duration, cut_at, cut_for = 16.0, 4.0, 2.0
    spec = spread_spec(
        hosts,
        tmp_path,
        robust_path_scenario(tmp_path, duration),
        duration=duration,
        params=['sim:progress_period:=0.25', 'sim:cmd_timeout:=0.5'],
    )
    stack.launch(hosts.place(spec))
    wait_while_running(lambda: sim_time(stack) >= cut_at, 120, f'sim time {cut_at} s', stack)
    hosts.link('b', up=False)
    cut = time.monotonic()
    dropped = 'neighbour 3: no tracking error for more than'
    wait_while_running(
        lambda: dropped in stack.log('controllers1-2'), 10, 'robot 2 to drop robot 3', stack
    )
    stopped = 'robot 3: no command for 0.5 s, stopped (cmd_timeout)'
    wait_while_running(
        lambda: stopped in stack.log('sim'), 10, 'the simulator to stop robot 3', stack
    )
    time.sleep(max(0.0, cut_for - (time.monotonic() - cut)))  # the cut lasts 2 s
    hosts.link('b', up=True)
    wait_while_running(
        lambda: 'robot 3: commands again, moving' in stack.log('sim'),
        20,
        'robot 3 to move again',
        stack,
    )
    wait_while_running(
        lambda: 'neighbour 3 is back' in stack.log('controllers1-2'),
        20,
        'robot 2 to hear robot 3 again',
        stack,
    )
    assert 'robot 1: no command' not in stack.log('sim')  # only the cut host's robot stopped
    finish(stack, 120)
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['stopped_robots'] == [3] and summary['exit_code'] == 0

    # Nothing of robot 3 reached the recorder's host while it was cut off (reliable topics
    # resume only after the writer's next heartbeat, up to 3 s later), and it came back far
    # from its reference, which had moved on while it stood still.
    errors = recorded(tmp_path / 'bag', '/robot3/tracking_error', TrackingError)
    t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in errors])
    gap = int(np.argmax(np.diff(t)))
    assert t[gap] >= cut_at - 1.0 and t[gap + 1] - t[gap] >= cut_for - 0.5, (t[gap], t[gap + 1])
    assert np.hypot(errors[gap + 1].ex, errors[gap + 1].ey) > 0.1
    for i in (1, 2, 3):
        msgs = recorded(tmp_path / 'bag', f'/robot{i}/tracking_error', TrackingError)
        tail = [np.hypot(m.ex, m.ey) for m in msgs if m.header.stamp.sec >= duration - 2.0]
        assert tail and max(tail) < 0.02, (
            f'robot {i}: |e| = {max(tail or [np.inf]):.3g} m at the end'
        )


def test_without_the_privileges_the_namespace_tests_skip_saying_why(monkeypatch):
    monkeypatch.setattr(os, 'geteuid', lambda: 1000)
    assert _cannot_make_namespaces() == (
        'needs root (CAP_NET_ADMIN) to create network namespaces and veth pairs'
    )
