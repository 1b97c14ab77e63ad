"""The granular gas on a ring: N unit masses colliding with restitution r(v_rel),
advanced by exact event-driven dynamics.

:class:`GranularGas` is the model (restitution, the optional elastic tolerance,
the engine and the collapse guard). Its engine is a strategy object:
:class:`JaxEngine` (pure JAX, any device), :class:`NativeEngine` (C++ XLA FFI
kernel, CPU) or :class:`AutoEngine` (the fastest exact engine that runs here).
:func:`advance` runs the model's engine and reports each realization's
:class:`Status`; ``GranularGas.evolve`` raises instead.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Union

import jax

from .. import validate
from ..errors import InputError
from ..restitution import VelocityDependent
from ..state import State
from . import native
from ._jax import JaxEngine
from ._shared import (CASCADE_PATIENCE, COLLAPSE_PATIENCE, CollapseGuard, EngineResult, GuardValues, Status,
                      checked_end_time)
from .native import GhostEngine, NativeEngine, ghost_unsupported


@dataclasses.dataclass(frozen=True)
class AutoEngine:
    """The fastest exact engine available: where the native kernel can be built
    and JAX runs on the CPU, :class:`GhostEngine` (which switches from the
    ordered loop to islands where they pay) for the gases it runs and
    :class:`NativeEngine` for the others; else :class:`JaxEngine` (e.g. on a
    GPU); each with its default options."""

    name = "auto"

    def describe(self) -> dict:
        return dict(engine=self.name)

    def with_threads(self, threads: int) -> AutoEngine:
        """This engine: what it stands for is chosen where it runs, with its
        default options (resolve it first to fix the threads)."""
        return self

    def resolve(self, gas=None) -> Union[JaxEngine, NativeEngine]:
        """The engine this stands for here (building the native kernel if
        needed), for ``gas`` (None: any gas, so never the ghost engine)."""
        if not native.available():
            return JaxEngine()
        return GhostEngine() if gas is not None and ghost_unsupported(gas) is None else NativeEngine()


Engine = Union[AutoEngine, JaxEngine, NativeEngine]
ENGINES = {"auto": AutoEngine, "jax": JaxEngine, "native": NativeEngine, "ghost": GhostEngine}


def resolve(engine: Engine, gas=None) -> Union[JaxEngine, NativeEngine]:
    """The concrete engine that runs for ``engine`` and ``gas``."""
    return engine.resolve(gas) if isinstance(engine, AutoEngine) else engine


@dataclasses.dataclass(frozen=True)
class GranularGas:
    """The paper's granular gas with restitution ``restitution``
    (:func:`granjax.velocity_dependent`, :func:`granjax.constant`, ...).

    elastic_tolerance: None (the exact model) or eps in (0, 1]: a collision with
        1 - r < eps is treated as elastic (r = 1), an approximation of the model.
    engine: :class:`AutoEngine` (default), :class:`JaxEngine` or :class:`NativeEngine`.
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

    restitution: VelocityDependent
    elastic_tolerance: float | None = None
    engine: Engine = AutoEngine()
    guard: CollapseGuard = CollapseGuard()
    elastic_velocity: float | None = None
    tc_time: float | None = None

    name = "granular"

    def __post_init__(self):
        if not isinstance(self.restitution, VelocityDependent):
            raise InputError(f"restitution must be a VelocityDependent (granjax.velocity_dependent(...)); "
                             f"got {type(self.restitution).__name__}")
        if self.elastic_tolerance is not None:
            tolerance = validate.number("elastic_tolerance", self.elastic_tolerance)
            if not 0 < tolerance <= 1:
                raise InputError(f"elastic_tolerance must be None or a number in (0, 1]; got {tolerance!r}")
        for name in ("elastic_velocity", "tc_time"):
            value = getattr(self, name)
            if value is not None and not 0 < validate.number(name, value) < math.inf:
                raise InputError(f"{name} must be None or a finite number > 0; got {value!r}")
        if not isinstance(self.engine, (AutoEngine, JaxEngine, NativeEngine)):
            raise InputError(f"engine must be AutoEngine(), JaxEngine(...), NativeEngine(...) or GhostEngine(...); "
                             f"got {self.engine!r}")
        if not isinstance(self.guard, CollapseGuard):
            raise InputError(f"guard must be a CollapseGuard; got {type(self.guard).__name__}")

    def describe(self) -> dict:
        """Plain scalars for dataset attributes (the exact model: elastic_tolerance
        -1, elastic_velocity 0, tc_time 0)."""
        tolerance = -1.0 if self.elastic_tolerance is None else float(self.elastic_tolerance)
        return dict(model=self.name, **self.restitution.describe(), elastic_tolerance=tolerance,
                    elastic_velocity=self.velocity_floor, tc_time=self.memory_time,
                    **self.engine.describe(), **self.active_guard.describe())

    @property
    def can_collapse(self) -> bool:
        """Whether the model can collapse in exact arithmetic: constant r < 1
        (delta = 0), not treated as elastic, without an elastic velocity or TC time.
        Every other gas has r -> 1 as v_rel -> 0 and only finite cascades."""
        r0, delta = float(self.restitution.r0), float(self.restitution.delta)
        elastic = self.elastic_tolerance is not None and 1.0 - r0 < self.elastic_tolerance
        return r0 < 1.0 and delta == 0.0 and not elastic and self.elastic_velocity is None and self.tc_time is None

    @property
    def active_guard(self) -> CollapseGuard:
        """``guard`` with the patiences it leaves to the gas set (:meth:`CollapseGuard.for_gas`)."""
        return self.guard.for_gas(self.can_collapse)

    @property
    def velocity_floor(self) -> float:
        """|v_rel| below which collisions are elastic: ``elastic_velocity``, 0 for the exact model."""
        return 0.0 if self.elastic_velocity is None else float(self.elastic_velocity)

    @property
    def memory_time(self) -> float:
        """t_c of the TC model, 0 for the exact model."""
        return 0.0 if self.tc_time is None else float(self.tc_time)

    def provenance(self) -> dict:
        """Run-time facts: the engine that runs here (``engine_used``) and its options."""
        used = resolve(self.engine, self).describe()
        return dict(engine_used=used.pop("engine"), **used)

    def evolve(self, state: State, t: float) -> tuple[State, jax.Array]:
        """Advance every realization exactly from ``state.time`` to time ``t``.

        Returns the state at t and the collisions per realization during the
        call, (R,) int64. Raises :class:`granjax.InelasticCollapseError` when
        the guard stops a realization (:func:`advance` reports it instead).
        """
        result = advance(self, state, t)
        result.raise_for_status()
        return result.state, result.collisions


def advance(gas: GranularGas, state: State, t: float) -> EngineResult:
    """Advance like ``gas.evolve`` but report collapse in ``status`` instead of
    raising: realizations stopped by the guard come back at the time of their
    last collision (``time_reached``), the others at t."""
    if not isinstance(state, State):
        raise InputError(f"state must be a granjax State; got {type(state).__name__}")
    return resolve(gas.engine, gas).advance(state, t, gas)


__all__ = ["AutoEngine", "CASCADE_PATIENCE", "COLLAPSE_PATIENCE", "CollapseGuard", "ENGINES", "EngineResult",
           "GhostEngine", "GranularGas", "GuardValues", "JaxEngine", "NativeEngine", "Status", "advance",
           "checked_end_time", "resolve"]
