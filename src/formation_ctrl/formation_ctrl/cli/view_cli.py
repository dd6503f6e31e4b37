"""Command line behind scripts/view.sh: watch a run live in Foxglove (or write the layout).

Usage::

    scripts/view.sh [SCENARIO] [--host H] [--port P] [--executor E] [--param NODE:NAME:=VALUE]
    scripts/view.sh [SCENARIO] --layout FILE

Starts, as a run.sh would with ``--view``, the observer (markers, V and |sigma_ij| of
SCENARIO's robots and graph, default ``paper_tracking_connected``) and the viewer (a Foxglove
WebSocket server on ``ws://H:P``, default 127.0.0.1:8765), each in its own process, then
waits; start a run (scripts/run.sh, same ROS_DOMAIN_ID) before or after. Ctrl-C stops both
(exit 0); a node that dies ends the view (exit 1); bad options exit 2. ``--layout FILE`` writes
the Foxglove layout of SCENARIO's robots and edges
(:func:`formation_ctrl.recording.foxglove_layout.layout`) and exits.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from formation_ctrl.core.errors import ParameterError, ScenarioError
from formation_ctrl.launch.spec import EXECUTORS, StackSpec, processes
from formation_ctrl.launch.supervisor import Supervisor
from formation_ctrl.recording.foxglove_layout import layout_json

PROG = 'view.sh'
EXIT_BAD_OPTION = 2
DEFAULT_SCENARIO = 'paper_tracking_connected'
#: The roles view.sh starts (formation_ctrl.launch.spec.ROLES).
VIEW_ROLES = ('observer', 'viewer')


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description='Live view of a run: markers (observer) and a Foxglove WebSocket server.',
    )
    parser.add_argument(
        'scenario',
        nargs='?',
        default=DEFAULT_SCENARIO,
        help=f"the run's scenario, a YAML file or a name under config/ ({DEFAULT_SCENARIO})",
    )
    parser.add_argument(
        '--host', default='127.0.0.1', help='address to serve on (default 127.0.0.1)'
    )
    parser.add_argument('--port', type=int, default=8765, help='WebSocket port (default 8765)')
    parser.add_argument('--executor', choices=EXECUTORS, help='FORMATION_EXECUTOR of both nodes')
    parser.add_argument(
        '--param',
        action='append',
        default=[],
        metavar='PARAM',
        help='observer:NAME:=VALUE or viewer:NAME:=VALUE, passed as given; repeatable',
    )
    parser.add_argument(
        '--layout', metavar='FILE', help="write the Foxglove layout of the scenario's robots"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if not 0 <= args.port <= 65535:
            raise ParameterError(f'--port {args.port}: not a port number (0 to 65535)')
        for text in args.param:
            if text.partition(':')[0] not in VIEW_ROLES:
                raise ParameterError(
                    f'--param {text!r}: view.sh starts only {", ".join(VIEW_ROLES)}'
                )
        spec = StackSpec.create(
            args.scenario,
            record=False,
            view=True,
            executor=args.executor,
            params=[f'viewer:host:={args.host}', f'viewer:port:={args.port}', *args.param],
        )
    except (ParameterError, ScenarioError) as err:
        print(f'{PROG}: {err}', file=sys.stderr, flush=True)
        return EXIT_BAD_OPTION
    scenario = spec.scenario
    if args.layout:
        edges = [(e.i, e.j) for e in scenario.edges if e.c_x or e.c_y]
        path = Path(args.layout)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(layout_json(scenario.robot_ids, edges))
        print(path)
        return 0
    chosen = [p for p in processes(spec) if p.role in VIEW_ROLES]
    missing = [p.argv[0] for p in chosen if not Path(p.argv[0]).is_file()]
    if missing:
        print(f'{PROG}: {missing[0]} not found: run scripts/setup.sh', file=sys.stderr)
        return EXIT_BAD_OPTION
    print(
        f'{PROG}: markers of {scenario.name!r}; Foxglove: open ws://{args.host}:{args.port} '
        '(Ctrl-C stops)',
        file=sys.stderr,
        flush=True,
    )
    result = Supervisor(chosen, prog=PROG).run()
    if result.interrupted and not result.failed:
        return 0
    return result.code


if __name__ == '__main__':
    sys.exit(main())
