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

Limits (each a clear ExpressionError, never a hang): at most :data:`MAX_EXPRESSION_CHARS`
characters, :data:`MAX_EXPRESSION_NODES` syntax-tree nodes and :data:`MAX_EXPRESSION_DEPTH`
levels of nesting; the function and its two derivatives together at most
:data:`MAX_DERIVATIVE_SIZE` distinct sympy sub-expressions; integer literals of at most
:data:`MAX_INTEGER_DIGITS` digits. Sympy rewrites some smooth-looking texts into non-smooth
functions (``sqrt((t - 10)**2)`` is ``Abs(t - 10)``); any function outside the whitelist in the
rewritten expression (Abs, sign, Heaviside, DiracDelta, Piecewise, Min, Max, floor, ...) is
refused *before* differentiation, naming it (the law needs two continuous derivatives).

Parsing and compilation are cached by text: equal texts (for example the same offset for many
robots) share one sympy expression; the compiled :mod:`math`/numpy functions are built on first
use, so loading a scenario that is trusted (see :func:`formation_ctrl.core.scenario.load_scenario`)
compiles only what is evaluated. Plain numbers (and numeric texts such as ``'-0.3'``) are
constant functions without any sympy work.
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

from formation_ctrl.core.errors import ExpressionError, shorten

__all__ = [
    'FUNCTIONS',
    'MAX_DERIVATIVE_SIZE',
    'MAX_EXPRESSION_CHARS',
    'MAX_EXPRESSION_DEPTH',
    'MAX_EXPRESSION_NODES',
    'MAX_INTEGER_DIGITS',
    'TimeFunction',
    'is_real_number',
]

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
#: Longest accepted expression text [characters].
MAX_EXPRESSION_CHARS = 1000
#: Most syntax-tree nodes of one expression.
MAX_EXPRESSION_NODES = 400
#: Deepest nesting of one expression (calls, operators, parentheses) [levels].
MAX_EXPRESSION_DEPTH = 20
#: Most distinct sympy sub-expressions of f, f' and f'' together.
MAX_DERIVATIVE_SIZE = 5000
#: Longest integer literal [digits] (larger ones overflow every float evaluation anyway).
MAX_INTEGER_DIGITS = 300
#: Parsed texts kept in the cache.
CACHE_SIZE = 4096

_T = sympy.Symbol('t', real=True)
# Classes sympy may produce from whitelisted calls (sqrt is a Pow, exp(x) may print as E**x).
_SMOOTH_CLASSES: tuple[type, ...] = (
    sympy.sin,
    sympy.cos,
    sympy.tan,
    sympy.cot,
    sympy.sec,
    sympy.csc,
    sympy.exp,
    sympy.log,
    sympy.sinh,
    sympy.cosh,
    sympy.tanh,
    sympy.coth,
    sympy.sech,
    sympy.csch,
    sympy.asin,
    sympy.acos,
    sympy.atan,
    sympy.acot,
    sympy.asinh,
    sympy.acosh,
    sympy.atanh,
)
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
        return f'constant {shorten(node.value, 40)}'
    return f'{type(node).__name__} node'


class _Converter:
    """Converts a whitelisted ``ast`` tree to sympy; raises ExpressionError otherwise."""

    def __init__(self, text: str, where: str) -> None:
        self.text = text
        self.where = where

    def fail(self, why: str) -> ExpressionError:
        return ExpressionError(f'{self.where}: {why} in expression {shorten(self.text)}')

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
            raise self.fail(f'name {shorten(node.id, 40)} is not allowed (only t and pi)')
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
            raise self.fail(f'constant {shorten(value, 40)} is not allowed (only numbers)')
        if isinstance(value, int):
            if value.bit_length() > MAX_INTEGER_DIGITS * 3.33:
                raise self.fail(f'integer literal longer than {MAX_INTEGER_DIGITS} digits')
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
                raise self.fail(f'constant sub-expression evaluates to {shorten(folded, 40)}')
            return sympy.Float(folded, 17)
        return _BINARY[kind](left, right)

    def call(self, node: ast.Call) -> sympy.Expr:
        if not isinstance(node.func, ast.Name):
            raise self.fail(f'call of {_describe(node.func)} is not allowed')
        name = node.func.id
        if name not in FUNCTIONS:
            allowed = ', '.join(FUNCTIONS)
            raise self.fail(f'call of {shorten(name, 40)} is not allowed (allowed: {allowed})')
        if node.keywords or len(node.args) != 1:
            raise self.fail(f'{name} takes exactly one positional argument')
        return FUNCTIONS[name](self.convert(node.args[0]))


def _tree_size(tree: ast.AST) -> tuple[int, int]:
    """``(nodes, depth)`` of an ``ast`` tree, without recursion."""
    nodes = 0
    depth = 0
    stack: list[tuple[ast.AST, int]] = [(tree, 1)]
    while stack:
        node, level = stack.pop()
        nodes += 1
        depth = max(depth, level)
        stack.extend((child, level + 1) for child in ast.iter_child_nodes(node))
    return nodes, depth


def _nodes(exprs: tuple[sympy.Basic, ...], limit: int) -> set[sympy.Basic]:
    """The distinct sub-expressions of ``exprs`` (a walk of the shared DAG, not of the
    expanded tree; stops once more than ``limit`` are found)."""
    seen: set[sympy.Basic] = set()
    stack: list[sympy.Basic] = list(exprs)
    while stack and len(seen) <= limit:
        node = stack.pop()
        if node in seen:
            continue
        seen.add(node)
        stack.extend(node.args)
    return seen


def _check_expr(expr: sympy.Expr, converter: _Converter) -> None:
    """Refuse non-smooth functions, non-finite or complex constants and foreign symbols."""
    nodes = _nodes((expr,), MAX_DERIVATIVE_SIZE)
    for node in nodes:
        if isinstance(node, sympy.Function) and not isinstance(node, _SMOOTH_CLASSES):
            raise converter.fail(
                f'not smooth: sympy rewrites it as {shorten(str(expr), 60)}, which contains '
                f'{type(node).__name__} (not twice differentiable everywhere; the law needs '
                'v^d, omega^d from two continuous derivatives)'
            )
    bad = (sympy.zoo, sympy.oo, -sympy.oo, sympy.nan, sympy.I)
    if any(b in nodes for b in bad):
        raise converter.fail(f'expression is not finite and real (sympy: {shorten(str(expr))})')
    symbols = {node for node in nodes if isinstance(node, sympy.Symbol)}
    if not symbols <= {_T}:
        raise converter.fail(f'unexpected symbols {sorted(map(str, symbols))}')


class _Compiled:
    """The sympy form of one accepted text, its derivatives and (lazily) compiled evaluators."""

    __slots__ = ('expr', 'first', 'second', 'constant', '_scalar', '_all', '_vector')

    def __init__(self, expr: sympy.Expr, first: sympy.Expr, second: sympy.Expr) -> None:
        self.expr = expr
        self.first = first
        self.second = second
        self.constant: float | None = None
        if not expr.free_symbols:
            try:
                self.constant = float(expr)
            except _EVAL_ERRORS:
                self.constant = None
        self._scalar: Callable[[float], Any] | None = None
        self._all: Callable[[float], Any] | None = None
        self._vector: Callable[[NDArray[np.float64]], Any] | None = None

    @classmethod
    def number(cls, value: float) -> _Compiled:
        out = cls(sympy.Float(value, 17), sympy.Integer(0), sympy.Integer(0))
        out.constant = value
        return out

    def scalar(self) -> Callable[[float], Any]:
        if self._scalar is None:
            self._scalar = sympy.lambdify(_T, self.expr, modules='math', cse=True)
        return self._scalar

    def all(self) -> Callable[[float], Any]:
        if self._all is None:
            self._all = sympy.lambdify(
                _T, (self.expr, self.first, self.second), modules='math', cse=True
            )
        return self._all

    def vector(self) -> Callable[[NDArray[np.float64]], Any]:
        if self._vector is None:
            self._vector = sympy.lambdify(
                _T, (self.expr, self.first, self.second), modules='numpy', cse=True
            )
        return self._vector


_CACHE: dict[str, _Compiled] = {}


def _numeric_text(source: str) -> float | None:
    """The value of a text that is a plain decimal number (e.g. ``'-0.3'``), else None."""
    text = source.strip()
    if not text or len(text) > 40 or not all(c in '0123456789+-.eE' for c in text):
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _compile(source: str, where: str) -> _Compiled:
    """Parse, check and differentiate ``source`` (cached by text)."""
    cached = _CACHE.get(source)
    if cached is not None:
        return cached
    converter = _Converter(source, where)
    if len(source) > MAX_EXPRESSION_CHARS:
        raise converter.fail(f'expression longer than {MAX_EXPRESSION_CHARS} characters')
    number = _numeric_text(source)
    if number is not None:
        compiled = _Compiled.number(number)
    else:
        try:
            tree = ast.parse(source.strip(), mode='eval')
        except SyntaxError as exc:
            raise converter.fail(f'syntax error ({exc.msg})') from exc
        except (ValueError, RecursionError, MemoryError) as exc:
            raise converter.fail(f'cannot be parsed ({type(exc).__name__})') from exc
        nodes, depth = _tree_size(tree)
        if nodes > MAX_EXPRESSION_NODES:
            raise converter.fail(f'expression has more than {MAX_EXPRESSION_NODES} nodes')
        if depth > MAX_EXPRESSION_DEPTH:
            raise converter.fail(
                f'expression nested deeper than {MAX_EXPRESSION_DEPTH} levels ({depth})'
            )
        expr = converter.convert(tree.body)
        _check_expr(expr, converter)
        first = sympy.diff(expr, _T)
        second = sympy.diff(first, _T)
        if len(_nodes((expr, first, second), MAX_DERIVATIVE_SIZE)) > MAX_DERIVATIVE_SIZE:
            raise converter.fail(
                f'too complex: the expression and its two derivatives have more than '
                f'{MAX_DERIVATIVE_SIZE} distinct sub-expressions'
            )
        for derivative in (first, second):
            _check_expr(derivative, converter)
        compiled = _Compiled(expr, first, second)
    if len(_CACHE) >= CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[source] = compiled
    return compiled


def _real_array(value: object) -> NDArray[Any]:
    """A float (or complex) array from what a lambdified numpy function returns (huge exact
    integers from sympy give object arrays; they are converted or raise OverflowError)."""
    array = np.asarray(value)
    if array.dtype == object:
        array = np.array([complex(v) for v in array.ravel()]).reshape(array.shape)
        if not np.any(array.imag):
            array = array.real
    return array


class TimeFunction:
    """A smooth real function f(t) of time t [s], with exact derivatives.

    Build with :meth:`parse`. ``f(t)`` returns f(t); :meth:`derivatives` returns
    ``(f(t), f'(t), f''(t))``; :meth:`sample` evaluates all three on an array of times.
    Evaluation errors (domain errors, overflow, complex or non-finite results) raise
    :class:`ExpressionError` naming the key path and the time.
    """

    __slots__ = ('text', 'where', '_compiled')

    def __init__(self, text: str, where: str, compiled: _Compiled) -> None:
        """Use :meth:`parse`; this wraps an already checked expression of ``t``."""
        self.text = text
        self.where = where
        self._compiled = compiled

    @classmethod
    def parse(cls, text: str | float, where: str) -> TimeFunction:
        """Parse ``text`` (an expression string, or a real number) into a TimeFunction.

        ``where`` is the key path used in error messages (e.g. ``'virtual_centre.x'``).
        Raises :class:`ExpressionError` for anything outside the whitelist or the limits.
        """
        if is_real_number(text):
            try:
                value = float(text)
            except OverflowError:
                raise ExpressionError(f'{where}: number too large {shorten(text)}') from None
            if not math.isfinite(value):
                raise ExpressionError(f'{where}: non-finite number {value!r}')
            source = repr(int(text)) if isinstance(text, Integral) else repr(value)
            return cls(source, where, _Compiled.number(value))
        if not isinstance(text, str):
            raise ExpressionError(
                f'{where}: expected a number or an expression string, got {shorten(text)}'
            )
        return cls(text, where, _compile(text, where))

    @property
    def expr(self) -> sympy.Expr:
        """The function as a sympy expression of ``t``."""
        return self._compiled.expr

    @property
    def first(self) -> sympy.Expr:
        """f' as a sympy expression."""
        return self._compiled.first

    @property
    def second(self) -> sympy.Expr:
        """f'' as a sympy expression."""
        return self._compiled.second

    @property
    def constant(self) -> float | None:
        """The value if f does not depend on t, else None."""
        return self._compiled.constant

    def __repr__(self) -> str:
        return f'TimeFunction({shorten(self.text)})'

    def _fail(self, t: float, why: str) -> ExpressionError:
        return ExpressionError(f'{self.where}: {shorten(self.text, 60)} at t={t!r} s: {why}')

    def __call__(self, t: float) -> float:
        """f(t) for a scalar time t [s]."""
        constant = self._compiled.constant
        if constant is not None:
            return constant
        try:
            value = float(self._compiled.scalar()(t))
        except _EVAL_ERRORS as exc:
            raise self._fail(t, f'cannot be evaluated to a real number ({exc})') from exc
        if not math.isfinite(value):
            raise self._fail(t, f'value {value!r} is not finite')
        return value

    def derivatives(self, t: float) -> tuple[float, float, float]:
        """``(f(t), f'(t), f''(t))`` for a scalar time t [s] (units of f, per s, per s^2)."""
        constant = self._compiled.constant
        if constant is not None:
            return constant, 0.0, 0.0
        try:
            raw = self._compiled.all()(t)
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
        out = np.zeros((3, ts.size), dtype=np.float64)
        constant = self._compiled.constant
        if constant is not None:
            out[0] = constant
            return out
        with np.errstate(all='ignore'):
            try:
                raw = self._compiled.vector()(ts)
                rows = [np.broadcast_to(_real_array(r), ts.shape) for r in raw]
            except _EVAL_ERRORS as exc:
                raise self._fail(float(ts[0]) if ts.size else 0.0, f'{exc}') from exc
        for k, row in enumerate(rows):
            bad = ~np.isfinite(row) | (np.imag(row) != 0 if np.iscomplexobj(row) else False)
            if np.any(bad):
                index = int(np.argmax(bad))
                what = ('value', 'first derivative', 'second derivative')[k]
                raise self._fail(
                    float(ts[index]), f'{what} {shorten(row[index], 40)} is not finite real'
                )
            out[k] = np.real(row)
        return out
