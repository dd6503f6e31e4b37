"""Building ScenarioError messages that name the file, the key path and the value, and the
type checks every key goes through."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from numbers import Integral, Real
from typing import Any, cast

from formation_ctrl.core.errors import ExpressionError, ScenarioError, shorten
from formation_ctrl.core.expressions import TimeFunction, is_real_number
from formation_ctrl.core.scenario.bounds import MAX_GAIN, MAX_STRING
from formation_ctrl.core.scenario.files import key_text
from formation_ctrl.core.scenario.model import Edge

__all__ = ['Checker', 'join']


def join(path: str, key: str) -> str:
    """``path.key`` (``key`` alone at the top level)."""
    return f'{path}.{key}' if path else key


class Checker:
    """Builds ScenarioError messages that name the file, the key path and the value."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, why: str, value: object = None, show: bool = True) -> ScenarioError:
        got = f' (got {shorten(value)})' if show else ''
        return ScenarioError(f'{self.source}: {path or "(top level)"}: {why}{got}')

    def mapping(self, value: object, path: str, allowed: Sequence[str]) -> Mapping[Any, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(path, 'expected a mapping', value)
        for key in value:
            if key not in allowed:
                where = join(path, key_text(key))
                raise self.fail(where, f'unknown key (allowed: {", ".join(allowed)})', key)
        return value

    def require(self, mapping: Mapping[Any, Any], key: str, path: str) -> Any:
        if key not in mapping:
            raise self.fail(join(path, key), 'missing required key', show=False)
        return mapping[key]

    def number(self, value: object, path: str, limit: float = math.inf) -> float:
        if not is_real_number(value):
            raise self.fail(path, 'expected a number', value)
        try:
            number = float(cast(Real, value))
        except OverflowError:
            raise self.fail(path, 'number too large', value) from None
        if not math.isfinite(number):
            raise self.fail(path, 'number must be finite', value)
        if abs(number) > limit:
            raise self.fail(path, f'|value| must be <= {limit:g}', value)
        return number

    def integer(self, value: object, path: str) -> int:
        if is_real_number(value) and isinstance(value, Integral):
            return int(value)
        if is_real_number(value):
            try:
                number = float(cast(Real, value))
            except OverflowError:
                number = math.nan
            if math.isfinite(number) and number == math.floor(number):
                return int(number)
        raise self.fail(path, 'expected an integer', value)

    def gain(self, value: object, path: str, positive: bool = False) -> float:
        number = self.number(value, path)
        if positive and number <= 0.0:
            raise self.fail(path, 'gain must be > 0', value)
        if number < 0.0:
            raise self.fail(path, 'gain must be >= 0', value)
        if number > MAX_GAIN:
            raise self.fail(path, f'gain must be <= {MAX_GAIN:g} 1/s', value)
        return number

    def string(self, value: object, path: str) -> str:
        if not isinstance(value, str):
            raise self.fail(path, 'expected a string', value)
        if len(value) > MAX_STRING:
            raise self.fail(path, f'text longer than {MAX_STRING} characters', value)
        return value

    def list(self, value: object, path: str) -> list[Any]:
        if not isinstance(value, list | tuple):
            raise self.fail(path, 'expected a list', value)
        return list(value)

    def constant(self, value: object, path: str, limit: float) -> float:
        """A number > 0 given as a number or a constant expression (e.g. ``pi``), <= limit."""
        if isinstance(value, str):
            function = self.expression(value, path)
            if function.constant is None:
                raise self.fail(path, 'expected a number or a constant expression', value)
            number = function.constant
        else:
            number = self.number(value, path)
        if not number > 0.0:
            raise self.fail(path, 'must be > 0', value)
        if number > limit:
            raise self.fail(path, f'must be <= {limit:g}', value)
        return number

    def expression(self, value: object, path: str) -> TimeFunction:
        if not (is_real_number(value) or isinstance(value, str)):
            raise self.fail(path, 'expected a number or an expression string', value)
        try:
            return TimeFunction.parse(cast(str | float, value), path)
        except ExpressionError as exc:
            raise ExpressionError(f'{self.source}: {exc}') from exc

    def pair(self, value: object, path: str, known: set[int] | frozenset[int]) -> tuple[int, int]:
        """Two different known robot ids ``[i, j]``."""
        items = self.list(value, path)
        if len(items) != 2:
            raise self.fail(path, 'expected two robot ids [i, j]', value)
        i, j = (self.integer(v, f'{path}[{m}]') for m, v in enumerate(items))
        for m, rid in enumerate((i, j)):
            if rid not in known:
                raise self.fail(f'{path}[{m}]', 'unknown robot id', rid)
        if i == j:
            raise self.fail(path, 'self-loop (a robot cannot couple to itself)', value)
        return i, j

    def edge(self, value: object, path: str, known: set[int] | frozenset[int]) -> Edge:
        """An edge entry ``{between: [i, j], c_x: .., c_y: ..}`` between known robots."""
        entry = self.mapping(value, path, ('between', 'c_x', 'c_y'))
        i, j = self.pair(self.require(entry, 'between', path), f'{path}.between', known)
        return Edge(
            i,
            j,
            self.gain(self.require(entry, 'c_x', path), f'{path}.c_x'),
            self.gain(self.require(entry, 'c_y', path), f'{path}.c_y'),
        )
