"""The one node runner: start, spin, stop on a signal or at the end of the run, exit codes.

Every process of the stack (the nodes, the test peers, the benchmark chains) starts its nodes
through :func:`run` (or :func:`main_for`), so there is exactly one way to

* start: ``rclpy.init`` without rclpy's own signal handlers, construct the node(s); a
  :class:`~formation_ctrl.core.errors.FormationError` or an rclpy ``ParameterException`` while
  constructing is bad input: ``prog: reason`` on stderr and exit code 2;
* spin: one executor for all the process's nodes, chosen by ``FORMATION_EXECUTOR``
  (:data:`EXECUTORS`, default :data:`DEFAULT_EXECUTOR`), waiting in
  slices of :data:`SIGNAL_POLL` seconds so that a signal is seen promptly;
* stop: a node ends the run by :meth:`StackNode.finish` (its exit code); SIGINT and SIGTERM
  call :meth:`StackNode.stop_requested` of every node (default: finish now; the recorder
  drains first); a second signal finishes every node at once. Then :meth:`StackNode.on_finish`
  runs while the context is still alive (a node may still publish or print its report), the
  process waits until every subscriber acknowledged what its publishers sent (at most
  :data:`ACK_TIMEOUT` seconds in all: a slow recorder or probe still gets the last steps) and
  :data:`LINGER` seconds more (replies in flight; no callback runs), it is shut down
  before the nodes are destroyed (a signal-interrupted wait could otherwise hold their
  handles), and the process exits with the first non-zero code of its nodes, else 0.

Nothing blocks in a callback: long work is cut into timer-driven slices by the nodes.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from types import FrameType
from typing import NoReturn, TypeVar

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from formation_ctrl.core.errors import FormationError

__all__ = [
    'DEFAULT_EXECUTOR',
    'EXECUTORS',
    'EXIT_BAD_INPUT',
    'EXIT_FAILED',
    'EXIT_OK',
    'EXIT_PARTICIPANT_MISSING',
    'SIGNAL_POLL',
    'StackNode',
    'main_for',
    'make_executor',
    'run',
]

EXIT_OK = 0
#: The run failed (a node found a fault it cannot recover from).
EXIT_FAILED = 1
#: Bad input: a parameter, a scenario or a request that cannot be used; the reason is printed.
EXIT_BAD_INPUT = 2
#: A participant of the run is missing (start-up gave up, or a lockstep step timed out).
EXIT_PARTICIPANT_MISSING = 3

#: The executor a process uses unless FORMATION_EXECUTOR says otherwise.
DEFAULT_EXECUTOR = 'lean'

#: Longest wait of one spin slice [s]; a signal is acted on within about this time.
SIGNAL_POLL = 0.1
#: How long a finished process waits, after on_finish, before its nodes are destroyed [s]: a
#: reply or message sent by the callback that finished the run may still be in flight
#: (destroying its writer drops it; a service that ended the run lost its reply about one call
#: in three).
LINGER = 0.25
#: Longest wait, after on_finish, for the subscribers to acknowledge every sample of a
#: process's reliable publishers [s] (in all, not per publisher).
ACK_TIMEOUT = 5.0

N = TypeVar('N', bound='StackNode')


class StackNode(Node):
    """Base class of every node of the stack: an exit code and a future that ends the run."""

    def __init__(self, node_name: str, **kwargs: object) -> None:
        super().__init__(node_name, **kwargs)  # type: ignore[arg-type]
        self._done = Future()
        self._exit_code = EXIT_OK

    @property
    def done(self) -> Future:
        """Completed (with the exit code) once the node has finished."""
        return self._done

    @property
    def exit_code(self) -> int:
        return self._exit_code

    def finish(self, code: int = EXIT_OK) -> None:
        """End this node's part of the run with ``code`` (the first call wins)."""
        if not self._done.done():
            self._exit_code = int(code)
            self._done.set_result(int(code))

    def fail(self, code: int, message: str) -> None:
        """Log ``message`` as an error and finish with ``code``."""
        self.get_logger().error(message)
        self.finish(code)

    def stop_requested(self, signum: int) -> None:
        """SIGINT or SIGTERM arrived: by default finish at once (override to drain first)."""
        self.finish(self._exit_code)

    def on_finish(self) -> None:
        """Runs after spinning, before the node is destroyed; the context is still alive."""


def make_executor(kind: str, context: Context | None = None) -> Executor:
    """An executor of kind ``lean``, ``single`` or ``events`` (see :data:`EXECUTORS`)."""
    try:
        factory = EXECUTORS[kind]
    except KeyError:
        raise FormationError(
            f'FORMATION_EXECUTOR={kind!r}: unknown executor (choose {", ".join(EXECUTORS)})'
        ) from None
    return factory(context)


def _single(context: Context | None) -> Executor:
    return SingleThreadedExecutor(context=context)


def _events(context: Context | None) -> Executor:
    from rclpy.experimental import EventsExecutor

    return EventsExecutor(context=context)


def _lean(context: Context | None) -> Executor:
    from .executors import LeanExecutor

    return LeanExecutor(context=context)


#: The executors a process can run on: ``lean`` (ours: one persistent wait set, messages taken
#: and dispatched directly, see :mod:`.executors`), ``single`` (rclpy's SingleThreadedExecutor),
#: ``events`` (rclpy 7.1.6's EventsExecutor, experimental: it works here only because the
#: runner always spins with a timeout; without one no timer fires and the process spins at full
#: CPU; it refuses guard conditions, fails on message+info callbacks and coroutine callbacks;
#: tests/process/test_executors.py).
EXECUTORS: dict[str, Callable[[Context | None], Executor]] = {
    'lean': _lean,
    'single': _single,
    'events': _events,
}


def _bad_input(prog: str, err: BaseException) -> int:
    print(f'{prog}: {err}', file=sys.stderr, flush=True)
    return EXIT_BAD_INPUT


def run(
    factories: Sequence[Callable[[], StackNode]],
    *,
    prog: str,
    args: Sequence[str] | None = None,
    executor: str | None = None,
) -> int:
    """Run the nodes made by ``factories`` in this process until they finish; the exit code.

    ``args`` are the process arguments (``--ros-args`` and all; default ``sys.argv``);
    ``executor`` overrides ``FORMATION_EXECUTOR``.
    """
    kind = executor or os.environ.get('FORMATION_EXECUTOR', DEFAULT_EXECUTOR)
    if kind not in EXECUTORS:
        return _bad_input(
            prog,
            FormationError(f'FORMATION_EXECUTOR={kind!r} is not one of {", ".join(EXECUTORS)}'),
        )
    rclpy.init(
        args=list(args) if args is not None else None,
        signal_handler_options=SignalHandlerOptions.NO,
    )
    nodes: list[StackNode] = []
    try:
        for factory in factories:
            nodes.append(factory())
    except (FormationError, ParameterException) as err:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        return _bad_input(prog, err)

    ex = make_executor(kind)
    for node in nodes:
        ex.add_node(node)
    finished = Future()

    def node_done(_: Future) -> None:
        if not finished.done() and (
            all(n.done.done() for n in nodes) or any(n.exit_code for n in nodes)
        ):
            finished.set_result(None)

    for node in nodes:
        node.done.add_done_callback(node_done)
    signals = {'count': 0}

    def on_signal(signum: int, frame: FrameType | None) -> None:
        signals['count'] += 1
        for node in nodes:
            if signals['count'] == 1:
                node.stop_requested(signum)
            else:
                node.finish(node.exit_code)
        ex.wake()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        while not finished.done() and ex.context.ok():
            ex.spin_until_future_complete(finished, timeout_sec=SIGNAL_POLL)
        for node in nodes:
            node.on_finish()
        wait_for_acknowledgements(nodes, ACK_TIMEOUT)
        # Not spinning: no callback may run after on_finish (the recorder has closed its
        # bag); Fast DDS's own threads deliver what is in flight meanwhile.
        time.sleep(LINGER)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        ex.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return next((n.exit_code for n in nodes if n.exit_code), EXIT_OK)


def wait_for_acknowledgements(nodes: Sequence[Node], timeout: float) -> bool:
    """Wait until every matched reliable subscriber acknowledged every sample the nodes'
    publishers sent, at most ``timeout`` [s] in all; True if all did (a reader that went away
    or stopped reading costs the rest of the timeout, never more)."""
    end = time.monotonic() + timeout
    for node in nodes:
        for pub in node.publishers:
            left = max(0.0, end - time.monotonic())
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                return False
    return True


def main_for(factory: Callable[[], StackNode], prog: str) -> Callable[..., NoReturn]:
    """A console-script ``main(args=None)`` that runs one node made by ``factory``."""

    def main(args: Sequence[str] | None = None) -> NoReturn:
        sys.exit(run([factory], prog=prog, args=args))

    return main
