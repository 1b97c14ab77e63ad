"""Checks of user input, shared by every module: each returns the checked value
in its plain Python type or raises :class:`granjax.InputError` with one line that
names the argument, what it must be and what it got."""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError


def number(name: str, value) -> float:
    """``value`` as a float (NaN and inf pass: the callers that forbid them say so)."""
    if isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be a number; got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number; got {value!r}") from None


def positive_number(name: str, value) -> float:
    """A positive finite float."""
    value = number(name, value)
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"{name} must be positive and finite; got {value}")
    return value


def positive_or_inf(name: str, value) -> float:
    """A float > 0; inf allowed (it switches a threshold off)."""
    value = number(name, value)
    if not value > 0:
        raise InputError(f"{name} must be a number > 0 (inf switches it off); got {value!r}")
    return value


def finite_non_negative(name: str, value) -> float:
    """A finite float >= 0."""
    value = number(name, value)
    if not (math.isfinite(value) and value >= 0):
        raise InputError(f"{name} must be a finite number >= 0; got {value!r}")
    return value


def is_integer(value) -> bool:
    """Whether ``value`` is an integer (not a bool, not a float)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def integer(name: str, value, low: int | None = None) -> int:
    """An integer (not a bool, not a float), at least ``low`` when given."""
    if not is_integer(value):
        raise InputError(f"{name} must be an integer; got {value!r}")
    if low is not None and value < low:
        raise InputError(f"{name} must be an integer >= {low}; got {value}")
    return int(value)


def optional_integer(name: str, value, low: int | None = None) -> int | None:
    """None, or :func:`integer`."""
    return None if value is None else integer(name, value, low)


def flag(name: str, value) -> bool:
    """True or False (numpy booleans too), nothing else."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be True or False; got {value!r}")
    return bool(value)


def choice(name: str, value, allowed) -> str:
    """One of ``allowed``."""
    if value not in allowed:
        raise InputError(f"{name} must be one of {', '.join(map(str, allowed))}; got {value!r}")
    return value


def vector(name: str, values) -> np.ndarray:
    """A non-empty finite 1-D float64 array."""
    try:
        values = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a numeric array") from None
    if values.ndim != 1 or values.size == 0 or not np.all(np.isfinite(values)):
        raise InputError(f"{name} must be a non-empty finite 1D array; got shape {values.shape}")
    return values


def output_times(values) -> np.ndarray:
    """Output times: a non-empty, finite, non-negative, strictly increasing 1-D array."""
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"times must be numbers; got {values!r}") from None
    if array.ndim == 0:
        array = array[None]
    if array.ndim != 1 or array.size == 0:
        raise InputError(f"times must be a non-empty 1-D sequence; got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError("times must be finite")
    if np.any(array < 0):
        raise InputError(f"times must be >= 0; got {array.min():g}")
    if np.any(np.diff(array) <= 0):
        i = int(np.nonzero(np.diff(array) <= 0)[0][0])
        raise InputError(f"times must be strictly increasing; got {array[i]:g} then {array[i + 1]:g}")
    return array


def end_time(t, start) -> float:
    """The time ``t`` a state is advanced to: finite and no earlier than any of
    the realizations' times ``start``."""
    t = number("t", t)
    start = np.asarray(start)
    if not math.isfinite(t) or np.any(t < start):
        raise InputError(f"t must be finite and >= state.time (max {start.max():.6g}); got {t}")
    return t
