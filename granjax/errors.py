"""Exceptions raised by granjax. Each carries a one-line message naming the problem."""

import math


class GranjaxError(Exception):
    """Base class of every error granjax raises on purpose."""


class InputError(GranjaxError, ValueError):
    """Bad user input (shapes, ordering, ranges, NaN, parameters). Nothing was changed."""


class InelasticCollapseError(GranjaxError, RuntimeError):
    """A runaway collision rate (inelastic collapse) stopped a granular run."""

    def __init__(self, message: str, realization: int, time: float, collisions: int):
        super().__init__(message)
        self.realization = realization
        self.time = time
        self.collisions = collisions


def positive_number(value, what: str) -> float:
    """``value`` as a float; :class:`InputError` unless it is a positive finite number."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number; got {value!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"{what} must be positive and finite; got {value}")
    return value
