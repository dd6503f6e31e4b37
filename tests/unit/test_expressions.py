"""TimeFunction: the whitelist, exact derivatives and evaluation errors."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from formation_ctrl.core.errors import ExpressionError, ScenarioError
from formation_ctrl.core.expressions import TimeFunction

SMOOTH = (
    '3*sin(0.13*t - pi/2) + 3.5',
    '0.5 - 3*cos(0.13*t - pi/2)',
    '-0.5 - 0.2*sin(0.25*t)',
    'sin(0.7*t)*exp(-0.1*t)',
    'sqrt(1 + t**2)',
    'atan(t/3) + log(2 + cos(t))',
    'tanh(0.5*t - 1)*cosh(0.1*t) - sinh(0.05*t)',
    'acos(0.5*sin(t)) + asin(0.3*cos(2*t))',
    'tan(0.2*t)',
    't**3 - 2*t + 1e-3',
    '+t / -4',
    '2**0.5 * t',
    '-0.3/sqrt(3)',
)


@pytest.mark.parametrize('text', SMOOTH)
@pytest.mark.parametrize('t', [0.0, 0.7, 3.3])
def test_derivatives_match_central_finite_differences(text: str, t: float) -> None:
    f = TimeFunction.parse(text, 'x')
    h = 1e-4
    value, first, second = f.derivatives(t)
    assert value == pytest.approx(f(t), abs=1e-15)
    fd1 = (f(t + h) - f(t - h)) / (2 * h)
    fd2 = (f(t + h) - 2 * f(t) + f(t - h)) / (h * h)
    assert first == pytest.approx(fd1, rel=1e-6, abs=1e-8)
    assert second == pytest.approx(fd2, rel=1e-4, abs=1e-5)
    d1 = (f.derivatives(t + h)[1] - f.derivatives(t - h)[1]) / (2 * h)
    assert second == pytest.approx(d1, rel=1e-6, abs=1e-8)


@pytest.mark.parametrize('text', SMOOTH)
def test_vectorised_sampling_equals_scalar_evaluation(text: str) -> None:
    f = TimeFunction.parse(text, 'x')
    times = np.linspace(0.0, 5.0, 11)
    samples = f.sample(times)
    assert samples.shape == (3, times.size)
    expected = np.array([f.derivatives(float(t)) for t in times]).T
    np.testing.assert_allclose(samples, expected, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize(
    ('value', 'expected'),
    [(0, 0.0), (2, 2.0), (-0.3, -0.3), (np.float64(0.25), 0.25), (np.int64(3), 3.0)],
)
def test_numbers_and_numpy_scalars_become_constant_functions(
    value: object, expected: float
) -> None:
    f = TimeFunction.parse(value, 'offset.x')  # type: ignore[arg-type]
    assert f.derivatives(12.5) == (expected, 0.0, 0.0)
    assert f.sample(np.array([0.0, 1.0])).tolist() == [[expected] * 2, [0.0] * 2, [0.0] * 2]


def test_decimal_literals_are_exact() -> None:
    f = TimeFunction.parse('0.13*t', 'theta')
    assert f(1.0) == 0.13
    assert f.derivatives(5.0)[1] == 0.13


@pytest.mark.parametrize(
    ('text', 'match'),
    [
        ('x + t', r"name 'x' is not allowed"),
        ('e**t', r"name 'e' is not allowed"),
        ('math.pi', r'attribute access is not allowed'),
        ('t.real', r'attribute access is not allowed'),
        ('abs(t)', r"call of 'abs' is not allowed"),
        ('__import__("os")', r"call of '__import__' is not allowed"),
        ('(lambda: t)()', r'call of lambda is not allowed'),
        ('lambda: t', r'lambda is not allowed'),
        ('[t for t in (1, 2)]', r'comprehension is not allowed'),
        ('sum(t for t in (1, 2))', r"call of 'sum' is not allowed"),
        ("'abc'", r"constant 'abc' is not allowed"),
        ('t[0]', r'subscript is not allowed'),
        ('t < 1', r'comparison is not allowed'),
        ('t and 1', r'boolean operator is not allowed'),
        ('1 if t else 2', r'conditional expression is not allowed'),
        ('t % 2', r'operator Mod is not allowed'),
        ('t // 2', r'operator FloorDiv is not allowed'),
        ('~t', r'unary operator Invert is not allowed'),
        ('sin(x=t)', r'sin takes exactly one positional argument'),
        ('atan(t, 1)', r'atan takes exactly one positional argument'),
        ('sin', r"function 'sin' used without a call"),
        ('True', r'constant True is not allowed'),
        ('1j', r'constant 1j is not allowed'),
        ('(t, t)', r'Tuple node is not allowed'),
        ('t +', r'syntax error'),
        ('', r'syntax error'),
        ('t = 1', r'syntax error'),
    ],
)
def test_anything_outside_the_whitelist_is_rejected(text: str, match: str) -> None:
    with pytest.raises(ExpressionError, match=match):
        TimeFunction.parse(text, 'virtual_centre.x')


@pytest.mark.parametrize(
    ('text', 'match'),
    [
        ('1/0', r'constant sub-expression cannot be evaluated'),
        ('log(0)', r'not finite and real'),
        ('sqrt(-1)', r'not finite and real'),
        ('tan(pi/2)', r'not finite and real'),
        ('1e400', r'non-finite number'),
        ('10**10**10', r'constant sub-expression cannot be evaluated'),
        ('(-8)**(1/3)', r'constant sub-expression evaluates to'),
        ('1/(t - t)', r'constant sub-expression cannot be evaluated'),
        ('1/(t - t + 0*sin(t))', r'not finite and real|cannot be evaluated'),
        ('(-1)**t', r'not finite and real'),
        (float('nan'), r'non-finite number'),
        (float('inf'), r'non-finite number'),
        (None, r'expected a number or an expression string'),
        (True, r'expected a number or an expression string'),
    ],
)
def test_non_finite_or_complex_constants_are_rejected_when_parsed(
    text: object, match: str
) -> None:
    with pytest.raises(ExpressionError, match=match):
        TimeFunction.parse(text, 'robots[0].offset.y')  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ('text', 't'),
    [('exp(1000*t)', 1.0), ('sqrt(t - 1)', 0.5), ('log(t)', 0.0), ('asin(t)', 2.0)],
)
def test_evaluation_errors_name_the_key_path_and_the_time(text: str, t: float) -> None:
    f = TimeFunction.parse(text, 'robots[2].offset.x')
    with pytest.raises(ExpressionError, match=rf'robots\[2\]\.offset\.x: .* at t={t!r} s'):
        f.derivatives(t)
    with pytest.raises(ExpressionError, match=r'robots\[2\]\.offset\.x'):
        f.sample(np.array([t]))


def test_expression_errors_are_scenario_errors_and_value_errors() -> None:
    with pytest.raises(ScenarioError):
        TimeFunction.parse('x', 'w')
    with pytest.raises(ValueError, match='not allowed'):
        TimeFunction.parse('x', 'w')


def test_too_long_expressions_are_rejected() -> None:
    with pytest.raises(ExpressionError, match='longer than'):
        TimeFunction.parse('+'.join(['t'] * 600), 'w')


def test_parsed_function_is_a_smooth_real_of_time() -> None:
    f = TimeFunction.parse('3*sin(0.13*t - pi/2) + 3.5', 'x')
    assert f(0.0) == pytest.approx(0.5, abs=1e-15)
    assert math.isclose(f.derivatives(0.0)[2], 3 * 0.13**2, rel_tol=1e-14)
    assert 'TimeFunction' in repr(f)


@pytest.mark.parametrize(
    ('text', 'function'),
    [
        ('sqrt((t - 10)**2)', 'Abs'),
        ('sqrt(t**2)', 'Abs'),
        ('sqrt(sin(t)**2)', 'Abs'),
        ('t*sqrt((t - 1)**2) + 1', 'Abs'),
    ],
)
def test_texts_that_sympy_turns_into_non_smooth_functions_are_refused_before_differentiation(
    text: str, function: str
) -> None:
    with pytest.raises(
        ExpressionError, match=rf'robots\[0\]\.offset\.x: not smooth: .*{function}'
    ):
        TimeFunction.parse(text, 'robots[0].offset.x')


@pytest.mark.parametrize(
    ('text', 'match'),
    [
        ('sin(' * 40 + 't' + ')' * 40, r'nested deeper than 20 levels \(43\)'),
        ('-' * 100 + 't', r'nested deeper than 20 levels'),
        ('t**' * 30 + 't', r'nested deeper than 20 levels'),
        ('(' * 300 + 't' + ')' * 300, r'syntax error|cannot be parsed'),
        ('t' + '*t' * 300, r'more than 400 nodes'),
        ('9' * 400 + '*t', r'integer literal longer than 300 digits'),
        ('t' * 1001, r'longer than 1000 characters'),
    ],
)
def test_deep_large_or_complex_expressions_are_refused_quickly_with_a_short_message(
    text: str, match: str
) -> None:
    start = time.perf_counter()
    with pytest.raises(ExpressionError, match=match) as caught:
        TimeFunction.parse(text, 'w')
    assert time.perf_counter() - start < 5.0
    assert len(str(caught.value)) < 400


def test_equal_texts_share_one_compiled_expression_and_constants_need_no_sympy() -> None:
    a = TimeFunction.parse('0.3*sin(0.7*t) + 2', 'a')
    b = TimeFunction.parse('0.3*sin(0.7*t) + 2', 'b')
    assert a._compiled is b._compiled and (a.where, b.where) == ('a', 'b')
    c = TimeFunction.parse('-0.309017', 'c')
    assert c.constant == -0.309017 and c.derivatives(3.0) == (-0.309017, 0.0, 0.0)
    assert TimeFunction.parse('-0.3/sqrt(3)', 'd').constant == pytest.approx(-0.3 / math.sqrt(3))
    assert TimeFunction.parse('0.13*t', 'e').constant is None
