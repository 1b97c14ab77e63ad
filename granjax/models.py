"""The two gases as model objects, and one ``evolve`` for both.

``StickyGas()``: ballistic aggregation (r = 0, particles coalesce), exact at any
time by the isotonic-regression method (:mod:`granjax.sticky`).
``GranularGas(restitution, options)``: exact event-driven dynamics with
r(v_rel) from :mod:`granjax.restitution` (:mod:`granjax.events`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Union

import jax

from .restitution import VelocityDependent
from .state import State


@dataclasses.dataclass(frozen=True)
class StickyGas:
    """Sticky gas: r = 0 and coalescence (the paper's delta = 0, r0 = 0)."""

    name = "sticky"

    def describe(self) -> dict:
        return dict(model="sticky")


@dataclasses.dataclass(frozen=True)
class GranularGas:
    """Granular gas with restitution ``restitution``; ``options`` are the engine's
    (:class:`granjax.events.EventOptions`: engine choice, collapse guard,
    elastic tolerance), ``None`` for the defaults."""

    restitution: VelocityDependent
    options: Any = None

    name = "granular"

    def describe(self) -> dict:
        from .events import EventOptions

        options = self.options if self.options is not None else EventOptions()
        return dict(model="granular", **self.restitution.describe(), **options.describe())


Model = Union[StickyGas, GranularGas]


def evolve(model: Model, state: State, t: float) -> tuple[State, jax.Array]:
    """Advance every realization from ``state.time`` to time ``t`` exactly.

    Returns the new state and the number of collisions per realization during
    this call, shape (R,) (for the sticky gas: the number of merges).
    """
    if isinstance(model, StickyGas):
        from . import sticky

        return sticky.evolve(state, t)
    if isinstance(model, GranularGas):
        from . import events

        return events.evolve(state, t, model.restitution, model.options)
    raise TypeError(f"unknown model {model!r}")
