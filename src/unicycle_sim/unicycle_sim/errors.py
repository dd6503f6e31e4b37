"""Domain exceptions of the simulator; service callbacks turn them into success=false replies."""


class SimError(Exception):
    """Base class of every error the simulator raises on purpose."""


class PerturbationError(SimError, ValueError):
    """A perturbation request is invalid (unknown robot, non-finite numbers); nothing changed."""
