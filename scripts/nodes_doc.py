"""Generate the tables of docs/nodes.md from the code: topics, services and parameters.

Every table between a ``<!-- generated: NAME -->`` line and the next ``<!-- end generated -->``
line of docs/nodes.md is rebuilt here: ``interfaces`` (every topic and service of
:mod:`formation_ctrl.ros.interfaces`: type, QoS, publisher) and, per node, ``node:NAME`` (what
the node publishes, subscribes to and serves, from the same table, and its parameters:
:func:`formation_ctrl.ros.params.table_markdown` of the node's ``PARAMETERS``). The prose
between the blocks is kept as written. tests/unit/test_nodes_doc.py checks that the file is
what this script makes of it.

usage: python scripts/nodes_doc.py [--check]      (after `source scripts/env.sh`)
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from formation_ctrl.ros import interfaces as ifc
from formation_ctrl.ros.params import table_markdown

DOC = Path(__file__).resolve().parents[1] / 'docs' / 'nodes.md'
COMMAND = 'python scripts/nodes_doc.py'

_BLOCK = re.compile(
    r'^<!-- generated: (?P<name>[\w:]+) -->\n(?P<body>.*?)^<!-- end generated -->$',
    re.MULTILINE | re.DOTALL,
)


def _qos(spec: ifc.QosSpec) -> str:
    """``reliable, transient_local, keep_last 20000``."""
    depth = f' {spec.depth}' if spec.history == 'keep_last' else ''
    return f'{spec.reliability}, {spec.durability}, {spec.history}{depth}'


def _cell(text: str) -> str:
    """``text`` for a Markdown table cell (a ``|`` would end the cell)."""
    return text.replace('|', '\\|')


def _topic_name(topic: ifc.Topic) -> str:
    """The absolute name in the root stack namespace (``/robot{i}/odom`` for a robot's)."""
    return '/robot{i}/' + topic.name if topic.per_robot else ifc.stack_topic(topic)


@dataclass(frozen=True)
class Subscription:
    """A topic a node subscribes to: ``qos`` if it differs from what publishers offer;
    ``note`` when (lockstep, real time, with a safety filter, ...) or whose (own, neighbours')."""

    topic: ifc.Topic
    note: str = ''
    qos: ifc.QosSpec | None = None


@dataclass(frozen=True)
class NodeDoc:
    """One node: its name (publisher and server name in the interface table), its module, and
    what it subscribes to (the interface table names only publishers)."""

    name: str
    module: str
    subscribes: tuple[Subscription, ...] = ()
    #: Instead of a subscription table: a sentence (the recorder, the viewer, the replayer).
    subscribes_text: str = ''
    #: Instead of the publications the interface table names: a sentence (the replayer).
    publishes_text: str = ''


#: rclpy's /clock subscription (TimeSource: best effort, volatile, depth 1).
_TIME_SOURCE = ifc.QosSpec('best_effort', 'volatile', 'keep_last', 1)
_RECORDED = ', '.join(f'`{_topic_name(t)}`' for t in (*ifc.ROBOT_TOPICS, *ifc.STACK_TOPICS))

NODES: tuple[NodeDoc, ...] = (
    NodeDoc(
        ifc.SIM_NODE,
        'unicycle_sim.sim_node',
        (
            Subscription(ifc.STEP_CMD, 'every robot (but with twist_commands)'),
            Subscription(ifc.CMD_VEL, 'every robot; real time with twist_commands', ifc.LATEST),
        ),
    ),
    NodeDoc(
        ifc.VIRTUAL_CENTER_NODE,
        'formation_ctrl.ros.virtual_center_node',
        (Subscription(ifc.CLOCK),),
    ),
    NodeDoc(
        ifc.CONTROLLER_NODE,
        'formation_ctrl.ros.controller_node',
        (
            Subscription(ifc.ODOM, 'own; lockstep'),
            Subscription(ifc.ODOM, 'own; real time (the newest only)', ifc.LATEST),
            Subscription(ifc.ODOM, "the other robots', with a safety filter (sensing)"),
            Subscription(ifc.VIRTUAL_CENTER),
            Subscription(ifc.TRACKING_ERROR, "the neighbours' (of every configuration)"),
            Subscription(ifc.FORMATION_CHANGES),
            Subscription(ifc.CLOCK, "rclpy's time source (use_sim_time)", _TIME_SOURCE),
        ),
    ),
    NodeDoc(
        ifc.RECORDER_NODE,
        'formation_ctrl.recording.recorder_node',
        subscribes_text=f'the stack topics, by default {_RECORDED}, each with the QoS its '
        'publishers offer; `topics`, `all_topics` and `exclude` change the list '
        '(docs/recording.md)',
    ),
    NodeDoc(
        ifc.OBSERVER_NODE,
        'formation_ctrl.ros.observer_node',
        (
            Subscription(ifc.ODOM, 'every robot', ifc.VIEWER_QOS),
            Subscription(ifc.TRACKING_ERROR, 'every robot', ifc.VIEWER_QOS),
            Subscription(ifc.STATUS, 'every robot', ifc.VIEWER_QOS),
            Subscription(ifc.VIRTUAL_CENTER, '', ifc.VIEWER_QOS),
        ),
    ),
    NodeDoc(
        ifc.VIEWER_NODE,
        'formation_ctrl.recording.foxglove_bridge_node',
        subscribes_text='every topic of the graph but those matching `exclude`, each only while '
        f'a Foxglove client watches it, with {_qos(ifc.VIEWER_QOS)}; and `/clock`',
    ),
    NodeDoc(
        'replayer',
        'formation_ctrl.recording.replay_node',
        subscribes_text='nothing',
        publishes_text="the bag's topics, with their recorded types and QoS (and `/clock` "
        'with `clock`)',
    ),
)

_TOPICS = (*ifc.ROBOT_TOPICS, *ifc.STACK_TOPICS, *ifc.VIEWER_TOPICS)
_SERVICES = (ifc.PERTURB, ifc.CHANGE_FORMATION)


def _publishers(topic: ifc.Topic) -> tuple[str, ...]:
    return tuple(name.strip() for name in topic.publisher.split(','))


def interfaces_table() -> str:
    """Every topic and service of the stack (the ``interfaces`` block)."""
    lines = [
        '| topic | type | QoS (offered) | published by | content |',
        '|---|---|---|---|---|',
    ]
    for t in _TOPICS:
        lines.append(
            f'| `{_topic_name(t)}` | `{t.type_name}` | {_qos(t.qos)} | {t.publisher} | '
            f'{_cell(t.description)} |'
        )
    lines += ['', '| service | type | served by | what it does |', '|---|---|---|---|']
    for s in _SERVICES:
        lines.append(f'| `/{s.name}` | `{s.type_name}` | {s.server} | {_cell(s.description)} |')
    return '\n'.join(lines) + '\n'


def node_block(node: NodeDoc) -> str:
    """What ``node`` publishes, subscribes to and serves, and its parameters."""
    lines: list[str] = []
    published = [t for t in _TOPICS if node.name in _publishers(t)]
    if node.publishes_text:
        lines.append(f'Publishes {node.publishes_text}.')
    elif published:
        lines += ['| publishes | type | QoS |', '|---|---|---|']
        lines += [f'| `{_topic_name(t)}` | `{t.type_name}` | {_qos(t.qos)} |' for t in published]
    if node.subscribes:
        lines += ['', '| subscribes to | type | QoS | which |', '|---|---|---|---|']
        lines += [
            f'| `{_topic_name(s.topic)}` | `{s.topic.type_name}` | '
            f'{_qos(s.qos or s.topic.qos)} | {s.note} |'
            for s in node.subscribes
        ]
    elif node.subscribes_text:
        lines += ['', f'Subscribes to {node.subscribes_text}.']
    served = [s for s in _SERVICES if s.server == node.name]
    if served:
        lines += ['', '| serves | type |', '|---|---|']
        lines += [f'| `/{s.name}` | `{s.type_name}` |' for s in served]
    table = importlib.import_module(node.module).PARAMETERS
    lines += ['', f'Parameters (`{node.module}.PARAMETERS`):', '']
    text = '\n'.join(lines).lstrip('\n') + '\n'
    cells = [dataclasses.replace(p, description=_cell(p.description)) for p in table]
    return text + table_markdown(cells)


def blocks() -> dict[str, str]:
    """Every generated block by name."""
    out = {'interfaces': interfaces_table()}
    out.update({f'node:{n.name}': node_block(n) for n in NODES})
    return out


def render(text: str) -> str:
    """``text`` (docs/nodes.md) with every generated block rebuilt. A ValueError names a block
    the generator does not know, or one it knows that the text lacks."""
    made = blocks()
    seen: set[str] = set()

    def replace(match: re.Match[str]) -> str:
        name = match.group('name')
        if name not in made:
            raise ValueError(f'{DOC.name}: unknown generated block {name!r}')
        seen.add(name)
        return f'<!-- generated: {name} -->\n{made[name]}<!-- end generated -->'

    out = _BLOCK.sub(replace, text)
    missing = sorted(set(made) - seen)
    if missing:
        raise ValueError(f'{DOC.name}: no generated block for {", ".join(missing)}')
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=COMMAND, description=__doc__.splitlines()[0])
    parser.add_argument(
        '--check', action='store_true', help='exit 1 if the file is not up to date'
    )
    args = parser.parse_args(argv)
    text = DOC.read_text(encoding='utf-8')
    new = render(text)
    if args.check:
        if new != text:
            print(f'{DOC} is out of date: run {COMMAND}', file=sys.stderr)
            return 1
        return 0
    if new != text:
        DOC.write_text(new, encoding='utf-8')
        print(f'wrote {DOC}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
