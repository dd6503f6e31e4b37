"""Reading a scenario file within its limits: the file, its text, its YAML (before anything is
built), and the digest that lets a validated text be trusted later."""

from __future__ import annotations

import hashlib
import os
import re
import stat
from pathlib import Path
from typing import Any, cast

import yaml

from formation_ctrl.core.errors import ScenarioError
from formation_ctrl.core.scenario.bounds import VALIDATOR_VERSION

__all__ = [
    'MAX_FILE_BYTES',
    'MAX_YAML_DEPTH',
    'MAX_YAML_NODES',
    'key_text',
    'load_yaml',
    'read_scenario_text',
    'scenario_digest',
]

#: Largest scenario file [bytes] (a 100-robot file is about 25 kB).
MAX_FILE_BYTES = 2 * 1024 * 1024
#: Deepest YAML nesting [levels] (a scenario needs 4).
MAX_YAML_DEPTH = 32
#: Most YAML nodes, every alias expanded (a 100-robot file has about 3000).
MAX_YAML_NODES = 200_000


_PLAIN_KEY = re.compile(r'[A-Za-z_][A-Za-z0-9_-]{0,39}')


def key_text(key: object) -> str:
    """A key as it appears in a key path: plain names as they are, anything else quoted."""
    if isinstance(key, str) and _PLAIN_KEY.fullmatch(key):
        return key
    text = str(key) if not isinstance(key, str) else key
    return repr(text if len(text) <= 30 else text[:27] + '...')


def read_scenario_text(path: str | Path) -> str:
    """The text of a scenario file: a regular file of at most MAX_FILE_BYTES, UTF-8.

    Raises ScenarioError naming the file (missing, not a regular file, too large, not UTF-8).
    """
    source = str(path)
    try:
        info = os.stat(path)
        if not stat.S_ISREG(info.st_mode):
            raise ScenarioError(f'{source}: not a regular file (scenarios must be plain files)')
        with open(path, 'rb') as handle:
            if not stat.S_ISREG(os.fstat(handle.fileno()).st_mode):
                raise ScenarioError(f'{source}: not a regular file')
            data = handle.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f'{source}: cannot read scenario ({exc.strerror})') from exc
    if len(data) > MAX_FILE_BYTES:
        raise ScenarioError(f'{source}: file larger than {MAX_FILE_BYTES} bytes')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f'{source}: not UTF-8 text (byte {data[exc.start]:#04x} at offset {exc.start})'
        ) from exc


def scenario_digest(text: str) -> str:
    """SHA-256 (hex) of a scenario's text and :data:`VALIDATOR_VERSION`.

    Whoever validated the text in full may hand this to :func:`load_scenario` as
    ``trusted_digest`` so that later loads of the same text skip the expensive checks.
    """
    digest = hashlib.sha256(VALIDATOR_VERSION.encode())
    digest.update(b'\0')
    digest.update(text.encode('utf-8', 'surrogatepass'))
    return digest.hexdigest()


def _yaml_error(source: str, exc: Exception) -> ScenarioError:
    """A ScenarioError for a YAML error: its context and problem, where, at most 200 chars."""
    parts = [getattr(exc, name, None) for name in ('context', 'problem')]
    words = ' '.join(p for p in parts if isinstance(p, str)) or str(exc)
    text = ' '.join(words.split())
    if len(text) > 200:
        text = text[:197] + '...'
    mark = getattr(exc, 'problem_mark', None)
    if mark is not None and isinstance(parts[1], str):
        text += f' at line {mark.line + 1}, column {mark.column + 1}'
    return ScenarioError(f'{source}: invalid YAML ({text})')


def _check_yaml_shape(text: str, source: str) -> None:
    """Refuse too deep or too large YAML before building it (alias expansions counted).

    Walks the parser's events (no recursion): every node counts once, an alias counts the
    size of the node it names, and its depth adds to where it is used.
    """
    nodes = 0
    depth = 0
    sizes: dict[str, tuple[int, int]] = {}  # anchor -> (nodes, depth) of the anchored node
    open_nodes: list[list[Any]] = []  # [anchor, nodes at start, depth at start, deepest]
    try:
        for event in yaml.parse(text, Loader=yaml.CSafeLoader):
            if isinstance(event, yaml.AliasEvent):
                anchor = cast(str, event.anchor)
                if anchor not in sizes:
                    if any(entry[0] == anchor for entry in open_nodes):
                        raise ScenarioError(
                            f'{source}: YAML alias *{key_text(anchor)} refers to a node that '
                            'contains it (recursive structures are not allowed)'
                        )
                    continue  # an undefined alias: the loader names it below
                count, below = sizes[anchor]
                nodes += count
                deepest = depth + below
            elif isinstance(event, yaml.ScalarEvent):
                nodes += 1
                deepest = depth
                if event.anchor is not None:
                    sizes[event.anchor] = (1, 0)
            elif isinstance(event, yaml.SequenceStartEvent | yaml.MappingStartEvent):
                nodes += 1
                depth += 1
                deepest = depth
                open_nodes.append([event.anchor, nodes - 1, depth, depth])
            elif isinstance(event, yaml.SequenceEndEvent | yaml.MappingEndEvent):
                anchor, start, level, reached = open_nodes.pop()
                if anchor is not None:
                    sizes[anchor] = (nodes - start, reached - level + 1)
                depth -= 1
                deepest = reached
            else:
                continue
            if open_nodes:
                open_nodes[-1][3] = max(open_nodes[-1][3], deepest)
            if deepest > MAX_YAML_DEPTH:
                raise ScenarioError(
                    f'{source}: YAML nested deeper than {MAX_YAML_DEPTH} levels (aliases expanded)'
                )
            if nodes > MAX_YAML_NODES:
                raise ScenarioError(
                    f'{source}: YAML has more than {MAX_YAML_NODES} nodes with its aliases '
                    'expanded (an alias bomb?)'
                )
    except yaml.YAMLError as exc:
        raise _yaml_error(source, exc) from exc


def load_yaml(text: str, source: str) -> object:
    """The YAML of ``text`` (the safe loader) after :func:`_check_yaml_shape`."""
    _check_yaml_shape(text, source)
    try:
        return yaml.load(text, Loader=yaml.CSafeLoader)  # noqa: S506 (the safe loader)
    except yaml.YAMLError as exc:
        raise _yaml_error(source, exc) from exc
    except (RecursionError, MemoryError, ValueError, OverflowError) as exc:
        raise ScenarioError(f'{source}: YAML cannot be loaded ({type(exc).__name__})') from exc
