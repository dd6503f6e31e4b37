"""Smooth scalar functions of time given as text, with exact first and second derivatives.

A :class:`TimeFunction` is parsed from a string such as ``'3*sin(0.13*t - pi/2) + 3.5'`` (or from
a plain number). The text is parsed with :mod:`ast` and checked against a whitelist:

* numbers (int or float literals), the names ``t`` (time [s]) and ``pi``;
* the operators ``+ - * / **`` and unary ``+``/``-``;
* calls, with exactly one positional argument, of the smooth elementary functions
  ``sin cos tan exp log sqrt sinh cosh tanh asin acos atan``.

Anything else (other names, attribute access, other calls, keywords, lambdas, comprehensions,
strings, subscripts, comparisons, ...) is an :class:`~formation_ctrl.core.errors.ExpressionError`.
The accepted tree is converted node by node to a sympy expression (no ``eval`` of user text),
differentiated exactly and lambdified to :mod:`math` (scalar evaluation, used per control step)
and to numpy (vectorised sampling, used by the scenario validation).
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable
from numbers import Integral, Real
from typing import Any

import numpy as np
import sympy
from numpy.typing import NDArray

from formation_ctrl.core.errors import ExpressionError

__all__ = ['FUNCTIONS', 'TimeFunction', 'is_real_number']

#: The whitelisted functions, by the name used in expressions.
FUNCTIONS: dict[str, Callable[[sympy.Expr], sympy.Expr]] = {
    'sin': sympy.sin,
    'cos': sympy.cos,
    'tan': sympy.tan,
    'exp': sympy.exp,
    'log': sympy.log,
    'sqrt': sympy.sqrt,
    'sinh': sympy.sinh,
    'cosh': sympy.cosh,
    'tanh': sympy.tanh,
    'asin': sympy.asin,
    'acos': sympy.acos,
    'atan': sympy.atan,
}

_T = sympy.Symbol('t', real=True)
_MAX_TEXT = 1000
_MAX_NODES = 400
_BINARY: dict[type[ast.operator], Callable[[sympy.Expr, sympy.Expr], sympy.Expr]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}
_BINARY_FLOAT: dict[type[ast.operator], Callable[[float, float], Any]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}
_EVAL_ERRORS = (ArithmeticError, ValueError, TypeError)


def is_real_number(value: object) -> bool:
    """True for a finite-or-not real number: int, float or numpy scalar, but not a bool."""
    if isinstance(value, bool | np.bool_):
        return False
    return isinstance(value, Real)


def _describe(node: ast.AST) -> str:
    names = {
        ast.Attribute: 'attribute access',
        ast.Lambda: 'lambda',
        ast.ListComp: 'comprehension',
        ast.SetComp: 'comprehension',
        ast.DictComp: 'comprehension',
        ast.GeneratorExp: 'comprehension',
        ast.Subscript: 'subscript',
        ast.Compare: 'comparison',
        ast.BoolOp: 'boolean operator',
        ast.IfExp: 'conditional expression',
        ast.NamedExpr: 'assignment expression',
        ast.Starred: 'starred argument',
    }
    for kind, text in names.items():
        if isinstance(node, kind):
            return text
    if isinstance(node, ast.Constant):
        return f'constant {node.value!r}'
    return f'{type(node).__name__} node'


class _Converter:
    """Converts a whitelisted ``ast`` tree to sympy; raises ExpressionError otherwise."""

    def __init__(self, text: str, where: str) -> None:
        self.text = text
        self.where = where

    def fail(self, why: str) -> ExpressionError:
        return ExpressionError(f'{self.where}: {why} in expression {self.text!r}')

    def convert(self, node: ast.AST) -> sympy.Expr:
        if isinstance(node, ast.Constant):
            return self.constant(node.value)
        if isinstance(node, ast.Name):
            if node.id == 't':
                return _T
            if node.id == 'pi':
                return sympy.pi
            if node.id in FUNCTIONS:
                raise self.fail(f'function {node.id!r} used without a call')
            raise self.fail(f'name {node.id!r} is not allowed (only t and pi)')
        if isinstance(node, ast.UnaryOp):
            operand = self.convert(node.operand)
            if isinstance(node.op, ast.USub):
                return -operand
            if isinstance(node.op, ast.UAdd):
                return operand
            raise self.fail(f'unary operator {type(node.op).__name__} is not allowed')
        if isinstance(node, ast.BinOp):
            return self.binary(node)
        if isinstance(node, ast.Call):
            return self.call(node)
        raise self.fail(f'{_describe(node)} is not allowed')

    def constant(self, value: object) -> sympy.Expr:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(f'constant {value!r} is not allowed (only numbers)')
        if isinstance(value, int):
            return sympy.Integer(value)
        if not math.isfinite(value):
            raise self.fail(f'non-finite number {value!r}')
        return sympy.Rational(repr(value))

    def binary(self, node: ast.BinOp) -> sympy.Expr:
        kind = type(node.op)
        if kind not in _BINARY:
            raise self.fail(f'operator {kind.__name__} is not allowed')
        left = self.convert(node.left)
        right = self.convert(node.right)
        if left.is_Number and right.is_Number:
            # Fold numbers in floating point so that e.g. 10**10**10 cannot make sympy build a
            # gigantic exact integer; the result is checked for being a finite real number.
            try:
                folded = _BINARY_FLOAT[kind](float(left), float(right))
            except _EVAL_ERRORS as exc:
                raise self.fail(f'constant sub-expression cannot be evaluated ({exc})') from exc
            if not isinstance(folded, float) or not math.isfinite(folded):
                raise self.fail(f'constant sub-expression evaluates to {folded!r}')
            return sympy.Float(folded, 17)
        return _BINARY[kind](left, right)

    def call(self, node: ast.Call) -> sympy.Expr:
        if not isinstance(node.func, ast.Name):
            raise self.fail(f'call of {_describe(node.func)} is not allowed')
        name = node.func.id
        if name not in FUNCTIONS:
            raise self.fail(f'call of {name!r} is not allowed (allowed: {", ".join(FUNCTIONS)})')
        if node.keywords or len(node.args) != 1:
            raise self.fail(f'{name} takes exactly one positional argument')
        return FUNCTIONS[name](self.convert(node.args[0]))


def _check_expr(expr: sympy.Expr, converter: _Converter) -> None:
    bad = (sympy.zoo, sympy.oo, -sympy.oo, sympy.nan, sympy.I)
    if any(expr.has(b) for b in bad):
        raise converter.fail(f'expression is not finite and real (sympy: {expr})')
    if not expr.free_symbols <= {_T}:
        raise converter.fail(f'unexpected symbols {sorted(map(str, expr.free_symbols))}')


class TimeFunction:
    """A smooth real function f(t) of time t [s], with exact derivatives.

    Build with :meth:`parse`. ``f(t)`` returns f(t); :meth:`derivatives` returns
    ``(f(t), f'(t), f''(t))``; :meth:`sample` evaluates all three on an array of times.
    Evaluation errors (domain errors, overflow, complex or non-finite results) raise
    :class:`ExpressionError` naming the key path and the time.
    """

    __slots__ = ('text', 'where', 'expr', 'first', 'second', '_scalar', '_all', '_vector')

    def __init__(self, text: str, where: str, expr: sympy.Expr) -> None:
        """Use :meth:`parse`; this stores an already checked sympy expression of ``t``."""
        self.text = text
        self.where = where
        self.expr = expr
        self.first = sympy.diff(expr, _T)
        self.second = sympy.diff(self.first, _T)
        self._scalar: Callable[[float], Any] = sympy.lambdify(_T, expr, modules='math')
        self._all: Callable[[float], Any] = sympy.lambdify(
            _T, (expr, self.first, self.second), modules='math', cse=True
        )
        self._vector: Callable[[NDArray[np.float64]], Any] = sympy.lambdify(
            _T, (expr, self.first, self.second), modules='numpy'
        )

    @classmethod
    def parse(cls, text: str | float, where: str) -> TimeFunction:
        """Parse ``text`` (an expression string, or a real number) into a TimeFunction.

        ``where`` is the key path used in error messages (e.g. ``'virtual_centre.x'``).
        Raises :class:`ExpressionError` for anything outside the whitelist.
        """
        if is_real_number(text):
            value = float(text)
            if not math.isfinite(value):
                raise ExpressionError(f'{where}: non-finite number {value!r}')
            source = repr(int(text)) if isinstance(text, Integral) else repr(value)
        elif isinstance(text, str):
            source = text
        else:
            raise ExpressionError(
                f'{where}: expected a number or an expression string, got {text!r}'
            )
        converter = _Converter(source, where)
        if len(source) > _MAX_TEXT:
            raise converter.fail(f'expression longer than {_MAX_TEXT} characters')
        try:
            tree = ast.parse(source.strip(), mode='eval')
        except SyntaxError as exc:
            raise converter.fail(f'syntax error ({exc.msg})') from exc
        if sum(1 for _ in ast.walk(tree)) > _MAX_NODES:
            raise converter.fail(f'expression has more than {_MAX_NODES} nodes')
        expr = converter.convert(tree.body)
        _check_expr(expr, converter)
        return cls(source, where, sympy.sympify(expr))

    def __repr__(self) -> str:
        return f'TimeFunction({self.text!r})'

    def _fail(self, t: float, why: str) -> ExpressionError:
        return ExpressionError(f'{self.where}: {self.text!r} at t={t!r} s: {why}')

    def __call__(self, t: float) -> float:
        """f(t) for a scalar time t [s]."""
        try:
            value = float(self._scalar(t))
        except _EVAL_ERRORS as exc:
            raise self._fail(t, f'cannot be evaluated to a real number ({exc})') from exc
        if not math.isfinite(value):
            raise self._fail(t, f'value {value!r} is not finite')
        return value

    def derivatives(self, t: float) -> tuple[float, float, float]:
        """``(f(t), f'(t), f''(t))`` for a scalar time t [s] (units of f, per s, per s^2)."""
        try:
            raw = self._all(t)
            value, first, second = float(raw[0]), float(raw[1]), float(raw[2])
        except _EVAL_ERRORS as exc:
            raise self._fail(t, f'cannot be evaluated to a real number ({exc})') from exc
        if not (math.isfinite(value) and math.isfinite(first) and math.isfinite(second)):
            raise self._fail(t, f'values {(value, first, second)!r} are not all finite')
        return value, first, second

    def sample(self, times: NDArray[np.float64]) -> NDArray[np.float64]:
        """Values and derivatives at an array of times: shape ``(3, K)`` for ``times (K,)``.

        Row 0 is f, row 1 is f', row 2 is f''. Non-finite or complex values raise
        :class:`ExpressionError` naming the first offending time.
        """
        ts = np.asarray(times, dtype=np.float64)
        with np.errstate(all='ignore'):
            try:
                raw = self._vector(ts)
            except _EVAL_ERRORS as exc:
                raise self._fail(float(ts[0]) if ts.size else 0.0, f'{exc}') from exc
            rows = [np.broadcast_to(np.asarray(r), ts.shape) for r in raw]
        out = np.empty((3, ts.size), dtype=np.float64)
        for k, row in enumerate(rows):
            bad = ~np.isfinite(row) | (np.imag(row) != 0 if np.iscomplexobj(row) else False)
            if np.any(bad):
                index = int(np.argmax(bad))
                what = ('value', 'first derivative', 'second derivative')[k]
                raise self._fail(float(ts[index]), f'{what} {row[index]!r} is not finite real')
            out[k] = np.real(row)
        return out
