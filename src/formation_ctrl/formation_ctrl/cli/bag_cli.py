"""Command line for bags without ROS: ``repair`` (scripts/bag_repair.sh) and ``info``.

Usage::

    python -m formation_ctrl.cli.bag_cli repair BAG [--no-backup] [--force]
    python -m formation_ctrl.cli.bag_cli info BAG [--json]

``repair`` makes a bag whose recorder was killed, or whose files are damaged, open again (see
:func:`formation_ctrl.recording.repair.repair_bag`) and prints what it kept and dropped (chunks,
messages per topic); exit status 0 on success (also when the bag was intact), 1 if the bag
cannot be repaired. ``info`` verifies a complete bag (every CRC) and prints its topics, types,
counts, time range, custom data and what the checks noted.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.reader import open_bag
from formation_ctrl.recording.repair import INTACT, METADATA_ONLY, repair_bag


def _repair(args: argparse.Namespace) -> int:
    report = repair_bag(args.bag, backup=not args.no_backup, force=args.force)
    if report.status == INTACT:
        print(
            f'{report.path}: intact: {report.messages} messages in {report.chunks} chunks, every '
            'CRC holds and metadata.yaml agrees (nothing to repair)'
        )
        return 0
    if report.status == METADATA_ONLY:
        print(
            f'{report.path}: the MCAP file is intact ({report.messages} messages in '
            f'{report.chunks} chunks); metadata.yaml and counts.json rewritten from it'
        )
        return 0
    print(
        f'{report.path}: repaired (MCAP file rewritten): kept {report.chunks} chunks with '
        f'{report.messages} messages; dropped {report.chunks_dropped} damaged chunks and '
        f'{report.dropped_bytes} unreadable bytes'
    )
    for line in report.damage:
        print(f'  damaged: {line}')
    topics = sorted(set(report.counts) | set(report.dropped))
    for topic in topics:
        lost = report.dropped.get(topic, 0)
        print(f'  {topic}: kept {report.counts.get(topic, 0)}, dropped {lost}')
    if report.dropped_basis:
        print(f'{report.path}: dropped counts from {report.dropped_basis}')
    if report.backup is not None:
        print(f'{report.path}: the original file is kept as {report.backup}')
    return 0


def _info(args: argparse.Namespace) -> int:
    info = open_bag(args.bag)
    custom = {k: v for k, v in info.custom_data.items() if k != 'scenario_yaml'}
    summary: dict[str, object] = {
        'bag': str(info.path),
        'file': str(info.mcap_path),
        'messages': info.message_count,
        'start_ns': info.start_ns,
        'end_ns': info.end_ns,
        'duration_s': (info.end_ns - info.start_ns) * 1e-9,
        'topics': {t.name: {'type': t.type_name, 'count': t.count} for t in info.topics.values()},
        'custom_data': custom,
        'notes': list(info.notes),
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f'bag:      {summary["bag"]}')
    print(f'messages: {info.message_count} over {(info.end_ns - info.start_ns) * 1e-9:.3f} s')
    width = max((len(t) for t in info.topics), default=1)
    for topic in sorted(info.topics.values(), key=lambda t: t.name):
        print(f'  {topic.name:<{width}}  {topic.count:>8}  {topic.type_name}')
    for key, value in custom.items():
        print(f'{key}: {value}')
    for note in info.notes:
        print(f'note: {note}')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m formation_ctrl.cli.bag_cli', description='Repair or describe a bag.'
    )
    sub = parser.add_subparsers(dest='command', required=True)
    repair = sub.add_parser(
        'repair',
        help='make a bag of a killed recorder open again',
        description='Make a bag whose recorder was killed (SIGKILL, power loss) or whose files '
        'are damaged open again: copy every intact MCAP chunk (CRC checked; the scan resumes '
        'after a damaged one) into a new, indexed MCAP file (the old file is kept as '
        '<file>.truncated, .damaged or .orig) and rewrite metadata.yaml and counts.json. A '
        'bag that reads back completely is left alone; if only metadata.yaml is wrong, only it '
        'is rewritten.',
        epilog='Exit status 0 when the bag opens afterwards, 1 if nothing could be recovered. '
        'See docs/recording.md.',
    )
    repair.add_argument('bag', help='bag directory (or its MCAP file)')
    repair.add_argument('--no-backup', action='store_true', help='do not keep the old file')
    repair.add_argument('--force', action='store_true', help='rewrite even an intact bag')
    info = sub.add_parser('info', help='topics, counts and custom data of a bag')
    info.add_argument('bag', help='bag directory (or its MCAP file)')
    info.add_argument('--json', action='store_true', help='print JSON')
    args = parser.parse_args(argv)
    try:
        return _repair(args) if args.command == 'repair' else _info(args)
    except BagError as exc:
        print(f'bag_tool: {exc}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
