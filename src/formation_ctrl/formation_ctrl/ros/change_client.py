"""Command-line client of change_formation: changes the formation of a running stack.

usage: change_formation.sh CHANGE [--timeout S] [--ros-args ...]

CHANGE is a YAML file, ``-`` (standard input), or the change itself as inline YAML/JSON text: a
mapping like an entry of a scenario's ``changes`` list (docs/beyond-the-paper.md), e.g.
``'{edges: {cut: [[1, 2]]}}'`` or ``'{time: 12, offsets: {2: {x: "0", y: "-1"}}}'``. Without
``time`` or ``step`` the change applies at the first step every node can still apply it at.
Prints the virtual centre's reply; exits 0 if the change was accepted, 1 if it was refused (nothing
changed), 2 on bad input (checked before anything is sent: the text must be a YAML mapping)
and 3 if no virtual centre answered within the timeout (waiting for the service, then for the
reply, each up to S seconds).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from rclpy.task import Future
from rclpy.utilities import remove_ros_args

from formation_ctrl.core.errors import ScenarioError, shorten
from formation_msgs.srv import ChangeFormation

from . import interfaces as ifc
from .runner import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    EXIT_PARTICIPANT_MISSING,
    StackNode,
    run,
)
from .virtual_center_node import change_request

PROG = 'change_formation.sh'
#: How often the client looks for the service and checks its deadline [s].
POLL = 0.05


def _seconds(text: str) -> float:
    """An argparse type: a positive finite number of seconds."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'{shorten(text)} is not a positive finite number [s]')
    return value


def change_text(argument: str) -> str:
    """The request text CHANGE stands for: a file's text, standard input's (``-``), or the
    argument itself. ScenarioError (bad input) when the text is not a YAML/JSON mapping."""
    path = Path(argument)
    if argument == '-':
        text = sys.stdin.read()
    elif argument and '\n' not in argument and path.is_file():
        try:
            text = path.read_text(encoding='utf-8')
        except (OSError, UnicodeDecodeError) as err:
            raise ScenarioError(f'{argument}: cannot read the change ({err})') from err
    else:
        text = argument
    change_request(text)
    return text


def _parse(argv: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description='Change the formation of a running stack (offsets, gains, edges).',
        epilog='Exit code: 0 accepted, 1 refused, 2 bad input, 3 no virtual centre answered.',
    )
    parser.add_argument(
        'change', help="a YAML file, '-' for standard input, or the change as YAML/JSON text"
    )
    parser.add_argument(
        '--timeout', type=_seconds, default=10.0, help='wait for the service, then the reply [s]'
    )
    args = parser.parse_args(list(argv))
    try:
        args.text = change_text(args.change)
    except ScenarioError as err:
        parser.error(str(err))
    return args


class ChangeClient(StackNode):
    """Sends one ChangeFormation request, prints the reply and finishes with the exit code."""

    def __init__(self, args: argparse.Namespace) -> None:
        super().__init__('change_formation_client')
        self.request = ChangeFormation.Request(change=args.text)
        self.timeout = float(args.timeout)
        self.client = self.create_client(ChangeFormation, ifc.CHANGE_FORMATION.name)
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
            print(f'step={reply.step} time={reply.time:.6f} entry={reply.entry}', flush=True)
        self.finish(EXIT_OK if reply.success else EXIT_FAILED)

    def stop_requested(self, signum: int) -> None:
        self.finish(EXIT_PARTICIPANT_MISSING)

    def _give_up(self, reason: str) -> None:
        print(f'{PROG}: {reason}', file=sys.stderr, flush=True)
        self.finish(EXIT_PARTICIPANT_MISSING)


def main(argv: Sequence[str] | None = None) -> NoReturn:
    """``argv``: the arguments after the program name (default: the command line's)."""
    full = list(sys.argv) if argv is None else [PROG, *argv]
    try:
        ours = remove_ros_args(full)[1:]
    except RuntimeError as err:  # rclpy's UnknownROSArgsError
        print(f'{PROG}: bad ROS arguments: {err}', file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)
    args = _parse(ours)
    sys.exit(run([lambda: ChangeClient(args)], prog=PROG, args=full))


if __name__ == '__main__':
    main()
