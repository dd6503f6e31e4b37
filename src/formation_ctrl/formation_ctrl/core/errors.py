"""Exception hierarchy of the formation-control core.

Every error raised on purpose by the pure modules is a :class:`FormationError`. Problems with a
scenario file are :class:`ScenarioError` (also a :class:`ValueError`); their message names the
file, the key path (for example ``robots[1].gains.c_theta``) and the offending value.
"""


class FormationError(Exception):
    """Base class of every error raised on purpose by the formation-control core."""


class ScenarioError(FormationError, ValueError):
    """A scenario (YAML file or mapping) is invalid; the message names file, key path and value."""


class ExpressionError(ScenarioError):
    """A time expression is outside the whitelist or does not evaluate to a finite real number."""
