"""Starts the processes of a stack description, watches them, and stops every one of them.

Policy (the grace periods are :class:`StopPolicy`'s defaults):

* **start** in the description's order (the Discovery Server if any, the recorder, ..., the
  simulator last), each as the leader of a process group of its own, stdin /dev/null, stdout
  and stderr into its log file; a process marked ``terminal`` (the simulator: its progress
  lines) is shown on the launcher's stderr as well; after a process with a ``ready`` text (the
  Discovery Server) the next one starts only once that text is in its log (a process that
  exits first, or is not ready within :data:`READY_TIMEOUT`, fails the start);
* **watch** until the simulator exits (the run is over) or any other process exits first (it
  died: the run failed, its last log lines are shown), or SIGINT/SIGTERM reaches the launcher;
* **stop** every process but the recorder at once with SIGINT; after :data:`GRACE` = 10 s
  whatever is left is killed (SIGKILL) and reported, not counted as a failure (the run's data
  is complete); a process that exits while stopping with any code but 0 or 130 (or death by
  our SIGINT) failed. Then the recorder, last, so that it sees every message: SIGINT, and
  :data:`RECORDER_GRACE` = 30 s to drain and close its bag, else SIGKILL; a recorder that does
  not exit with 0 failed (its bag may need scripts/bag_repair.sh). The Discovery Server after
  everything (the others need it while they stop), with :data:`GRACE`. A signal to the launcher
  while stopping kills what is left at once. Finally every process group is killed (whatever
  a node started dies with it) and nothing survives;
* **exit code** (:attr:`RunResult.code`): 130 if the launcher was interrupted; else the
  simulator's code if it failed (2 bad input, 3 a participant missing; 1 if a signal killed
  it); else 1 if any process died early or failed while stopping; else 0.

The launcher is single-threaded: a signal (SIGCHLD included) wakes it through
:func:`signal.set_wakeup_fd`, so it reacts to a death or a Ctrl-C within milliseconds.
"""

from __future__ import annotations

import itertools
import os
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType, TracebackType
from typing import IO, Any

from .groups import group_alive, signal_group, spawn
from .spec import DISCOVERY_ROLE, ProcessSpec

__all__ = [
    'EXIT_FAILED',
    'EXIT_INTERRUPTED',
    'EXIT_OK',
    'GRACE',
    'READY_TIMEOUT',
    'RECORDER_GRACE',
    'ExitStatus',
    'RunResult',
    'StopPolicy',
    'Supervisor',
    'describe_exit',
]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INTERRUPTED = 130

#: Seconds a node has to exit after SIGINT before it is killed.
GRACE = 10.0
#: Seconds the recorder has to drain and close its bag after SIGINT (its drain_timeout is 2 s).
RECORDER_GRACE = 30.0
#: Longest wait for a process with a ``ready`` text to print it [s].
READY_TIMEOUT = 20.0
#: Longest wait for a group to vanish after SIGKILL [s].
_KILL_WAIT = 5.0
#: Lines of a dead node's log shown on the terminal.
_TAIL_LINES = 15

#: Exit statuses of a node stopped by our SIGINT that count as a clean stop.
_CLEAN_STOP = frozenset({0, 130, -signal.SIGINT})
#: What the simulator's (and every node's) exit codes mean (formation_ctrl.ros.runner).
_MEANING = {1: 'failed', 2: 'bad input', 3: 'a participant is missing'}


def describe_exit(code: int) -> str:
    """``exit 3 (a participant is missing)``, ``killed by SIGKILL``, ..."""
    if code < 0:
        try:
            return f'killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    meaning = _MEANING.get(code)
    return f'exit {code}' + (f' ({meaning})' if meaning else '')


@dataclass(frozen=True)
class StopPolicy:
    """Grace periods between SIGINT and SIGKILL [s]."""

    grace: float = GRACE
    recorder_grace: float = RECORDER_GRACE


@dataclass(frozen=True)
class ExitStatus:
    """How one process ended."""

    name: str
    role: str
    #: Its exit code (negative: killed by that signal); None if it could not be started.
    code: int | None
    #: User plus system CPU time of the process over its whole life [s].
    cpu: float
    #: It did not exit within its grace period and was killed.
    killed: bool
    #: It failed: died before the run ended, or exited badly while stopping.
    failed: bool


@dataclass(frozen=True)
class RunResult:
    """The outcome of a supervised run."""

    code: int
    interrupted: bool
    #: The process whose exit ended the run (None: interrupted, or a start failed).
    ended_by: str | None
    exits: Mapping[str, ExitStatus]

    @property
    def failed(self) -> tuple[str, ...]:
        return tuple(name for name, status in self.exits.items() if status.failed)


class _Child:
    """A started process and what the supervisor knows about it."""

    def __init__(self, spec: ProcessSpec, proc: subprocess.Popen[bytes]) -> None:
        self.spec = spec
        self.proc = proc
        self.code: int | None = None
        self.cpu = 0.0
        self.order = -1
        self.stopping = False
        self.killed = False
        self.failed = False
        self.copy: IO[bytes] | None = None
        self.partial = b''

    @property
    def running(self) -> bool:
        return self.code is None


class Supervisor:
    """Runs ``processes`` (a :func:`~formation_ctrl.launch.spec.processes` list) as a stack.

    Use :meth:`run`, or, to look at the processes while they run, ``with supervisor:`` then
    :meth:`start`, :meth:`watch` and :meth:`stop` (leaving the block stops everything).
    Signal handling needs the main thread.
    """

    def __init__(
        self,
        processes: Sequence[ProcessSpec],
        *,
        policy: StopPolicy = StopPolicy(),  # noqa: B008 (frozen)
        env: Mapping[str, str] | None = None,
        terminal: IO[bytes] | None = None,
        prog: str = 'launch',
        cwd: Path | None = None,
    ) -> None:
        self.specs = tuple(processes)
        self.policy = policy
        self.env = env
        self.terminal = sys.stderr.buffer if terminal is None else terminal
        self.prog = prog
        self.cwd = cwd
        self.children: dict[str, _Child] = {}
        self._signals = 0
        self._signals_at_stop = 0
        self._order = itertools.count()
        self._start_failed: str | None = None
        self._result: RunResult | None = None
        self._selector: selectors.BaseSelector | None = None
        self._wake: tuple[int, int] | None = None
        self._saved: dict[int, Any] = {}
        self._saved_wakeup = -1

    # -- the whole run -------------------------------------------------------------------
    def run(self) -> RunResult:
        """Start, watch, stop; the result (its ``code`` is the launcher's exit code)."""
        with self:
            self.start()
            self.watch()
            return self.stop()

    def __enter__(self) -> Supervisor:
        self._selector = selectors.DefaultSelector()
        read, write = os.pipe()
        os.set_blocking(read, False)
        os.set_blocking(write, False)
        self._wake = (read, write)
        self._selector.register(read, selectors.EVENT_READ, None)
        self._saved_wakeup = signal.set_wakeup_fd(write, warn_on_full_buffer=False)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGCHLD):
            self._saved[sig] = signal.signal(sig, self._on_signal)
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        try:
            if self._result is None:
                self.stop()
        finally:
            for sig, handler in self._saved.items():
                signal.signal(sig, handler)
            signal.set_wakeup_fd(self._saved_wakeup)
            assert self._selector is not None and self._wake is not None
            self._selector.close()
            for fd in self._wake:
                os.close(fd)

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if signum != signal.SIGCHLD:
            self._signals += 1

    # -- start ---------------------------------------------------------------------------
    def start(self) -> None:
        """Start every process in order (stops early on a signal or a failed start)."""
        assert self._selector is not None, 'use the supervisor in a with block'
        for spec in self.specs:
            if self._signals:
                return
            copy: IO[bytes] | None = None
            if spec.terminal:
                if spec.log is not None:
                    spec.log.parent.mkdir(parents=True, exist_ok=True)
                    copy = open(spec.log, 'wb')  # noqa: SIM115 (closed in stop)
            try:
                proc = spawn(
                    spec,
                    env=self.env,
                    stdout=subprocess.PIPE if spec.terminal else None,
                    cwd=self.cwd,
                    die_with_parent=True,
                )
            except OSError as err:
                if copy is not None:
                    copy.close()
                self._say(f'cannot start {spec.name} ({" ".join(spec.argv[:1])}): {err}')
                self._start_failed = spec.name
                return
            child = _Child(spec, proc)
            child.copy = copy
            if proc.stdout is not None:
                self._selector.register(proc.stdout.fileno(), selectors.EVENT_READ, child)
            self.children[spec.name] = child
            if spec.ready and not self._wait_ready(child):
                return

    def _wait_ready(self, child: _Child) -> bool:
        """Wait until ``child`` printed its ready text; False (the start failed) if it exited
        first or took longer than READY_TIMEOUT."""
        log = child.spec.log

        def ready() -> bool:
            try:
                return log is not None and child.spec.ready in log.read_text(errors='replace')
            except OSError:
                return False

        done = self._pump_until(
            lambda: bool(self._signals) or not child.running or ready(),
            time.monotonic() + READY_TIMEOUT,
        )
        if self._signals or (done and child.running):
            return not self._signals
        how = describe_exit(child.code) if child.code is not None else 'not ready in time'
        self._say(f'{child.spec.name} did not start ({how}); last lines of its log:')
        self._tail(child)
        self._start_failed = child.spec.name
        return False

    # -- watch ---------------------------------------------------------------------------
    def watch(self) -> None:
        """Return when the run is over: the simulator or any other process exited, a start
        failed, or the launcher got SIGINT/SIGTERM."""

        def over() -> bool:
            return bool(self._signals or self._start_failed) or any(
                not c.running for c in self.children.values()
            )

        self._pump_until(over, None)
        first = self._first_exit()
        if self._signals:
            self._say('interrupted, stopping every node')
        elif self._start_failed:
            pass  # said by start()
        elif first is not None and first.spec.role == 'sim':
            assert first.code is not None
            if first.code != 0:
                self._say(
                    f'the simulator failed ({describe_exit(first.code)}); see {first.spec.log}'
                )
        elif first is not None:
            assert first.code is not None
            self._say(
                f'node {first.spec.name} died ({describe_exit(first.code)}) before the run '
                f'ended; last lines of its log:'
            )
            self._tail(first)

    # -- stop ----------------------------------------------------------------------------
    def stop(self) -> RunResult:
        """Stop everything (the recorder last), leave no process behind; the result."""
        if self._result is not None:
            return self._result
        self._signals_at_stop = self._signals
        children = list(self.children.values())
        last = ('recorder', DISCOVERY_ROLE)
        self._stop([c for c in children if c.spec.role not in last], self.policy.grace)
        self._stop([c for c in children if c.spec.role == 'recorder'], self.policy.recorder_grace)
        self._stop([c for c in children if c.spec.role == DISCOVERY_ROLE], self.policy.grace)
        for child in children:
            if group_alive(child.proc.pid):
                signal_group(child.proc.pid, signal.SIGKILL)
        end = time.monotonic() + _KILL_WAIT
        while any(group_alive(c.proc.pid) for c in children) and time.monotonic() < end:
            time.sleep(0.01)
        self._drain()
        self._result = self._judge()
        return self._result

    def _stop(self, children: list[_Child], grace: float) -> None:
        running = [c for c in children if c.running]
        for child in running:
            child.stopping = True
            signal_group(child.proc.pid, signal.SIGINT)

        def hurry() -> bool:
            return self._signals > self._signals_at_stop

        self._pump_until(
            lambda: hurry() or not any(c.running for c in running), time.monotonic() + grace
        )
        for child in running:
            if child.running:
                child.killed = True
                signal_group(child.proc.pid, signal.SIGKILL)
                why = (
                    'interrupted again'
                    if hurry()
                    else f'did not exit within {grace:g} s of SIGINT'
                )
                self._say(f'node {child.spec.name} {why}; killed it')
        self._pump_until(
            lambda: not any(c.running for c in running), time.monotonic() + _KILL_WAIT
        )

    def _judge(self) -> RunResult:
        """Who failed (and say so for those stopped), and the exit code."""
        first = self._first_exit()
        if first is not None:
            first.failed = first.spec.role != 'sim' or first.code != 0
        for child in self.children.values():
            if child is first or child.code is None or child.spec.name == self._start_failed:
                continue
            if child.spec.role == 'recorder':
                child.failed = child.killed or child.code != 0
                if child.failed:
                    how = 'was killed' if child.killed else f'ended ({describe_exit(child.code)})'
                    self._say(f'the recorder failed: it {how}; see {child.spec.log}')
            elif not child.killed and child.code not in _CLEAN_STOP:
                child.failed = True
                when = 'while stopping' if child.stopping else 'before it was stopped'
                self._say(
                    f'node {child.spec.name} failed {when} ({describe_exit(child.code)}); '
                    f'see {child.spec.log}'
                )
        exits = {
            name: ExitStatus(name, c.spec.role, c.code, c.cpu, c.killed, c.failed)
            for name, c in self.children.items()
        }
        if self._start_failed:
            role = next(s.role for s in self.specs if s.name == self._start_failed)
            exits[self._start_failed] = ExitStatus(
                self._start_failed, role, None, 0.0, False, True
            )
        if self._signals:
            code = EXIT_INTERRUPTED
        elif first is not None and first.spec.role == 'sim' and first.failed:
            assert first.code is not None
            code = first.code if first.code > 0 else EXIT_FAILED
        elif any(status.failed for status in exits.values()):
            code = EXIT_FAILED
        else:
            code = EXIT_OK
        ended_by = None if self._signals or first is None else first.spec.name
        return RunResult(code, bool(self._signals), ended_by, exits)

    # -- the event loop ------------------------------------------------------------------
    def _pump_until(self, done: Callable[[], bool], deadline: float | None) -> bool:
        """Copy output and reap children until ``done()`` or the deadline; ``done()``."""
        assert self._selector is not None and self._wake is not None
        while True:
            self._reap()
            if done():
                return True
            timeout = 1.0 if deadline is None else min(1.0, deadline - time.monotonic())
            if timeout <= 0.0:
                return False
            for key, _ in self._selector.select(timeout):
                if key.data is None:
                    self._drain_wake()
                else:
                    self._copy(key.data, key.fd)

    def _drain_wake(self) -> None:
        assert self._wake is not None
        try:
            while os.read(self._wake[0], 512):
                pass
        except BlockingIOError:
            pass

    def _reap(self) -> None:
        for child in self.children.values():
            if not child.running:
                continue
            try:
                pid, status, usage = os.wait4(child.proc.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere: Popen knows the code
                child.code = child.proc.poll()
            else:
                if pid == 0:
                    continue
                child.code = os.waitstatus_to_exitcode(status)
                child.proc.returncode = child.code
                child.cpu = usage.ru_utime + usage.ru_stime
            child.order = next(self._order)

    def _first_exit(self) -> _Child | None:
        done = [c for c in self.children.values() if not c.running and not c.stopping]
        return min(done, key=lambda c: c.order) if done else None

    def _copy(self, child: _Child, fd: int) -> None:
        try:
            data = os.read(fd, 65536)
        except BlockingIOError:
            return
        if not data:
            assert self._selector is not None
            self._selector.unregister(fd)
            self._show(child.partial)
            child.partial = b''
            if child.proc.stdout is not None:
                child.proc.stdout.close()
            if child.copy is not None:
                child.copy.close()
                child.copy = None
            return
        if child.copy is not None:
            child.copy.write(data)
            child.copy.flush()
        lines, _, child.partial = (child.partial + data).rpartition(b'\n')
        if lines:
            self._show(lines + b'\n')

    def _drain(self) -> None:
        """Copy what the stopped processes still had in their pipes (up to EOF)."""
        pending = [c for c in self.children.values() if c.proc.stdout and not c.proc.stdout.closed]
        end = time.monotonic() + 1.0
        self._pump_until(lambda: all(c.proc.stdout.closed for c in pending if c.proc.stdout), end)
        for child in pending:
            if child.copy is not None:
                child.copy.close()

    # -- output --------------------------------------------------------------------------
    def _show(self, data: bytes) -> None:
        if not data:
            return
        try:
            self.terminal.write(data)
            self.terminal.flush()
        except (OSError, ValueError):
            pass

    def _say(self, text: str) -> None:
        self._show(f'{self.prog}: {text}\n'.encode())

    def _tail(self, child: _Child) -> None:
        if child.spec.log is None:
            return
        try:
            lines = child.spec.log.read_bytes().splitlines(keepends=True)[-_TAIL_LINES:]
        except OSError:
            return
        self._show(b''.join(lines))
