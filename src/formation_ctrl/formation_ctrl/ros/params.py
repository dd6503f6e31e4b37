"""Node parameters from one table: declared with descriptors, read once into a frozen dataclass.

Each node lists its parameters as :class:`Param` rows (name, default, unit and meaning, range,
whether it may change while running). :func:`load_parameters` declares them all with
``ParameterDescriptor`` (type, description, integer/floating-point range, ``read_only``),
rejects overrides of parameters the node does not have, and returns the values as an instance
of the node's frozen dataclass, whose field names are the parameter names. Bad values raise
:class:`~formation_ctrl.core.errors.ParameterError` naming the parameter, the value and the
rule, which the node runner turns into exit code 2.

A parameter with ``read_only=False`` can be set while the node runs (``ros2 param set`` or a
``SetParameters`` call); :func:`on_change` re-validates it with the same rules and hands the
node a new dataclass instance. Every other parameter is read-only: setting it is refused with
a reason instead of being silently ignored.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from formation_ctrl.core.errors import ParameterError, shorten

__all__ = [
    'DIGEST_HELP',
    'SCENARIO_HINT',
    'Param',
    'load_parameters',
    'on_change',
    'required',
    'table_markdown',
]

#: Parameters rclpy or ROS tooling set on every node; never reported as unknown.
_FRAMEWORK = ('use_sim_time', 'qos_overrides.', 'start_type_description_service')

Value = bool | int | float | str | list[str] | list[int] | list[float]
T = TypeVar('T')


class _Check(Protocol):
    def __call__(self, value: Any) -> str | None: ...


#: What a node's empty ``scenario`` row asks for.
SCENARIO_HINT = 'the scenario file (-p scenario:=FILE)'
#: Description of every node's ``scenario_digest`` row.
DIGEST_HELP = (
    'scenario_digest of the scenario text the launcher validated in full; when it matches the '
    "file, the node skips the expensive checks (core.scenario.load_scenario's trusted_digest)"
)


def required(hint: str) -> _Check:
    """A ``check`` rule refusing an empty string: "is empty: give <hint>"."""

    def check(value: Any) -> str | None:
        return None if value else f'is empty: give {hint}'

    return check


@dataclass(frozen=True)
class Param:
    """One row of a node's parameter table.

    ``default`` fixes the type (bool, int, float, str or a list of str). ``low``/``high`` are an
    inclusive range for numbers (a descriptor range; ``math.inf`` for open ends); ``check``
    an extra rule returning an error text or None (e.g. "must be > 0"). ``read_only=False``
    marks a parameter that may change while the node runs.
    """

    name: str
    default: Value
    description: str
    low: float | None = None
    high: float | None = None
    check: _Check | None = None
    read_only: bool = True

    @property
    def kind(self) -> int:
        d = self.default
        if isinstance(d, bool):
            return ParameterType.PARAMETER_BOOL
        if isinstance(d, int):
            return ParameterType.PARAMETER_INTEGER
        if isinstance(d, float):
            return ParameterType.PARAMETER_DOUBLE
        if isinstance(d, str):
            return ParameterType.PARAMETER_STRING
        if isinstance(d, list) and all(isinstance(v, str) for v in d):
            return ParameterType.PARAMETER_STRING_ARRAY
        raise TypeError(f'parameter {self.name}: unsupported default {d!r}')

    def descriptor(self) -> ParameterDescriptor:
        desc = ParameterDescriptor(
            description=self.description, type=self.kind, read_only=self.read_only
        )
        if self.low is not None or self.high is not None:
            low = -math.inf if self.low is None else self.low
            high = math.inf if self.high is None else self.high
            if self.kind == ParameterType.PARAMETER_DOUBLE:
                desc.floating_point_range = [
                    FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
                ]
            elif self.kind == ParameterType.PARAMETER_INTEGER:
                desc.integer_range = [
                    IntegerRange(
                        from_value=int(max(low, -(2**63))),
                        to_value=int(min(high, 2**63 - 1)),
                        step=1,
                    )
                ]
        return desc

    def validate(self, value: Any) -> Any:
        """``value`` if it satisfies the row's range and rule; a ParameterError otherwise."""
        if isinstance(value, float) and not math.isfinite(value):
            if not (
                math.isinf(value)
                and (self.high == math.inf if value > 0 else self.low == -math.inf)
            ):
                raise ParameterError(f'parameter {self.name}: {value!r} is not a finite number')
        if isinstance(value, int | float) and not isinstance(value, bool):
            if self.low is not None and value < self.low:
                raise ParameterError(
                    f'parameter {self.name}: {value!r} is below the minimum {self.low:g}'
                )
            if self.high is not None and value > self.high:
                raise ParameterError(
                    f'parameter {self.name}: {value!r} is above the maximum {self.high:g}'
                )
        if self.check is not None:
            problem = self.check(value)
            if problem:
                raise ParameterError(f'parameter {self.name}: {shorten(value)} {problem}')
        if isinstance(value, list):
            return tuple(value)
        return value


def _values(node: Node, table: Sequence[Param]) -> dict[str, Any]:
    return {p.name: p.validate(node.get_parameter(p.name).value) for p in table}


def load_parameters(node: Node, table: Sequence[Param], cls: type[T]) -> T:
    """Declare ``table`` on ``node`` and return its values as ``cls(**values)``.

    Raises ParameterError for a value of the wrong type, out of range, refused by a rule, or
    for an override (``-p name:=value``) of a parameter the table does not have.
    """
    names = [p.name for p in table]
    fields = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    if set(names) != fields:
        raise TypeError(f'{cls.__name__} fields {sorted(fields)} != parameter table {names}')
    overrides = dict(getattr(node, '_parameter_overrides', {}))
    unknown = sorted(n for n in overrides if n not in names and not n.startswith(_FRAMEWORK))
    if unknown:
        raise ParameterError(
            f'unknown parameter(s) {", ".join(unknown)} for node {node.get_fully_qualified_name()}'
            f' (it has: {", ".join(sorted(names))})'
        )
    for p in table:
        override = overrides.get(p.name)
        if (
            override is not None
            and p.kind == ParameterType.PARAMETER_DOUBLE
            and override.type_ == Parameter.Type.INTEGER
        ):
            # "-p rate:=2" means 2.0: accept an integer for a floating-point parameter.
            node._parameter_overrides[p.name] = Parameter(p.name, value=float(override.value))  # noqa: SLF001
        try:
            node.declare_parameter(p.name, p.default, p.descriptor())
        except ParameterException as err:
            value = overrides[p.name].value if p.name in overrides else p.default
            raise ParameterError(f'parameter {p.name}: {shorten(value)} rejected ({err})') from err
    return cls(**_values(node, table))


def on_change(
    node: Node, table: Sequence[Param], current: Callable[[], T], apply: Callable[[T], None]
) -> None:
    """Accept run-time changes of the table's settable parameters.

    A change is validated by the row's rules; if valid, ``apply`` receives
    ``dataclasses.replace(current(), name=value, ...)`` and the change succeeds, otherwise it is
    refused with the reason (and nothing changes). Read-only rows are refused by rclpy itself.
    """
    rows = {p.name: p for p in table}

    def callback(params: list[Parameter]) -> SetParametersResult:
        changes: dict[str, Any] = {}
        for param in params:
            row = rows.get(param.name)
            if row is None:
                continue
            try:
                changes[param.name] = row.validate(param.value)
            except ParameterError as err:
                return SetParametersResult(successful=False, reason=str(err))
        if changes:
            apply(dataclasses.replace(current(), **changes))  # type: ignore[type-var]
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)


def table_markdown(table: Sequence[Param]) -> str:
    """The table as a Markdown table (for docs/nodes.md, generated, never hand-copied)."""
    lines = ['| parameter | default | range | settable | meaning |', '|---|---|---|---|---|']
    for p in table:
        low = '' if p.low is None else f'{p.low:g}'
        high = '' if p.high is None else f'{p.high:g}'
        span = f'[{low}, {high}]' if (low or high) else ''
        default = repr(p.default) if not isinstance(p.default, str) else f"'{p.default}'"
        settable = 'yes' if not p.read_only else 'no'
        lines.append(f'| `{p.name}` | `{default}` | {span} | {settable} | {p.description} |')
    return '\n'.join(lines) + '\n'
