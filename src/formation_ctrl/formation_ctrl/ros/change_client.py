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
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from formation_ctrl.core.errors import ScenarioError, shorten
from formation_msgs.srv import ChangeFormation

from . import interfaces as ifc
from .service_client import OneShotClient, client_main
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


class ChangeClient(OneShotClient):
    """Sends one ChangeFormation request, prints the reply and finishes with the exit code."""

    def __init__(self, args: argparse.Namespace) -> None:
        request = ChangeFormation.Request(change=args.text)
        super().__init__('change_formation_client', PROG, ChangeFormation,
                         ifc.CHANGE_FORMATION.name, request, args.timeout)  # fmt: skip

    def report(self, reply: ChangeFormation.Response) -> None:
        print(f'step={reply.step} time={reply.time:.6f} entry={reply.entry}', flush=True)


def main(argv: Sequence[str] | None = None) -> NoReturn:
    """``argv``: the arguments after the program name (default: the command line's)."""
    client_main(PROG, argv, _parse, ChangeClient)


if __name__ == '__main__':
    main()
