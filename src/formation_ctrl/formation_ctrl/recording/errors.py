"""Errors of the recording, replay and plotting tools (bags, run data, figures)."""

from formation_ctrl.core.errors import FormationError


class BagError(FormationError):
    """A bag cannot be written, read, repaired or turned into run data; the message names it."""
