"""Seeded fuzzing of the scenario loader: mutations of every config/*.yaml.

Each case is a mutated scenario file (wrong types, missing and unknown keys, extreme numbers,
hostile expressions, alias bombs, deep nesting, bad encodings, truncations, byte noise). The
loader must end every case either with a Scenario or with a ScenarioError whose message is
short (< 1 KB) and names the file and a key path (or, for problems of the file itself, what is
wrong with it): no other exception (no traceback), and no case may take longer than
PER_CASE_SECONDS (a hang is stopped by an alarm and reported). The cases are a pure function of
SEED; the count and the time are printed (``pytest -s``) and recorded as test properties.

Durations are cut to just after the last perturbation (at least 1 s) before mutating, so that
a mutation that stays valid costs a fraction of a second to validate.
"""

from __future__ import annotations

import copy
import math
import random
import re
import signal
import time
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from formation_ctrl.core.errors import ScenarioError
from formation_ctrl.core.scenario import Scenario, load_scenario

CONFIG = Path(__file__).resolve().parents[2] / 'config'
CONFIGS = sorted(p.stem for p in CONFIG.glob('*.yaml'))
SEED = 20_240_612
STRUCTURAL_CASES = 150  # per config file
TEXT_CASES = 50  # per config file
PER_CASE_SECONDS = 10.0
MAX_MESSAGE = 1024

#: Problems of the file itself, which have no key path.
FILE_LEVEL = re.compile(
    r'^(invalid YAML|not UTF-8|YAML nested|YAML has more|YAML alias|file larger|'
    r'not a regular file|cannot read)'
)
#: A key path at the start of a message, e.g. robots[1].gains.c_theta or robots[0] (id 1).
_SEGMENT = r"(?:[A-Za-z_][\w-]*|'[^']*'|\"[^\"]*\")"
KEY_PATH = re.compile(rf'^(\(top level\)|{_SEGMENT}(?:\[\d+\]|\.{_SEGMENT})*)( \(id \d+\))?: ')


def _nested(depth: int) -> list[Any]:
    value: list[Any] = [1]
    for _ in range(depth):
        value = [value]
    return value


HOSTILE_VALUES: list[object] = [
    None,
    True,
    False,
    'x',
    '',
    [],
    {},
    [1, 2, 3],
    {'a': 1},
    -1,
    0,
    1,
    2**63,
    10**400,
    -(10**400),
    1e308,
    -1e308,
    1e-308,
    -0.0,
    math.nan,
    math.inf,
    -math.inf,
    'nan',
    '1e999',
    'é' * 50,
    'x' * 20_000,
    _nested(36),
]
HOSTILE_EXPRESSIONS = [
    'sqrt((t - 10)**2)',
    'sqrt(t**2)',
    'abs(t)',
    'sin(' * 30 + 't' + ')' * 30,
    't**' * 25 + 't',
    '-' * 300 + 't',
    '(' * 250 + 't' + ')' * 250,
    '10**10**10',
    '9' * 500,
    '1/(t - 5)',
    'log(t - 1)',
    'sqrt(1 - t)',
    'asin(t)',
    '(-1)**t',
    'exp(1000*t)',
    '1e300*t',
    'tan(t)',
    '__import__("os").system("true")',
    'lambda: 1',
    't if t else 1',
    'sin(t, t)',
    'pi**pi**pi**pi',
    '1e-320*t',
    't' + '+t' * 450,
    '0.4*t - 0.02*t**2',
    '1e6*sin(t)',
    'sin(1e9*t)',
    '\x00',
    'é',
]
EXTREME_NUMBERS: list[object] = [
    0,
    -0.0,
    -1,
    1e-300,
    1e-9,
    1e6,
    1e7,
    1e300,
    1e308,
    -1e308,
    10**30,
    10**400,
    math.nan,
    math.inf,
    2**63 - 1,
]
#: Valid but unusual expressions: they reach the trajectory and period checks.
PLAUSIBLE_EXPRESSIONS = [
    '0',
    '0.3*t',
    '-0.4*t',
    '2*sin(0.3*t)',
    '0.5 - 0.2*cos(0.25*t)',
    '0.13*t - pi/2',
    '-0.25*t',
    '3*sin(0.13*t) + 0.01*t**2',
    'atan(t - 5)',
    '0.1*tanh(t - 3)',
]
BOMB = '\n'.join(
    ['b0: &b0 [x, x, x, x, x, x, x, x, x]']
    + [f'b{k}: &b{k} [' + ', '.join([f'*b{k - 1}'] * 9) + ']' for k in range(1, 10)]
)


class HangError(Exception):
    """A case took longer than PER_CASE_SECONDS."""


def _shortened(name: str) -> dict[str, Any]:
    data = yaml.safe_load((CONFIG / f'{name}.yaml').read_text(encoding='utf-8'))
    times = [float(p['time']) for p in data.get('perturbations') or []]
    data['duration'] = max([0.0, *times]) + 1.0
    return data


def _paths(node: object, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """Every key path of a parsed YAML tree (mapping keys and list indices)."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield (*prefix, key)
            yield from _paths(value, (*prefix, key))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            yield (*prefix, index)
            yield from _paths(value, (*prefix, index))


def _parent(data: Any, path: tuple[Any, ...]) -> Any:
    node = data
    for key in path[:-1]:
        node = node[key]
    return node


def _is_expression(path: tuple[Any, ...]) -> bool:
    return (path[:1] == ('virtual_centre',) and path[-1] in ('x', 'y', 'theta')) or (
        len(path) == 4 and path[0] == 'robots' and path[2] == 'offset'
    )


def _structural(rng: random.Random, base: dict[str, Any]) -> tuple[str, str]:
    """One structural mutation: (description, YAML text)."""
    data = copy.deepcopy(base)
    paths = list(_paths(data))
    kind = rng.choice(
        ['type', 'delete', 'unknown', 'extreme', 'expression', 'expression', 'tweak', 'tweak']
    )
    value: object = None
    path: tuple[Any, ...]
    if kind == 'tweak':  # a plausible change: a scaled number or another valid expression
        path = rng.choice(paths)
        old = _parent(data, path)[path[-1]]
        if _is_expression(path):
            value = rng.choice(PLAUSIBLE_EXPRESSIONS)
        elif isinstance(old, int | float) and not isinstance(old, bool):
            value = old * rng.choice([0.1, 0.5, 2.0, 10.0, -1.0])
        else:
            value = old
        _parent(data, path)[path[-1]] = value
    elif kind == 'expression':
        path = rng.choice([p for p in paths if _is_expression(p)])
        value = rng.choice(HOSTILE_EXPRESSIONS)
        _parent(data, path)[path[-1]] = value
    elif kind == 'extreme':
        numeric = [p for p in paths if isinstance(_parent(data, p)[p[-1]], int | float)]
        path = rng.choice(numeric)
        value = rng.choice(EXTREME_NUMBERS)
        _parent(data, path)[path[-1]] = value
    elif kind == 'delete':
        path = rng.choice(paths)
        del _parent(data, path)[path[-1]]
    elif kind == 'unknown':
        mappings = [()] + [p for p in paths if isinstance(_parent(data, p)[p[-1]], dict)]
        path = rng.choice(mappings)
        node: dict[Any, Any] = data if not path else _parent(data, path)[path[-1]]
        value = rng.choice(HOSTILE_VALUES)
        key: object = rng.choice(['zz_unknown', 'C_xe', 'gain', 1, None])
        node[key] = value
    else:
        path = rng.choice(paths)
        value = rng.choice(HOSTILE_VALUES)
        _parent(data, path)[path[-1]] = value
    text = yaml.safe_dump(data, allow_unicode=True, width=10_000)
    where = '.'.join(map(str, path))
    return f'{kind} {where} = {str(value)[:40]!r}', text


def _textual(rng: random.Random, text: str) -> tuple[str, str | bytes]:
    """One mutation of the file's text or bytes: (description, content)."""
    kind = rng.choice(
        ['bomb', 'deep', 'encoding', 'nul', 'truncate', 'noise', 'tabs', 'anchor', 'number']
    )
    if kind == 'bomb':
        levels = rng.choice([3, 5, 9])
        bomb = '\n'.join(BOMB.splitlines()[: levels + 1])
        key = rng.choice(['robots', 'edges', 'perturbations', 'description'])
        content: str | bytes = (
            bomb
            + '\n'
            + re.sub(rf'^{key}:.*$', f'{key}: *b{levels}\nzz_{key}:', text, count=1, flags=re.M)
        )
    elif kind == 'deep':
        depth = rng.choice([33, 100, 2000])
        content = text + f'zz_deep: {"[" * depth}1{"]" * depth}\n'
    elif kind == 'encoding':
        raw = bytearray(text.encode('utf-8'))
        at = rng.randrange(len(raw))
        raw[at : at + 1] = rng.choice([b'\xff', b'\xc3', b'\xe9', b'\xed\xa0\x80'])
        content = bytes(raw)
    elif kind == 'nul':
        at = rng.randrange(len(text))
        content = text[:at] + rng.choice(['\x00', '\x1b', '\ufeff', '\u2028']) + text[at:]
    elif kind == 'truncate':
        content = text[: rng.randrange(len(text))]
    elif kind == 'noise':
        raw = bytearray(text.encode('utf-8'))
        for _ in range(rng.randint(1, 8)):
            raw[rng.randrange(len(raw))] = rng.choice(b'[]{}:,&*!|>-?#%@` \n\t"\'')
        content = bytes(raw)
    elif kind == 'tabs':
        content = text.replace('  ', '\t', rng.randint(1, 5))
    elif kind == 'anchor':
        content = text.replace('robots:', 'robots: &r', 1).replace(
            'edges:', 'edges: *r\nzz_edges:', 1
        )
    else:
        numbers = list(re.finditer(r'(?<![\w.])-?\d+\.?\d*(e[-+]?\d+)?', text))
        match = rng.choice(numbers)
        new = rng.choice(['1e999', '-1e999', '0x7fffffffffffffff', '9' * 400, '.nan', '1_0'])
        content = text[: match.start()] + new + text[match.end() :]
    return kind, content


def _cases(name: str) -> Iterator[tuple[str, str | bytes]]:
    rng = random.Random(f'{SEED}:{name}')
    base = _shortened(name)
    text = yaml.safe_dump(base, allow_unicode=True, width=10_000)
    for _ in range(STRUCTURAL_CASES):
        yield _structural(rng, base)
    for _ in range(TEXT_CASES):
        yield _textual(rng, text)


def _alarm(signum: int, frame: types.FrameType | None) -> None:
    raise HangError(f'no answer within {PER_CASE_SECONDS} s')


def _load(path: Path) -> Scenario | ScenarioError:
    """load_scenario(path) under an alarm; pytest-timeout's own alarm is restored after."""
    previous = signal.signal(signal.SIGALRM, _alarm)
    remaining, _ = signal.setitimer(signal.ITIMER_REAL, PER_CASE_SECONDS)
    start = time.monotonic()
    try:
        return load_scenario(path)
    except ScenarioError as exc:
        return exc
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        if remaining > 0:
            signal.setitimer(signal.ITIMER_REAL, max(1e-3, remaining - (time.monotonic() - start)))


def _problem(path: Path, result: Scenario | ScenarioError) -> str | None:
    """What is wrong with the loader's answer (None: nothing)."""
    if isinstance(result, Scenario):
        long = [w for w in result.warnings if len(w) >= MAX_MESSAGE]
        return f'a warning of {len(long[0])} characters' if long else None
    message = str(result)
    if len(message) >= MAX_MESSAGE:
        return f'message of {len(message)} characters: {message[:200]!r}...'
    prefix = f'{path}: '
    if not message.startswith(prefix):
        return f'message does not name the file: {message[:200]!r}'
    rest = message[len(prefix) :]
    if not (FILE_LEVEL.match(rest) or KEY_PATH.match(rest)):
        return f'message names no key path: {message[:300]!r}'
    return None


@pytest.mark.parametrize('name', CONFIGS)
def test_every_mutation_of_a_config_file_ends_in_a_scenario_or_a_short_keyed_error(
    name: str, tmp_path: Path, record_property: Callable[[str, object], None]
) -> None:
    failures = []
    counts = {'cases': 0, 'valid': 0, 'refused': 0}
    slowest = 0.0
    start = time.monotonic()
    for number, (what, content) in enumerate(_cases(name)):
        path = tmp_path / f'{name}_{number}.yaml'
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding='utf-8', errors='surrogatepass')
        began = time.monotonic()
        try:
            result = _load(path)
        except HangError as exc:
            failures.append(f'case {number} ({what}): {exc}')
            continue
        except Exception as exc:  # noqa: BLE001 (any other exception is the failure under test)
            failures.append(f'case {number} ({what}): {type(exc).__name__}: {str(exc)[:300]}')
            continue
        finally:
            slowest = max(slowest, time.monotonic() - began)
            counts['cases'] += 1
        counts['valid' if isinstance(result, Scenario) else 'refused'] += 1
        problem = _problem(path, result)
        if problem is not None:
            failures.append(f'case {number} ({what}): {problem}')
    elapsed = time.monotonic() - start
    summary = (
        f'fuzz {name}: {counts["cases"]} cases ({counts["valid"]} valid, {counts["refused"]} '
        f'refused) in {elapsed:.1f} s, slowest {slowest:.2f} s'
    )
    print(summary)
    for key, value in counts.items():
        record_property(f'fuzz_{key}', value)
    record_property('fuzz_seconds', round(elapsed, 2))
    assert not failures, summary + '\n' + '\n'.join(failures[:20])
