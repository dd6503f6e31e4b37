"""Fixtures for process-level tests: real ROS 2 processes on a private domain, always cleaned up.

Every test gets its own ROS_DOMAIN_ID, held exclusively for the test's duration across every
process on the machine (tests/process/domains.py: concurrent sessions never share one),
LOCALHOST discovery, a `stack` that starts processes in their own process groups and stops
them at teardown (SIGINT, then SIGKILL after a grace period, then a check that none
survived), and a `probe`: an rclpy node in the test process that waits on topics and
services, never on fixed sleeps.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from functools import partial
from pathlib import Path
from typing import Any

import pytest

from formation_ctrl.launch.groups import group_alive, spawn, stop_groups
from formation_ctrl.launch.spec import ProcessSpec

from .domains import DomainLease, lease_domain

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = ROOT / 'scripts'
CONFIG = ROOT / 'config'
PEERS = Path(__file__).resolve().parent / 'peers'

#: Leases of :func:`_domain_id`, held until this process exits.
_held: list[DomainLease] = []


def _domain_id() -> int:
    """A ROS domain id nobody else on this machine holds, held until this process exits (for
    fixtures wider than a test; a test's own is the ``domain_id`` fixture) [-]."""
    lease = lease_domain()
    _held.append(lease)
    return lease.domain_id


#: How long one wait of :func:`wait_until` between two looks at its predicate lasts [s].
POLL = 0.05


def wait_until(
    predicate: Callable[[], Any],
    timeout: float,
    what: str,
    between: Callable[[], object] | None = None,
    details: Callable[[], str] = str,
) -> Any:
    """Call ``predicate()`` until it is truthy and return its value, running ``between()``
    (default: sleep :data:`POLL` s; a probe spins, a client reads) after each falsy look; fail
    naming ``what`` (and ``details()``) after ``timeout`` [s]. ``between`` may raise to give
    up early."""
    end = time.monotonic() + timeout
    while not (value := predicate()):
        if time.monotonic() > end:
            raise AssertionError(f'timed out after {timeout} s waiting for {what}{details()}')
        (between or _sleep)()
    return value


def _sleep() -> None:
    time.sleep(POLL)


#: Runs of a failed process test after the first (pytest-rerunfailures). Real processes on one
#: machine meet DDS discovery races now and then (an endpoint matched seconds late, a reply
#: lost right after discovery); a test that fails twice fails. test.sh lists every rerun.
PROCESS_RERUNS = 1


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    here = Path(__file__).resolve().parent
    for item in items:
        if here in Path(str(item.fspath)).resolve().parents:
            item.add_marker(pytest.mark.process)
            item.add_marker(pytest.mark.flaky(reruns=PROCESS_RERUNS))


class Stack:
    """Processes of one test, each in its own process group, with logs under tmp_path.

    Process groups, the stop (SIGINT, then SIGKILL after a grace period) and the survivor
    check are the launcher's (formation_ctrl.launch.groups).
    """

    def __init__(self, tmp_path: Path, domain_id: int) -> None:
        self.tmp_path = tmp_path
        self.domain_id = domain_id
        self.env = dict(os.environ)
        self.env.update(
            ROS_DOMAIN_ID=str(domain_id),
            ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
            PYTHONUNBUFFERED='1',
        )
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    def launch(self, processes: Iterable[ProcessSpec]) -> None:
        """Start processes of a stack description (formation_ctrl.launch.spec.processes) in
        their order; each one's output goes to `<tmp_path>/<name>.log`."""
        for process in processes:
            log = self.tmp_path / f'{process.name}.log'
            self.procs[process.name] = spawn(
                dataclasses.replace(process, log=log), env=self.env, cwd=ROOT
            )

    def start(self, name: str, argv: list[str], **env: str) -> subprocess.Popen[bytes]:
        """Start `argv` as process `name`; its output goes to `<tmp_path>/<name>.log`."""
        self.launch([ProcessSpec(name, name, tuple(argv), tuple(env.items()))])
        return self.procs[name]

    def python(self, name: str, script: Path | str, *args: str, **env: str) -> Any:
        return self.start(name, [sys.executable, str(script), *args], **env)

    def log(self, name: str) -> str:
        return (self.tmp_path / f'{name}.log').read_text(errors='replace')

    def logs(self) -> str:
        return '\n'.join(f'--- {n} ---\n{self.log(n)[-3000:]}' for n in self.procs)

    def wait(self, name: str, timeout: float) -> int:
        """Wait for process `name` to exit; return its exit code."""
        try:
            return self.procs[name].wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f'{name} did not exit within {timeout} s\n{self.logs()}'
            ) from None

    def signal(self, name: str, sig: int) -> None:
        os.killpg(self.procs[name].pid, sig)

    def stop_all(self, grace: float = 10.0) -> list[str]:
        """Stop every process group; return the names of groups that needed SIGKILL."""
        return stop_groups(self.procs, grace)

    def survivors(self) -> list[str]:
        return [name for name, proc in self.procs.items() if group_alive(proc.pid)]


@pytest.fixture
def domain_id() -> Iterator[int]:
    """This test's ROS domain id, exclusively its own until its teardown [-]."""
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


class Probe:
    """An rclpy node in the test process, on the test's domain."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('test_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.subscriptions: dict[str, Any] = {}

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def wait_for(self, predicate: Callable[[], Any], timeout: float, what: str) -> Any:
        """Spin until `predicate()` is truthy and return its value; fail naming `what`."""
        return wait_until(
            predicate, timeout, what, partial(self.executor.spin_once, timeout_sec=POLL)
        )

    def collect(
        self,
        msg_type: Any,
        topic: str,
        raw: bool = False,
        depth: int = 1000,
        transient_local: bool = False,
    ) -> list:
        """Subscribe to `topic` (reliable) and return the list its messages are appended to.

        ``transient_local`` also receives what the publishers sent before the match (the
        stack's topics are transient local, see formation_ctrl.ros.qos).
        """
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        received: list = []
        qos = QoSProfile(
            depth=depth,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL
            if transient_local
            else DurabilityPolicy.VOLATILE,
        )
        self.subscriptions[topic] = self.node.create_subscription(
            msg_type, topic, received.append, qos, raw=raw
        )
        return received

    def matched(self, topic: str) -> int:
        """How many publishers the probe's subscription to ``topic`` has matched."""
        return self.subscriptions[topic].get_publisher_count()

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 20.0) -> Any:
        client = self.node.create_client(srv_type, name)
        self.wait_for(client.service_is_ready, timeout, f'service {name}')
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f'reply from {name}')
        self.node.destroy_client(client)
        return future.result()

    def warm_up(
        self, srv_type: Any, name: str, request: Any, timeout: float = 60.0, each: float = 5.0
    ) -> Any:
        """Call a service with a request that changes nothing (e.g. one it refuses) until a
        reply comes, resending after ``each`` seconds: the reply to a call made right after
        discovery can be lost (the server's response writer has not matched this client's
        reader yet). After it, calls that must not be sent twice can go out."""
        end = time.monotonic() + timeout
        while True:
            try:
                left = max(0.1, min(each, end - time.monotonic()))
                return self.call(srv_type, name, request, timeout=left)
            except AssertionError:
                if time.monotonic() > end:
                    raise

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def probe(domain_id: int) -> Iterator[Probe]:
    p = Probe(domain_id)
    yield p
    p.close()
