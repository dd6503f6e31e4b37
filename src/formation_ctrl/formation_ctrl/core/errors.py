"""Exception hierarchy of the formation-control core, and how errors quote values.

Every error raised on purpose by the project is a :class:`FormationError`. Problems with a
scenario file are :class:`ScenarioError` (also a :class:`ValueError`); their message names the
file, the key path (for example ``robots[1].gains.c_theta``) and the offending value, shortened
by :func:`shorten` so that a huge value (a YAML alias bomb, a long list) never produces a huge
message. A bad node parameter or command-line option is a :class:`ParameterError`.
"""

from __future__ import annotations

import reprlib

__all__ = ['ExpressionError', 'FormationError', 'ParameterError', 'ScenarioError', 'shorten']

#: Longest quoted value in an error message [characters].
SHORT_VALUE = 80

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 6
_REPR.maxstring = _REPR.maxother = SHORT_VALUE
_REPR.maxlong = 40


def shorten(value: object, limit: int = SHORT_VALUE) -> str:
    """``repr(value)``, bounded: nested containers and long strings are elided with '...'.

    Costs time proportional to what is shown, not to the size of ``value``.
    """
    try:
        text = _REPR.repr(value)
    except (RecursionError, ValueError):  # ValueError: int too large to convert to str
        text = f'<{type(value).__name__}>'
    if len(text) > limit:
        text = text[: limit - 3] + '...'
    return text


class FormationError(Exception):
    """Base class of every error raised on purpose by the formation-control project."""


class ScenarioError(FormationError, ValueError):
    """A scenario (YAML file or mapping) is invalid; the message names file, key path and value."""


class ExpressionError(ScenarioError):
    """A time expression is outside the whitelist or does not evaluate to a finite real number."""


class ParameterError(FormationError, ValueError):
    """A node parameter or a command-line option is invalid; the message names it and the value."""
