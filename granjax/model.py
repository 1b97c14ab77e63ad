"""What a model is, and the one public :func:`evolve`.

A model owns its dynamics: :class:`granjax.StickyGas` (exact ballistic
aggregation) and :class:`granjax.GranularGas` (exact event-driven dynamics) both
implement :class:`Model`, and everything that runs a model (:func:`evolve`,
:func:`granjax.simulate`, the experiments) uses only this protocol.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import jax

from .errors import InputError
from .state import State


@runtime_checkable
class Model(Protocol):
    """What runs a model asks of it.

    name: "sticky" or "granular".
    evolve(state, t) -> (state at t, events per realization during the call
        (collisions, or merges)).
    describe() -> the model's parameters as plain scalars (no side effects).
    provenance() -> facts of this machine that a run records beside them (e.g.
        the engine used).
    remembers: the state carries each particle's last collision time.
    resolved() -> the model as it runs here (every choice left to the machine
        made), so that other processes run the same bits.
    with_threads(threads) -> the model on ``threads`` threads of its own where
        it leaves them to the machine (``own_threads``), as on a worker that
        owns a share of its host's cores.
    work_bytes(particles, realizations) -> bytes of work space of one call on
        that many realizations; device_memory: that work space is in the JAX
        device's memory (a GPU's own), not the host's.
    """

    name: str

    def evolve(self, state: State, t: float) -> tuple[State, jax.Array]: ...

    def describe(self) -> dict: ...

    def provenance(self) -> dict: ...

    @property
    def remembers(self) -> bool: ...

    def resolved(self) -> "Model": ...

    @property
    def own_threads(self) -> bool: ...

    def with_threads(self, threads: int) -> "Model": ...

    def work_bytes(self, particles: int, realizations: int) -> int: ...

    @property
    def device_memory(self) -> bool: ...


def check_model(model) -> Model:
    """``model`` if it implements :class:`Model`, else :class:`InputError`."""
    if not isinstance(model, Model):
        raise InputError(f"model must be StickyGas() or GranularGas(...); got {type(model).__name__}")
    return model


def evolve(model: Model, state: State, t: float) -> tuple[State, jax.Array]:
    """Advance every realization of ``state`` exactly from ``state.time`` to time ``t``.

    Returns the new state and the events per realization during this call,
    shape (R,) int64: collisions for the granular gas, merges for the sticky gas.
    """
    if not isinstance(state, State):
        raise InputError(f"state must be a granjax State; got {type(state).__name__}")
    return check_model(model).evolve(state, t)
