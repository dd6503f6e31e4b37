"""Seeded fuzzing of bag reading and repair: damaged copies of a recorded bag.

The bags are written with BagWriter from synthetic messages of every type in the stack's topic
table (no ROS process), uncompressed and with zstd chunks, in small chunks so that every
record kind occurs several times. Each case damages one copy: a random byte flipped anywhere,
a byte flipped inside a record of each kind (magic, header, chunk, message index, metadata,
DataEnd, schema, channel, statistics, chunk index, metadata index, summary offset, footer), a
run of random, zero or 0xFF bytes, a cut at a random offset or inside a record of each kind,
or damage to metadata.yaml (flips, cuts, invalid UTF-8).

For every case:

* reading (open_bag, read_messages, decoding every message with the definitions stored in
  the bag) either returns exactly the original messages, equal byte for byte and decoding to
  the same values, or raises BagError; "exact" is split into intact and noted (the damage hit
  a redundant part, e.g. a summary rebuilt from the intact data section, and BagInfo.notes
  says so);
* repair (repair_bag) either raises BagError or leaves a bag that opens and whose messages are
  a subsequence of the original (in order, byte for byte) that decode; if reading was exact,
  repair keeps every message; no ``.repairing`` file is left behind.

Any other exception (a traceback), a case longer than PER_CASE_SECONDS (a hang, stopped by an
alarm) or a wrong result fails the test. The cases are a pure function of SEED; the counts are
printed (``pytest -s``) and recorded as test properties.
"""

from __future__ import annotations

import functools
import random
import shutil
import signal
import time
import types
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from formation_ctrl.recording.errors import BagError
from formation_ctrl.recording.reader import BagMessage, MessageDecoder, open_bag, read_messages
from formation_ctrl.recording.repair import repair_bag

from ..unit.bag_helpers import record_spans, stack_bag

SEED = 20_261_215
STEPS = 8
CHUNK_SIZE = 4096
RANDOM_FLIPS = 100
FLIPS_PER_KIND = 5
RUNS = 40
RANDOM_CUTS = 25
CUTS_PER_KIND = 2
METADATA_CASES = 16
PER_CASE_SECONDS = 10.0


class HangError(Exception):
    pass


def _alarm(signum: int, frame: types.FrameType | None) -> None:
    raise HangError(f'no answer within {PER_CASE_SECONDS} s')


def _bounded(call: Callable[[], Any]) -> Any:
    """``call()`` under an alarm; pytest-timeout's own alarm is restored after."""
    previous = signal.signal(signal.SIGALRM, _alarm)
    remaining, _ = signal.setitimer(signal.ITIMER_REAL, PER_CASE_SECONDS)
    start = time.monotonic()
    try:
        return call()
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        if remaining > 0:
            signal.setitimer(signal.ITIMER_REAL, max(1e-3, remaining - (time.monotonic() - start)))


Mutant = tuple[str, bytes, bytes]  # (what, MCAP bytes, metadata.yaml bytes)


def _flip(data: bytes, offset: int, rng: random.Random) -> bytes:
    out = bytearray(data)
    out[offset] ^= rng.randrange(1, 256)
    return bytes(out)


def _cases(mcap: bytes, meta: bytes, rng: random.Random) -> Iterator[Mutant]:
    spans = record_spans(mcap)
    kinds: dict[str, list[tuple[int, int]]] = {}
    for kind, start, end in spans:
        kinds.setdefault(kind, []).append((start, end))
    for _ in range(RANDOM_FLIPS):
        offset = rng.randrange(len(mcap))
        yield f'flip at {offset}', _flip(mcap, offset, rng), meta
    for kind, where in sorted(kinds.items()):
        for _ in range(FLIPS_PER_KIND):
            start, end = rng.choice(where)
            offset = rng.randrange(start, end)
            yield f'flip in {kind} at {offset}', _flip(mcap, offset, rng), meta
    for _ in range(RUNS):
        length = rng.randrange(2, 65)
        start = rng.randrange(len(mcap) - length)
        fill = rng.choice(['random', 'zeros', 'ones'])
        run = {
            'random': bytes(rng.randrange(256) for _ in range(length)),
            'zeros': bytes(length),
            'ones': b'\xff' * length,
        }[fill]
        yield (
            f'{length} {fill} bytes at {start}',
            mcap[:start] + run + mcap[start + length :],
            meta,
        )
    for _ in range(RANDOM_CUTS):
        cut = rng.randrange(len(mcap))
        yield f'cut at {cut}', mcap[:cut], meta
    for kind, where in sorted(kinds.items()):
        for _ in range(CUTS_PER_KIND):
            start, end = rng.choice(where)
            cut = rng.randrange(start, end)
            yield f'cut in {kind} at {cut}', mcap[:cut], meta
    for n in range(METADATA_CASES):
        choice = n % 4
        if choice == 0:
            offset = rng.randrange(len(meta))
            yield f'metadata.yaml flip at {offset}', mcap, _flip(meta, offset, rng)
        elif choice == 1:
            cut = rng.randrange(len(meta))
            yield f'metadata.yaml cut at {cut}', mcap, meta[:cut]
        elif choice == 2:
            offset = rng.randrange(len(meta))
            bad = meta[:offset] + b'\xc3\x28' + meta[offset:]
            yield f'metadata.yaml invalid UTF-8 at {offset}', mcap, bad
        else:
            start = rng.randrange(len(meta) - 8)
            yield (
                f'metadata.yaml zeros at {start}',
                mcap,
                meta[:start] + bytes(8) + meta[start + 8 :],
            )


def _definitions(info: Any) -> dict[str, str]:
    return {t.type_name: t.definition for t in info.topics.values() if t.definition}


def _decode_all(info: Any, messages: list[BagMessage]) -> None:
    """Decode every message with the definitions stored in the bag."""
    decoder = MessageDecoder(info)
    for m in messages:
        decoder.decode(m.data, m.type_name)


def _is_subsequence(part: list[BagMessage], whole: list[BagMessage]) -> bool:
    rest = iter(whole)
    return all(any(m == w for w in rest) for m in part)


def _read(
    bag: Path, original: list[BagMessage], definitions: dict[str, str]
) -> tuple[str, str | None]:
    """``(outcome, problem)`` of reading a damaged bag: the same bytes decoded with the same
    definitions are the same values."""
    try:
        info = open_bag(bag)
        got = list(read_messages(info))
        _decode_all(info, got)
    except BagError:
        return 'refused (BagError)', None
    if got != original or _definitions(info) != definitions:
        return (
            'wrong',
            f'{len(got)} messages read, not the {len(original)} written or not the same',
        )
    if not info.notes:
        return 'exact', None
    return 'exact, noted: ' + _note_kind(info.notes), None


def _note_kind(notes: tuple[str, ...]) -> str:
    return '; '.join(sorted({'summary rebuilt' if 'rebuilt' in n else n[:40] for n in notes}))


def _repair(bag: Path, original: list[BagMessage], read_exact: bool) -> tuple[str, str | None]:
    """``(outcome, problem)`` of repairing a damaged bag."""
    try:
        report = repair_bag(bag)
        info = open_bag(bag)
        got = list(read_messages(info))
        _decode_all(info, got)
    except BagError:
        outcome, problem = 'refused (BagError)', None
    else:
        if not _is_subsequence(got, original):
            return 'wrong', f'{len(got)} messages after repair are not a subsequence'
        if read_exact and len(got) != len(original):
            return 'wrong', f'repair of a readable bag kept {len(got)} of {len(original)}'
        kept = 'all' if len(got) == len(original) else 'some' if got else 'none'
        outcome, problem = f'{report.status}, kept {kept}', None
    litter = sorted(p.name for p in bag.iterdir() if p.name.endswith(('.repairing', '.tmp')))
    return outcome, (f'left {litter}' if litter else problem)


@pytest.mark.parametrize('compression', ['none', 'zstd'])
def test_every_damaged_bag_reads_exactly_or_is_refused_and_repairs_to_a_subsequence(
    compression: str, tmp_path: Path, record_property: Callable[[str, object], None]
) -> None:
    clean = tmp_path / 'clean'
    original = stack_bag(clean, STEPS, compression=compression, chunk_size=CHUNK_SIZE)
    definitions = _definitions(open_bag(clean))
    mcap_name = 'clean_0.mcap'
    mcap = (clean / mcap_name).read_bytes()
    meta = (clean / 'metadata.yaml').read_bytes()
    rng = random.Random(f'{SEED}-{compression}')
    failures: list[str] = []
    reads: Counter[str] = Counter()
    repairs: Counter[str] = Counter()
    slowest = 0.0
    start = time.monotonic()
    for number, (what, data, text) in enumerate(_cases(mcap, meta, rng)):
        bag = tmp_path / f'case{number}'
        bag.mkdir()
        (bag / mcap_name).write_bytes(data)
        (bag / 'metadata.yaml').write_bytes(text)
        shutil.copy(clean / 'counts.json', bag / 'counts.json')
        began = time.monotonic()
        try:
            read, problem = _bounded(functools.partial(_read, bag, original, definitions))
            if problem is None:
                exact = read.startswith('exact')
                repaired, problem = _bounded(functools.partial(_repair, bag, original, exact))
                repairs[repaired] += 1
            reads[read] += 1
        except HangError as exc:
            problem = str(exc)
        except Exception as exc:  # noqa: BLE001 (any other exception is the failure under test)
            problem = f'{type(exc).__name__}: {str(exc)[:300]}'
        slowest = max(slowest, time.monotonic() - began)
        if problem is not None:
            failures.append(f'case {number} ({what}): {problem}')
        shutil.rmtree(bag)
    elapsed = time.monotonic() - start
    cases = sum(reads.values()) + sum(1 for f in failures if 'wrong' not in f)
    summary = (
        f'bag fuzz ({compression}): {cases} cases in {elapsed:.1f} s (slowest {slowest:.2f} s); '
        f'read: {dict(sorted(reads.items()))}; repair: {dict(sorted(repairs.items()))}'
    )
    print(summary)
    record_property('fuzz_cases', cases)
    for key, value in {**reads, **{f'repair {k}': v for k, v in repairs.items()}}.items():
        record_property(f'fuzz_{key}', value)
    record_property('fuzz_seconds', round(elapsed, 2))
    assert not failures, summary + '\n' + '\n'.join(failures[:20])
