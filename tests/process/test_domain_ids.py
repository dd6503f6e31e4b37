"""Test domain ids (tests/process/domains.py): exclusive across processes, freed by a crash."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from .conftest import PEERS
from .domains import DOMAIN_IDS, lease_domain, lock_directory

HOLDER = PEERS / 'domain_holder.py'


class Holders:
    """domain_holder.py processes on one lock directory; all stopped at teardown."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.procs: list[subprocess.Popen[str]] = []

    def start(self, first: int, last: int, timeout: float = 30.0) -> subprocess.Popen[str]:
        argv = [sys.executable, str(HOLDER), str(self.directory), str(first), str(last)]
        proc = subprocess.Popen(
            [*argv, str(timeout)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        self.procs.append(proc)
        return proc

    @staticmethod
    def said(proc: subprocess.Popen[str]) -> str:
        """The next line ``proc`` prints (waits for it)."""
        assert proc.stdout is not None
        return proc.stdout.readline().strip()

    def held(self, proc: subprocess.Popen[str]) -> int:
        """The id ``proc`` holds (waits for it to say so)."""
        line = self.said(proc)
        assert line.startswith('holding '), f'the holder said {line!r}'
        return int(line.split()[1])

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=10)
            for stream in (proc.stdin, proc.stdout):
                if stream is not None:
                    stream.close()


@pytest.fixture
def holders(tmp_path: Path) -> Iterator[Holders]:
    h = Holders(tmp_path)
    yield h
    h.close()


@pytest.mark.parametrize('attempt', range(5))
def test_processes_allocating_at_once_never_get_the_same_id(holders, attempt):
    # Four processes at once, each trying 60 first: every one ends up with an id of its own.
    procs = [holders.start(60, 63) for _ in range(4)]
    assert sorted(holders.held(p) for p in procs) == [60, 61, 62, 63]


def test_with_every_id_taken_an_allocation_waits_and_gets_the_id_released(holders):
    first, second = holders.start(70, 71), holders.start(70, 71)
    ids = {holders.held(first): first, holders.held(second): second}
    assert set(ids) == {70, 71}
    starved = holders.start(70, 71, timeout=1.0)
    assert holders.said(starved).startswith('timed out: every test domain id is taken')
    assert starved.wait(timeout=10) == 1
    waiting = holders.start(70, 71)
    assert first.stdin is not None
    first.stdin.close()
    assert holders.said(first).startswith('released ')
    assert holders.held(waiting) == next(i for i, p in ids.items() if p is first)


def test_the_id_of_a_holder_killed_outright_is_free_again(holders):
    crashed = holders.start(80, 80)
    assert holders.held(crashed) == 80
    crashed.kill()
    crashed.wait(timeout=10)
    assert holders.held(holders.start(80, 80, timeout=10.0)) == 80


def test_two_allocations_in_one_process_differ_and_a_released_id_is_free(tmp_path):
    a = lease_domain((90, 91), tmp_path, timeout=0.0, start=0)
    b = lease_domain((90, 91), tmp_path, timeout=0.0, start=0)
    assert (a.domain_id, b.domain_id) == (90, 91)
    with pytest.raises(TimeoutError, match=r'90: pid \d+, 91: pid \d+'):
        lease_domain((90, 91), tmp_path, timeout=0.0)
    a.release()
    a.release()
    c = lease_domain((90, 91), tmp_path, timeout=0.0, start=1)
    assert c.domain_id == 90 and not a.held and b.held
    b.release()
    c.release()


def test_the_fixture_holds_its_id_for_the_whole_test(domain_id):
    assert domain_id in DOMAIN_IDS
    with pytest.raises(TimeoutError, match=f'{domain_id}: pid'):
        lease_domain((domain_id,), lock_directory(), timeout=0.0)
