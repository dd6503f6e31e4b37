"""ROS domain ids for tests, exclusive across every process on the machine (standard library).

A test holds its domain id through a lock file, ``<lock directory>/domain-<id>.lock``, locked
with ``flock`` for as long as it runs: another allocation (in this process or any other,
another pytest session, another CI job) skips locked ids, so no two concurrent holders ever
share an id. Closing the file releases the id; the kernel closes it when the holder dies,
however it dies (SIGKILL included), so a crashed run never leaves an id taken. The files are
never deleted (deleting a lock file while someone waits on it would let two holders lock two
different files of the same name).

The ids are 50..99: valid on Linux with the default DDS ports (0..101 and 215..232: the
others reach the ephemeral port range), clear of 0 (the default) and of the ids people pick by
hand (41..45, scripts/env.sh's 42) and of the fixed ids of other tests (tests/unit: 225..228,
test_params: 230). A participant of domain 99 uses ports below 32400.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import os
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ['DOMAIN_IDS', 'DomainLease', 'lease_domain', 'lock_directory']

#: The ids tests may use [-].
DOMAIN_IDS: tuple[int, ...] = tuple(range(50, 100))
#: Allocations made by this process so far (their start rotates through the range).
_ALLOCATIONS = itertools.count()
#: How often a full range is tried again while every id is taken [s].
RETRY_PERIOD = 0.1


def lock_directory() -> Path:
    """The machine-wide directory of the lock files (shared by every user: sticky, writable
    by all, like /tmp itself)."""
    directory = Path(tempfile.gettempdir()) / 'formation_ctrl-test-domains'
    directory.mkdir(exist_ok=True)
    with contextlib.suppress(PermissionError):  # another user created it
        directory.chmod(0o1777)
    return directory


@dataclass
class DomainLease:
    """Domain id ``domain_id`` held through the locked file descriptor ``fd``."""

    domain_id: int
    path: Path
    fd: int

    @property
    def held(self) -> bool:
        return self.fd >= 0

    def release(self) -> None:
        """Free the id (closing the file drops the lock); a second call does nothing."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def _try_lock(directory: Path, domain_id: int) -> DomainLease | None:
    """A lease of ``domain_id`` if nobody holds it, else None."""
    path = directory / f'domain-{domain_id}.lock'
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        writable = True
    except PermissionError:  # another user's file: a read-only descriptor locks as well
        fd, writable = os.open(path, os.O_RDONLY), False
    try:
        # flock locks belong to the open file description: a second open in this very
        # process conflicts too (unlike fcntl/lockf record locks).
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    if writable:  # who holds it, for the error message of a starved allocation
        os.ftruncate(fd, 0)
        os.write(fd, f'{os.getpid()}\n'.encode())
    return DomainLease(domain_id, path, fd)


def _holders(directory: Path, ids: Sequence[int]) -> str:
    out = []
    for domain_id in ids:
        path = directory / f'domain-{domain_id}.lock'
        try:
            out.append(f'{domain_id}: pid {path.read_text().strip() or "?"}')
        except OSError:
            out.append(f'{domain_id}: ?')
    return ', '.join(out)


def lease_domain(
    ids: Sequence[int] = DOMAIN_IDS,
    directory: Path | None = None,
    timeout: float = 300.0,
    start: int | None = None,
) -> DomainLease:
    """Hold the first free id of ``ids``, trying from index ``start`` on (default: one drawn
    from the pid, so concurrent sessions rarely contend), waiting while every id is taken.

    Raises TimeoutError after ``timeout`` [s] of waiting, naming the holders.
    """
    ids = tuple(ids)
    if not ids:
        raise ValueError('no domain ids to choose from')
    directory = lock_directory() if directory is None else directory
    if start is None:
        # A new id for every allocation of this process, round the range: a domain used by a
        # test is not reused by the next ones (participants that outlive a test in the pytest
        # process, e.g. until garbage collection, would pile up on one domain and push new
        # ones past the LOCALHOST discovery range: a whole CI run's later stacks never saw
        # their probe).
        start = os.getpid() + next(_ALLOCATIONS) * 7
    first = start % len(ids)
    order = ids[first:] + ids[:first]
    end = time.monotonic() + timeout
    while True:
        for domain_id in order:
            lease = _try_lock(directory, domain_id)
            if lease is not None:
                return lease
        if time.monotonic() > end:
            raise TimeoutError(
                f'every test domain id is taken after {timeout:g} s of waiting '
                f'(lock files in {directory}; {_holders(directory, ids)})'
            )
        time.sleep(RETRY_PERIOD)
