"""The granular gas on a ring: N unit masses colliding with restitution r(v_rel),
advanced by exact event-driven dynamics.

:class:`GranularGas` is the model: its collision law (the restitution and the
optional departures from the exact model, ``gas.law``), its engine and its
collapse guard. The engine is a strategy object, an
:class:`Engine` registered in :data:`ENGINES`: :class:`JaxEngine` (pure JAX,
any device), :class:`NativeEngine` (C++ XLA FFI kernel, CPU),
:class:`GhostEngine` (its island loop, sigma = inf) or :class:`AutoEngine` (the
fastest exact engine that runs here).
:func:`evolve_result` runs the model's engine and reports each realization's
:class:`Status`; ``GranularGas.evolve`` raises instead.
"""

from __future__ import annotations

import dataclasses
import warnings

import jax

from ..errors import InputError
from ..restitution import CollisionLaw, Restitution
from ..state import State
from ._jax import JaxEngine
from ._shared import (CASCADE_PATIENCE, COLLAPSE_PATIENCE, CollapseGuard, EngineResult, GuardValues, Status,
                      checked_end_time)
from .engine import ENGINES, AutoEngine, Engine, engine_named, engine_names, register
from .native import GhostEngine, NativeEngine


def resolve(engine: Engine, gas=None) -> Engine:
    """The concrete engine that runs for ``engine`` and ``gas`` here."""
    return engine.resolve(gas)


@dataclasses.dataclass(frozen=True)
class GranularGas:
    """The paper's granular gas with restitution ``restitution``
    (:func:`granjax.velocity_dependent`, :func:`granjax.constant`, ...).

    elastic_tolerance: None (the exact model) or eps in (0, 1]: a collision with
        1 - r < eps is treated as elastic (r = 1), an approximation of the model.
    engine: an :class:`Engine`: :class:`AutoEngine` (default), :class:`JaxEngine`,
        :class:`NativeEngine` or :class:`GhostEngine`.
    guard: the :class:`CollapseGuard`; patiences it leaves at None are set by
        whether this gas can collapse (:attr:`active_guard`).
    elastic_velocity: None (the exact model) or v_e > 0, in units of the initial
        r.m.s. velocity: a collision with |v_rel| < v_e is elastic (r = 1), the
        "elastic velocity" regularization of inelastic collapse.
    tc_time: None (the exact model) or t_c > 0: a collision of a particle whose
        previous collision was less than t_c ago is elastic, the TC model of Luding
        and McNamara (1998); each particle's last collision time travels in
        ``State.last_collision``.
    """

    restitution: Restitution
    elastic_tolerance: float | None = None
    engine: Engine = AutoEngine()
    guard: CollapseGuard = CollapseGuard()
    elastic_velocity: float | None = None
    tc_time: float | None = None
    law: CollisionLaw = dataclasses.field(init=False, repr=False, compare=False)
    """The :class:`granjax.restitution.CollisionLaw` of this gas, built from the
    fields above: the restitution and its departures from the exact model, as
    every engine consumes them."""

    name = "granular"

    def __post_init__(self):
        law = CollisionLaw.of(self.restitution, self.elastic_tolerance, self.elastic_velocity, self.tc_time)
        object.__setattr__(self, "law", law)
        if not isinstance(self.engine, Engine):
            kinds = ", ".join(f"{kind.__name__}()" for kind in ENGINES.values())
            raise InputError(f"engine must be an Engine ({kinds}); got {self.engine!r}")
        if not isinstance(self.guard, CollapseGuard):
            raise InputError(f"guard must be a CollapseGuard; got {type(self.guard).__name__}")

    def describe(self) -> dict:
        """Plain scalars for dataset attributes (the exact model: elastic_tolerance
        -1, elastic_velocity 0, tc_time 0)."""
        return dict(model=self.name, **self.law.describe(), **self.engine.describe(), **self.active_guard.describe())

    @property
    def can_collapse(self) -> bool:
        """Whether the gas can collapse in exact arithmetic (:attr:`CollisionLaw.can_collapse`)."""
        return self.law.can_collapse

    @property
    def remembers(self) -> bool:
        """Whether the state carries each particle's last collision time (the TC model)."""
        return self.law.remembers

    @property
    def active_guard(self) -> CollapseGuard:
        """``guard`` with the patiences it leaves to the gas set (:meth:`CollapseGuard.for_gas`)."""
        return self.guard.for_gas(self.can_collapse)

    @property
    def running_engine(self) -> Engine:
        """The engine that runs this gas here (``engine``, resolved for the gas)."""
        return self.engine.resolve(self)

    def resolved(self) -> GranularGas:
        """This gas with its engine resolved here (an :class:`AutoEngine` replaced
        by the engine it stands for), so that other processes run the same bits."""
        running = self.running_engine
        return self if running is self.engine else dataclasses.replace(self, engine=running)

    @property
    def own_threads(self) -> bool:
        """Whether its engine runs threads of its own."""
        return self.running_engine.own_threads

    def with_threads(self, threads: int) -> GranularGas:
        """This gas with its engine on ``threads`` threads where the engine leaves
        them to the machine (:meth:`Engine.with_threads`)."""
        return dataclasses.replace(self, engine=self.engine.with_threads(threads))

    def work_bytes(self, particles: int, realizations: int) -> int:
        """The work space of the engine that runs here (:meth:`Engine.work_bytes`)."""
        return self.running_engine.work_bytes(particles, realizations)

    @property
    def device_memory(self) -> bool:
        return self.running_engine.device_memory

    def provenance(self) -> dict:
        """Run-time facts: the engine that runs here (``engine_used``) and its options."""
        used = self.running_engine.describe()
        return dict(engine_used=used.pop("engine"), **used)

    def evolve(self, state: State, t: float) -> tuple[State, jax.Array]:
        """Advance every realization exactly from ``state.time`` to time ``t``.

        Returns the state at t and the collisions per realization during the
        call, (R,) int64. Raises :class:`granjax.InelasticCollapseError` when
        the guard stops a realization (:func:`evolve_result` reports it instead).
        """
        result = evolve_result(self, state, t)
        result.raise_for_status()
        return result.state, result.collisions


def evolve_result(gas: GranularGas, state: State, t: float) -> EngineResult:
    """Advance like ``gas.evolve`` but report collapse in ``status`` instead of
    raising: realizations stopped by the guard come back at the time of their
    last collision (``time_reached``), the others at t."""
    if not isinstance(state, State):
        raise InputError(f"state must be a granjax State; got {type(state).__name__}")
    return gas.running_engine.evolve(state, t, gas)


def advance(gas: GranularGas, state: State, t: float) -> EngineResult:
    """Deprecated name of :func:`evolve_result`."""
    warnings.warn("granjax.granular.advance is granjax.granular.evolve_result now; advance goes in the next release",
                  DeprecationWarning, stacklevel=2)
    return evolve_result(gas, state, t)


__all__ = ["AutoEngine", "CASCADE_PATIENCE", "COLLAPSE_PATIENCE", "CollapseGuard", "ENGINES", "Engine",
           "EngineResult", "GhostEngine", "GranularGas", "GuardValues", "JaxEngine", "NativeEngine", "Status",
           "advance", "checked_end_time", "engine_named", "engine_names", "evolve_result", "register", "resolve"]
