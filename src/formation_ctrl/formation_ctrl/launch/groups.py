"""Processes in process groups of their own: start, signal, look for survivors, stop.

Every process of a run is the leader of a new session (so of a new process group): a signal
to the group reaches whatever it started too, a Ctrl-C in the launcher's terminal reaches
only the launcher (which then stops the nodes in its own order), and "nothing survived" is a
question about groups, not pids. Used by the supervisor and by the process-test fixtures.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO

from .spec import ProcessSpec

__all__ = ['group_alive', 'signal_group', 'spawn', 'stop_groups']

_PR_SET_PDEATHSIG = 1
#: Longest wait for a process to be reaped after SIGKILL [s].
_KILL_WAIT = 10.0


def _die_with_parent(parent: int) -> Callable[[], None]:
    """A preexec function: the child gets SIGTERM when the process that started it dies.

    Only for a single-threaded parent (a preexec function may deadlock after a fork of a
    process with threads).
    """
    prctl = ctypes.CDLL(None, use_errno=True).prctl

    def preexec() -> None:
        prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
        if os.getppid() != parent:
            os.kill(os.getpid(), signal.SIGTERM)

    return preexec


def spawn(
    process: ProcessSpec,
    *,
    env: Mapping[str, str] | None = None,
    stdout: int | IO[bytes] | None = None,
    cwd: Path | None = None,
    die_with_parent: bool = False,
) -> subprocess.Popen[bytes]:
    """Start ``process`` as the leader of a new session; stdin is /dev/null.

    ``env`` is the base environment (default the launcher's), ``process.env`` is applied on
    top. ``stdout`` (also receives stderr): a file, ``subprocess.PIPE``, or None for the
    process's log file (``process.log``, its directory made if needed; inherited if none).
    With ``die_with_parent`` (single-threaded callers only: the launcher) the child receives
    SIGTERM if this process dies, so even a killed launcher leaves no node behind.
    """
    full_env = dict(os.environ if env is None else env)
    full_env.update(process.env)
    log: IO[bytes] | None = None
    if stdout is None and process.log is not None:
        process.log.parent.mkdir(parents=True, exist_ok=True)
        log = open(process.log, 'wb')  # noqa: SIM115 (closed below, the child keeps its copy)
        stdout = log
    try:
        return subprocess.Popen(
            process.argv,
            stdin=subprocess.DEVNULL,
            stdout=stdout,
            stderr=subprocess.STDOUT if stdout is not None else None,
            env=full_env,
            cwd=cwd,
            start_new_session=True,
            preexec_fn=_die_with_parent(os.getpid()) if die_with_parent else None,
        )
    finally:
        if log is not None:
            log.close()


def signal_group(pgid: int, sig: int) -> bool:
    """Send ``sig`` to process group ``pgid``; False if the group no longer exists."""
    try:
        os.killpg(pgid, sig)
    except ProcessLookupError:
        return False
    return True


def group_alive(pgid: int) -> bool:
    """Whether any process of group ``pgid`` is alive (zombies do not count)."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    for entry in os.scandir('/proc'):
        if not entry.name.isdigit():
            continue
        try:
            with open(f'/proc/{entry.name}/stat', 'rb') as f:
                fields = f.read().rsplit(b')', 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != b'Z':
            return True
    return False


def stop_groups(procs: Mapping[str, subprocess.Popen[bytes]], grace: float) -> list[str]:
    """SIGINT every group, give them ``grace`` seconds together, SIGKILL whatever is left.

    Returns the names whose group needed SIGKILL; every leader is reaped.
    """
    for proc in procs.values():
        if proc.poll() is None:
            signal_group(proc.pid, signal.SIGINT)
    deadline = time.monotonic() + grace
    for proc in procs.values():
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    killed = []
    for name, proc in procs.items():
        if group_alive(proc.pid):
            killed.append(name)
            signal_group(proc.pid, signal.SIGKILL)
        proc.wait(timeout=_KILL_WAIT)
    return killed
