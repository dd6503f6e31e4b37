"""One-shot service clients of the command line (perturb.sh, change_formation.sh), factored once.

A :class:`OneShotClient` waits for its service (polling every :data:`POLL` seconds, without
blocking a callback), sends one request, prints ``success=... message=...`` and what
:meth:`OneShotClient.report` adds, and finishes: exit 0 if the reply says success, 1 if it
does not, 3 if no service or no reply came within the timeout (or on a signal).
:func:`client_main` is the shared ``main``: ROS arguments checked (exit 2), then the program's
own parser, then the node runner.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from rclpy.task import Future
from rclpy.utilities import remove_ros_args

from .runner import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, EXIT_PARTICIPANT_MISSING, StackNode, run

#: How often the client looks for its service and its deadline [s].
POLL = 0.05


class OneShotClient(StackNode):
    """Sends ``request`` to ``service`` of type ``srv_type`` once (see the module docstring)."""

    def __init__(
        self, node: str, prog: str, srv_type: Any, service: str, request: Any, timeout: float
    ) -> None:
        super().__init__(node)
        self.prog = prog
        self.request = request
        self.timeout = float(timeout)
        self.client = self.create_client(srv_type, service)
        self.reply: Future | None = None
        self.deadline = time.monotonic() + self.timeout
        self.timer = self.create_timer(POLL, self.poll_callback)

    def poll_callback(self) -> None:
        if self.reply is None and self.client.service_is_ready():
            self.reply = self.client.call_async(self.request)
            self.reply.add_done_callback(self.reply_callback)
            self.deadline = time.monotonic() + self.timeout
        elif time.monotonic() > self.deadline:
            waited = 'reply' if self.reply is not None else f'{self.client.service_name} service'
            self._give_up(f'no {waited} within {self.timeout:g} s')

    def reply_callback(self, future: Future) -> None:
        reply = future.result()
        if reply is None:
            self._give_up('the request failed without a reply')
            return
        print(f'success={reply.success} message={reply.message!r}', flush=True)
        if reply.success:
            self.report(reply)
        self.finish(EXIT_OK if reply.success else EXIT_FAILED)

    def report(self, reply: Any) -> None:
        """Print what an accepted reply carries beyond success and message."""

    def stop_requested(self, signum: int) -> None:
        self.finish(EXIT_PARTICIPANT_MISSING)

    def _give_up(self, reason: str) -> None:
        print(f'{self.prog}: {reason}', file=sys.stderr, flush=True)
        self.finish(EXIT_PARTICIPANT_MISSING)


def client_main(
    prog: str,
    argv: Sequence[str] | None,
    parse: Callable[[list[str]], argparse.Namespace],
    factory: Callable[[argparse.Namespace], StackNode],
) -> NoReturn:
    """Run a command-line client: ``argv`` the arguments after the program name (default: the
    command line's)."""
    full = list(sys.argv) if argv is None else [prog, *argv]
    try:
        ours = remove_ros_args(full)[1:]
    except RuntimeError as err:  # rclpy's UnknownROSArgsError
        print(f'{prog}: bad ROS arguments: {err}', file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)
    args = parse(ours)
    sys.exit(run([lambda: factory(args)], prog=prog, args=full))
