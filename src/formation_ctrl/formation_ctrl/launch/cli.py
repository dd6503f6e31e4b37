"""The launcher's command line: ``python -m formation_ctrl.launch run|node ...``.

``run [SCENARIO] [options]`` starts the whole stack and supervises it (scripts/run.sh);
``node sim|controller|virtual_center SCENARIO [ROBOT] [options]`` replaces itself by one node,
started with exactly the arguments ``run`` would give it (scripts/sim.sh, controller.sh,
virtual_center.sh). Options are checked before anything starts (exit 2 naming the option).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from formation_ctrl.core.errors import FormationError, ParameterError, ScenarioError

from .domain import check_domain, refusal
from .spec import (
    DEFAULT_SERVER_PORT,
    DISCOVERY_ROLE,
    EXECUTORS,
    MAX_RUN_ID,
    ROLES,
    NodeParam,
    ProcessSpec,
    StackSpec,
    new_run_id,
    processes,
)
from .summary import read_summary, write_run_record
from .supervisor import Supervisor

__all__ = ['main']

EXIT_BAD_OPTION = 2
DEFAULT_SCENARIO = 'paper_tracking_connected'
#: The script that runs each command (the name in messages and --help).
PROGS = {
    'run': 'run.sh',
    'sim': 'sim.sh',
    'controller': 'controller.sh',
    'virtual_center': 'virtual_center.sh',
}
#: The verdict of a recorded run, under the launcher's interpreter, and its longest time [s].
VERDICT = (sys.executable, '-m', 'formation_ctrl.analysis.verdict')
VERDICT_TIMEOUT = 600.0
#: Module of the executor that may not exist yet (formation_ctrl.ros.runner imports it).
_EXECUTOR_MODULES = {'lean': 'formation_ctrl.ros.executors'}
#: Options of a single node: the roles each applies to, and why not to the others.
_NODE_OPTIONS: dict[str, tuple[str, ...]] = {
    'lockstep': ('sim', 'controller'),
    'duration': ('sim',),
    'rate': ('sim',),
    'v_max': ('controller',),
    'omega_max': ('controller',),
    'link_delay': ('controller',),
    'link_loss': ('controller',),
    'discovery': ('sim', 'controller', 'virtual_center'),
}
_WHY_NOT = {
    ('virtual_center', 'lockstep'): (
        'it has no mode (it publishes the reference of every step ahead of '
        '/clock in real time and in lockstep alike); give --lockstep to the simulator and the '
        'controllers'
    ),
}

_RUN_DESCRIPTION = """\
Runs a whole scenario as separate ROS 2 processes: the recorder (unless --no-record), the
virtual centre, one controller per robot and the simulator. First it watches the ROS domain for
about 3 s and refuses to start beside another stack (--allow-shared-domain). Every node gets
the run id (printed; logs/run.json). Shows the simulator's progress, stops everything at the
end or on Ctrl-C (the recorder last), leaves no process behind; after a recorded run it prints
the verdict and writes verdict.json and verdict.md into the bag folder (never changing the exit
code). Exit code: 0 success; the simulator's code if it failed (2 bad input, 3 a participant
missing); 1 if another node died or failed while stopping; 2 bad options; 130 interrupted."""

_NODE_DESCRIPTION = """\
Starts {title} for a scenario, with exactly the arguments scripts/run.sh gives it."""


def _add_common(parser: argparse.ArgumentParser, param_help: str, role: str | None) -> None:
    """The options of ``run`` (role None) or of one node (those of other nodes: not shown)."""

    def shown(dest: str, text: str) -> str:
        applies = role is None or role in _NODE_OPTIONS.get(dest, (role,))
        return text if applies else argparse.SUPPRESS

    def number(flag: str, kind: type, metavar: str, text: str) -> None:
        dest = flag[2:].replace('-', '_')
        parser.add_argument(flag, type=kind, metavar=metavar, help=shown(dest, text))

    parser.add_argument(
        '--lockstep',
        action='store_true',
        help=shown('lockstep', 'deterministic lockstep sim time (default: real time)'),
    )
    number('--duration', float, 'S', "run length [s] (default: the scenario's)")
    number(
        '--rate',
        float,
        'R',
        'real-time factor: lockstep 0 = as fast as possible (default 0); real time: sim '
        'seconds per wall second (default 1)',
    )
    number('--v-max', float, 'V', '|v| limit of every controller [m/s] (0 = none)')
    number('--omega-max', float, 'W', '|omega| limit of every controller [rad/s] (0 = none)')
    number('--link-delay', int, 'K', 'delay every neighbour link by K steps')
    number(
        '--link-loss',
        float,
        'P',
        'lose neighbour messages with probability P in [0, 1) (deterministic; seed with '
        'the link_seed parameter of the controllers)',
    )
    parser.add_argument(
        '--executor',
        choices=EXECUTORS,
        help="FORMATION_EXECUTOR of every node (default: the nodes' own)",
    )
    parser.add_argument(
        '--discovery',
        metavar='MODE',
        help=shown(
            'discovery',
            'how the nodes find each other: local (default: the environment, LOCALHOST, up to '
            'about 32 processes), server[:PORT] (a Fast DDS Discovery Server on this host'
            + (
                ', started first and stopped last'
                if role is None
                else '; start one with scripts/discovery_server.sh'
            )
            + f'; port {DEFAULT_SERVER_PORT}), server:HOST:PORT (an existing one), '
            'static:PEER[,PEER...] (ROS_STATIC_PEERS, unicast only)',
        ),
    )
    parser.add_argument(
        '--run-id',
        type=_run_id_argument,
        metavar='N',
        help=(
            'the run id (1..4294967295) every node stamps its messages with and checks those it '
            'receives against (default: a random one'
            if role is None
            else 'the run id (1..4294967295) the node stamps its messages with and checks those '
            'it receives against; give every node of a run the same (default: none'
        )
        + '); see docs/nodes.md',
    )
    parser.add_argument('--param', action='append', default=[], metavar='PARAM', help=param_help)


def _run_id_argument(text: str) -> int:
    """An argparse type: a decimal whole number (its range is StackSpec's check)."""
    try:
        return int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'{text!r} is not a whole number (give 1..{MAX_RUN_ID})'
        ) from None


def _run_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROGS['run'],
        description=_RUN_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        'scenario',
        nargs='?',
        default=DEFAULT_SCENARIO,
        help=f'a YAML file, or a name under config/ (default: {DEFAULT_SCENARIO})',
    )
    _add_common(
        parser,
        f'NODE:NAME:=VALUE: extra ROS parameter for one kind of node ({", ".join(ROLES)}), '
        'passed as given; repeatable',
        None,
    )
    parser.add_argument('--no-record', dest='record', action='store_false', help='do not record')
    parser.add_argument(
        '--bag', metavar='DIR', help='record into DIR (default: bags/<scenario>-<YYYYmmdd-HHMMSS>)'
    )
    parser.add_argument(
        '--logs',
        metavar='DIR',
        help='node logs and summary.json go here (default: a new temporary directory)',
    )
    parser.add_argument(
        '--robots-per-process',
        type=int,
        default=1,
        metavar='K',
        help="run K robots' controllers per process (each still its own node, in its own "
        'namespace; fewer processes and DDS participants)',
    )
    parser.add_argument(
        '--allow-shared-domain',
        action='store_true',
        help="start even if the ROS domain already holds another stack's nodes (by default "
        'the launcher watches the domain for about 3 s first and refuses, exit 2: two stacks '
        'on one domain cross-talk)',
    )
    parser.add_argument(
        '--view',
        action='store_true',
        help='also start the live view: markers (observer) and a Foxglove WebSocket server on '
        'ws://127.0.0.1:8765 (--param viewer:port:=N to change); see scripts/view.sh',
    )
    return parser


def _node_parser(role: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROGS[role], description=_NODE_DESCRIPTION.format(title=_title(role))
    )
    parser.add_argument('scenario', help='a YAML file, or a name under config/')
    if role == 'controller':
        parser.add_argument(
            'robot',
            type=int,
            nargs='+',
            help='the robot id (1..n); several: their controllers in one process (still one '
            'node per robot)',
        )
    _add_common(
        parser, 'NAME:=VALUE: extra ROS parameter for the node, passed as given; repeatable', role
    )
    return parser


def _title(role: str) -> str:
    return {'controller': 'a controller'}.get(role, ROLES[role].title)


def _titles(roles: Sequence[str]) -> str:
    return ' and '.join(ROLES[r].title for r in roles)


def _fail(prog: str, message: str) -> int:
    print(f'{prog}: {message}', file=sys.stderr, flush=True)
    return EXIT_BAD_OPTION


def _check_runnable(spec: StackSpec, procs: Sequence[ProcessSpec]) -> None:
    """The executables exist and the chosen executor is there (a ParameterError if not)."""
    module = _EXECUTOR_MODULES.get(spec.executor or '')
    if module is not None and importlib.util.find_spec(module) is None:
        raise ParameterError(f'--executor {spec.executor}: not in this tree yet ({module})')
    for proc in procs:
        if not Path(proc.argv[0]).is_file() and proc.role == DISCOVERY_ROLE:
            raise ParameterError(
                f'--discovery {spec.discovery.server}: {proc.argv[0]} not found (it comes with '
                'the ROS wheels: scripts/setup.sh)'
            )
        if not Path(proc.argv[0]).is_file():
            raise ParameterError(
                f'{proc.argv[0]} not found: build the workspace first (scripts/setup.sh)'
            )


def _spec_options(args: argparse.Namespace) -> dict[str, object]:
    return {
        'lockstep': args.lockstep,
        'duration': args.duration,
        'rate': args.rate,
        'v_max': args.v_max,
        'omega_max': args.omega_max,
        'link_delay': args.link_delay,
        'link_loss': args.link_loss,
        'executor': args.executor,
        'discovery': args.discovery,
        'run_id': args.run_id,
    }


def run_main(argv: Sequence[str]) -> int:
    """``run``: the whole stack; the exit code."""
    prog = PROGS['run']
    args = _run_parser().parse_args(argv)
    if args.run_id is None:
        args.run_id = new_run_id()
    try:
        spec = StackSpec.create(
            args.scenario,
            record=args.record,
            bag=args.bag,
            logs=args.logs,
            params=args.param,
            view=args.view,
            robots_per_process=args.robots_per_process,
            **_spec_options(args),  # type: ignore[arg-type]
        )
        logs = spec.logs or Path(tempfile.mkdtemp(prefix=f'formation-run-{spec.scenario.name}-'))
        spec = dataclasses.replace(spec, logs=logs, summary=spec.summary or logs / 'summary.json')
        procs = processes(spec)
        _check_runnable(spec, procs)
    except (ParameterError, ScenarioError) as err:
        return _fail(prog, str(err))
    if not args.allow_shared_domain:
        domain = check_domain(spec)
        if domain.found:
            return _fail(prog, refusal(domain.found))
        if domain.error:
            print(
                f'{prog}: warning: could not check the ROS domain for another stack '
                f'({domain.error}); starting anyway',
                file=sys.stderr,
                flush=True,
            )
    logs.mkdir(parents=True, exist_ok=True)
    if spec.bag is not None:
        spec.bag.parent.mkdir(parents=True, exist_ok=True)
    ids = _robots_text(spec.robot_ids)
    if spec.robots_per_process > 1:
        ids += f' ({spec.robots_per_process} per process)'
    if spec.discovery.mode != 'local':
        ids += f'; discovery {spec.discovery.mode} ' + (
            spec.discovery.server
            if spec.discovery.mode == 'server'
            else ','.join(spec.discovery.peers)
        )
    print(
        f'{prog}: {spec.scenario.name} ({spec.mode}), robots: {ids}; run id {spec.run_id}; '
        f'logs in {logs}',
        file=sys.stderr,
        flush=True,
    )
    write_run_record(spec, argv)
    result = Supervisor(procs, prog=prog).run()
    write_run_record(spec, argv, result.code)
    _report(prog, spec, result.failed)
    if spec.record and not result.interrupted:
        _verdict(prog, spec)
    return result.code


def _robots_text(ids: Sequence[int]) -> str:
    """``1 2 3``, or ``1-100`` for a longer unbroken run of ids."""
    if len(ids) > 3 and tuple(ids) == tuple(range(ids[0], ids[0] + len(ids))):
        return f'{ids[0]}-{ids[-1]}'
    return ' '.join(str(i) for i in ids)


def _report(prog: str, spec: StackSpec, failed: Sequence[str]) -> None:
    """After the run: the recorder's counts and bag, and where the summary is."""
    lines: list[str] = []
    if spec.record and spec.logs is not None:
        log = spec.logs / 'recorder.log'
        text = log.read_text(errors='replace') if log.is_file() else ''
        lines += [line for line in text.splitlines() if 'messages' in line][-20:]
        if 'recorder' in failed:
            lines.append(
                f'{prog}: the bag may be incomplete; repair it: scripts/bag_repair.sh {spec.bag}'
            )
        lines.append(f'{prog}: recorded to {spec.bag}')
    if spec.summary is not None:
        try:
            summary = read_summary(spec.summary)
        except FormationError as err:
            lines.append(f'{prog}: {err}')
        else:
            if summary is None:
                lines.append(
                    f'{prog}: no summary: the simulator did not write {spec.summary} (it stopped '
                    'before the end of the run, or it has no summary parameter yet)'
                )
            else:
                lines.append(f'{prog}: summary in {spec.summary}')
    if lines:
        print('\n'.join(lines), file=sys.stderr, flush=True)


def verdict_command(spec: StackSpec) -> list[str]:
    """The verdict of a recorded run (formation_ctrl.analysis.verdict, in a process of its
    own: the launcher does not import the analysis), written into the bag folder."""
    assert spec.bag is not None
    command = [*VERDICT, str(spec.bag), '--scenario', str(spec.scenario_path)]
    if spec.summary is not None and spec.summary.is_file():
        command += ['--summary', str(spec.summary)]
    return [*command, '--out', str(spec.bag)]


def _verdict(prog: str, spec: StackSpec) -> bool:
    """Compute and print the verdict of the recorded bag (verdict.json and verdict.md in the
    bag folder); True if it was written. A verdict that cannot be computed is reported; it never
    changes the run's exit code."""
    if spec.bag is None or not spec.bag.is_dir():
        print(f'{prog}: no verdict: no bag at {spec.bag}', file=sys.stderr, flush=True)
        return False
    try:
        done = subprocess.run(
            verdict_command(spec),
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            timeout=VERDICT_TIMEOUT,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired) as err:
        print(f'{prog}: no verdict: {err}', file=sys.stderr, flush=True)
        return False
    lines = done.stdout.splitlines()
    if done.returncode != 0:
        why = (done.stderr.strip().splitlines() or [f'exit {done.returncode}'])[-1]
        lines.append(f'{prog}: no verdict: {why} (retry: python -m {VERDICT[-1]} {spec.bag})')
    else:
        lines.append(f'{prog}: verdict in {spec.bag / "verdict.json"} and verdict.md')
    print('\n'.join(lines), file=sys.stderr, flush=True)
    return done.returncode == 0


def node_main(role: str, argv: Sequence[str]) -> int:
    """``node ROLE``: replace this process by one node (returns only on bad options)."""
    prog = PROGS[role]
    args = _node_parser(role).parse_args(argv)
    options = _spec_options(args)
    for name, roles in _NODE_OPTIONS.items():
        if role not in roles and options[name] not in (None, False):
            option = '--' + name.replace('_', '-')
            why = _WHY_NOT.get((role, name), f'it is an option of {_titles(roles)} only')
            return _fail(prog, f'{option} does not apply to {_title(role)}: {why}')
    try:
        params = [NodeParam.parse(text, role) for text in args.param]
        spec = StackSpec.create(args.scenario, record=False, params=params, **options)  # type: ignore[arg-type]
        if role == 'controller':
            ids = tuple(args.robot)
            for i in ids:
                if i not in spec.robot_ids:
                    raise ParameterError(
                        f'ROBOT {i}: not a robot of {spec.scenario.name!r} '
                        f'(robots {", ".join(str(r) for r in spec.robot_ids)})'
                    )
            if len(set(ids)) != len(ids):
                raise ParameterError(f'ROBOT: each robot once (got {" ".join(map(str, ids))})')
            chosen = [p for p in processes(spec, controllers=[ids]) if p.role == 'controller']
        else:
            chosen = [p for p in processes(spec) if p.role == role]
        _check_runnable(spec, chosen)
    except (ParameterError, ScenarioError) as err:
        return _fail(prog, str(err))
    process = chosen[0]
    os.execve(process.argv[0], process.argv, {**os.environ, **dict(process.env)})


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    usage = (
        'usage: python -m formation_ctrl.launch run [SCENARIO] [options]\n'
        '       python -m formation_ctrl.launch node {sim,controller,virtual_center} '
        'SCENARIO [ROBOT] [options]\n'
        '(--help after a command for its options)'
    )
    if args[:1] == ['run']:
        return run_main(args[1:])
    if args[:1] == ['node'] and len(args) > 1 and args[1] in PROGS and args[1] != 'run':
        return node_main(args[1], args[2:])
    if args[:1] in (['-h'], ['--help']):
        print(usage)
        return 0
    print(usage, file=sys.stderr)
    return EXIT_BAD_OPTION
