"""What a granular engine is, and the registry of engines.

An engine is a strategy object that advances a :class:`granjax.GranularGas`
exactly: every engine derives from :class:`Engine` and is registered by name
with :func:`register` (the name ``--engine`` takes and the datasets record).
Everything that runs an engine (the gas, :mod:`granjax.resources`,
:mod:`granjax.distributed`, the command line, :class:`AutoEngine`) asks it
through this interface and never asks which engine it holds.
"""

from __future__ import annotations

import abc
import dataclasses
import warnings
from typing import ClassVar

from ..errors import InputError
from ._shared import EngineResult

ENGINES: dict[str, type["Engine"]] = {}
"""Every registered engine class by its name, in registration order."""


class Engine(abc.ABC):
    """A way to advance a granular gas exactly.

    name: the engine's registered name.
    preference: :class:`AutoEngine` runs the highest-preference engine that is
        available here and supports the gas (0: never chosen by itself).
    device_memory: its work space lives in the JAX device's memory (a GPU's own
        where there is one), not the host's.
    own_threads: it runs realizations on threads of its own, ``threads`` of
        them (None: every core it may use); otherwise XLA sets the threads.
    """

    name: ClassVar[str]
    preference: ClassVar[int] = 0
    device_memory: ClassVar[bool] = False
    own_threads: ClassVar[bool] = False

    @abc.abstractmethod
    def evolve(self, state, t: float, gas) -> EngineResult:
        """Advance every realization of ``gas`` (a :class:`granjax.GranularGas`)
        exactly to absolute time ``t``; realizations stopped by the guard come
        back at the time of their last collision."""

    @abc.abstractmethod
    def describe(self) -> dict:
        """Dataset attributes: ``engine`` (the name) and the engine's options."""

    @abc.abstractmethod
    def work_bytes(self, particles: int, realizations: int) -> int:
        """Bytes of work space for ``realizations`` realizations of ``particles``
        particles advanced in one call (beyond the state itself)."""

    def advance(self, state, t: float, gas) -> EngineResult:
        """Deprecated name of :meth:`evolve`."""
        warnings.warn(f"{type(self).__name__}.advance is {type(self).__name__}.evolve now; advance goes in the next "
                      "release", DeprecationWarning, stacklevel=2)
        return self.evolve(state, t, gas)

    def unavailable_reason(self) -> str | None:
        """Why this engine cannot run on this machine, or None when it can."""
        return None

    def unsupported(self, gas) -> str | None:
        """Why this engine cannot run ``gas``, or None when it can."""
        return None

    def resolve(self, gas) -> Engine:
        """The engine that runs for ``gas`` here: itself, for every concrete engine."""
        return self

    def pays(self, gas) -> bool:
        """Whether :class:`AutoEngine` may pick it for ``gas`` (which it supports)."""
        return True

    def with_threads(self, threads: int) -> Engine:
        """This engine on ``threads`` threads where it leaves them to the machine,
        as on a worker that owns a share of its host's cores (the thread count
        never changes a result); itself where it has no threads of its own."""
        return self

    def threads_used(self) -> int | None:
        """Threads it runs on here (None: it leaves them to XLA)."""
        return None

    def checked(self, gas) -> Engine:
        """This engine, after checking that it runs here and runs ``gas``."""
        reason = self.unavailable_reason()
        if reason is not None:
            raise InputError(f"the {self.name} engine is not available: {reason}")
        reason = self.unsupported(gas)
        if reason is not None:
            raise InputError(f"the {self.name} engine cannot run this gas: {reason}; "
                             f"{_alternatives(gas, self.name)}")
        return self


def register(cls: type[Engine]) -> type[Engine]:
    """Class decorator: add the engine class ``cls`` to :data:`ENGINES` under ``cls.name``."""
    if not (isinstance(cls, type) and issubclass(cls, Engine)):
        raise TypeError(f"only Engine subclasses can be registered; got {cls!r}")
    if cls.name in ENGINES and ENGINES[cls.name] is not cls:
        raise ValueError(f"an engine named {cls.name!r} is registered already ({ENGINES[cls.name].__name__})")
    ENGINES[cls.name] = cls
    return cls


def engine_names() -> list[str]:
    """The registered names, by increasing preference (``auto`` first)."""
    return sorted(ENGINES, key=lambda name: ENGINES[name].preference)


def engine_named(name: str, threads: int | None = None) -> Engine:
    """The registered engine ``name`` with its default options, on ``threads``
    threads (None: its default); :class:`InputError` for an unknown name or
    threads given to an engine without threads of its own."""
    if name not in ENGINES:
        raise InputError(f"the engine must be one of {', '.join(engine_names())}; got {name!r}")
    engine = ENGINES[name]()
    if threads is None:
        return engine
    if not engine.own_threads:
        owners = ", ".join(key for key in engine_names() if ENGINES[key].own_threads)
        raise InputError(f"threads apply to the engines with threads of their own ({owners}); "
                         f"the {name} engine leaves them to XLA")
    return engine.with_threads(threads)


def runnable_engines(gas) -> list[Engine]:
    """The registered engines of preference > 0, with their default options,
    that run here and support ``gas``, highest preference first."""
    kinds = sorted((kind for kind in ENGINES.values() if kind.preference > 0), key=lambda kind: -kind.preference)
    engines = [kind() for kind in kinds]
    return [engine for engine in engines if engine.unavailable_reason() is None and engine.unsupported(gas) is None]


def _alternatives(gas, refused: str) -> str:
    """The engines that run ``gas`` here, as a hint."""
    fits = [engine.name for engine in runnable_engines(gas) if engine.name != refused]
    return f"use {' or '.join(fits)} (engine=...)" if fits else "no engine here runs it"


@register
@dataclasses.dataclass(frozen=True)
class AutoEngine(Engine):
    """The fastest exact engine here for the gas: of the registered engines
    that run on this machine, support the gas and pay for it (:meth:`Engine.pays`),
    the one of highest ``preference``, with its default options (the island engine
    where the native kernel builds and the gas has a step restitution, the native
    engine for the other gases, the JAX engine where the native kernel cannot run,
    e.g. on a GPU)."""

    name = "auto"

    def describe(self) -> dict:
        return dict(engine=self.name)

    def evolve(self, state, t: float, gas) -> EngineResult:
        return self.resolve(gas).evolve(state, t, gas)

    def work_bytes(self, particles: int, realizations: int) -> int:
        raise TypeError("AutoEngine stands for another engine: resolve(gas) it first")

    def resolve(self, gas) -> Engine:
        """The engine this stands for here, for ``gas`` (building the native kernel if needed)."""
        engines = [engine for engine in runnable_engines(gas) if engine.pays(gas)]
        if not engines:
            raise InputError("no registered engine runs this gas here")
        return engines[0]


__all__ = ["ENGINES", "AutoEngine", "Engine", "engine_named", "engine_names", "register", "runnable_engines"]
