"""Exceptions raised by granjax. Each carries a one-line message naming the problem."""


class GranjaxError(Exception):
    """Base class of every error granjax raises on purpose."""


class InputError(GranjaxError, ValueError):
    """Bad user input (shapes, ordering, ranges, NaN, parameters). Nothing was changed."""


class ResourceError(GranjaxError, RuntimeError):
    """A resource ran out (memory, disk); the message says how much and what to change."""


class InelasticCollapseError(GranjaxError, RuntimeError):
    """A runaway collision rate (inelastic collapse) stopped a granular run."""

    def __init__(self, message: str, realization: int, time: float, collisions: int):
        super().__init__(message)
        self.realization = realization
        self.time = time
        self.collisions = collisions
