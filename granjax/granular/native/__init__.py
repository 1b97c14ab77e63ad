"""The native granular engine: an XLA FFI kernel in C++, CPU only.

Same physics, contact handling, (time, pair index) event order, collapse guard
and stop-exactly-at-t semantics as the JAX engine, with the same floating-point
operations in the same order (``granular_core.h``); the two differ in the last
bit only where XLA fuses a multiply-add or evaluates ``exp``/``pow``
differently from the C library, which chaos later amplifies. Each realization
runs the sequential algorithm with a binary heap; realizations are split over
``threads`` std::threads, and the result does not depend on the thread count.
:class:`GhostEngine` runs the island engine of ``island_core.h`` (sigma = inf)
in the same kernel.

The kernel is a ``jax.ffi.ffi_call`` (it works under ``jax.jit``: see
:func:`ffi_evolve`) registered for the CPU platform only: inputs are placed on
one CPU device (the kernel's own threads use every core, so no sharding over
host devices is needed). It is compiled on first use (:mod:`._build`);
:func:`available` is False, with :func:`unavailable_reason` saying why, where
that cannot be done.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from ... import validate
from ...errors import InputError
from ...resources import available_cores
from ...restitution import CollisionLaw
from ...state import State
from ...x64 import require_x64
from .._shared import CollapseGuard, EngineResult, checked_end_time, last_collision_since
from ..engine import Engine, register
from . import _build

NATIVE_BYTES_PER_PARTICLE = 32 + 2 * 8 + 16
"""Native work space per particle and thread (``gj_work_bytes`` of
``granular_core.h``: a particle row of f, v, t, its origin, offset and heap
position, one heap node)."""
GHOST_BYTES_PER_PARTICLE = 160 + 96 + 4 * 56 + 16 * 8 + 56
"""Island engine work space per particle and thread (``island_core.h``, at
most: an island record, member arrays (x0, v, rank) of capacity 4, a tournament
of 4 nodes and a rank counter of 16 entries for a lone ghost (island_tree.h),
the island heap and its index, and the final sort's three arrays). It
exceeds the ordered loop's, which the switch runs first and frees."""
THREAD_BYTES = 128
"""Fixed work space per thread."""


class KernelMode(enum.IntEnum):
    """Which loop the kernel runs (``gj_mode`` of ``granular_ffi.cc``)."""

    ORDERED = 0
    """The ordered loop of ``granular_core.h``: every collision in (time, pair) order."""
    ISLANDS = 1
    """The island loop of ``island_core.h`` from the start of the call."""
    ORDERED_THEN_ISLANDS = 2
    """The ordered loop over intervals 1, 2, 4, ... until the state's islands reach
    the switch size (``IG_SWITCH_SIZE`` of ``island_core.h``), then the island loop."""


def available() -> bool:
    """True when the kernel is built (building it now if needed) and JAX runs on CPU."""
    return unavailable_reason() is None


def unavailable_reason() -> str | None:
    """Why the native engine cannot run here, or None when it can."""
    if jax.default_backend() != "cpu":
        return f"the native engine is CPU-only; the default JAX backend is {jax.default_backend()!r}"
    loaded = _build.load()
    return None if isinstance(loaded, str) else str(loaded)


@register
@dataclasses.dataclass(frozen=True)
class NativeEngine(Engine):
    """The C++ engine. threads: realizations run on this many threads at once
    (None: every core this process may use)."""

    threads: int | None = None

    name = "native"
    preference = 20
    own_threads = True
    bytes_per_particle: ClassVar[int] = NATIVE_BYTES_PER_PARTICLE

    def __post_init__(self):
        validate.optional_integer("threads", self.threads, 1)

    def describe(self) -> dict:
        """``threads`` 0 stands for "every core"; ``kernel``: the digest of the kernel's
        sources (:func:`granjax.granular.native._build.source_digest`), so that results of
        another kernel are not taken for this one's (resumed runs, experiment pieces)."""
        return dict(engine=self.name, threads=0 if self.threads is None else int(self.threads),
                    kernel=_build.source_digest())

    def unavailable_reason(self) -> str | None:
        return unavailable_reason()

    def with_threads(self, threads: int) -> NativeEngine:
        return dataclasses.replace(self, threads=threads) if self.threads is None else self

    def threads_used(self) -> int:
        return available_cores() if self.threads is None else int(self.threads)

    def work_bytes(self, particles: int, realizations: int) -> int:
        """One work space per thread that runs at once, ``bytes_per_particle``
        per particle and ``THREAD_BYTES``."""
        return min(self.threads_used(), realizations) * (self.bytes_per_particle * particles + THREAD_BYTES)

    @property
    def mode(self) -> KernelMode:
        """The loop the kernel runs for this engine."""
        return KernelMode.ORDERED

    def evolve(self, state: State, t: float, gas) -> EngineResult:
        require_x64()
        self.checked(gas)
        t = checked_end_time(state, t)
        law = gas.law
        device = jax.devices("cpu")[0]
        put = lambda a: jax.device_put(jnp.asarray(a, jnp.float64), device)
        last = last_collision_since(state) if law.remembers else jnp.zeros(1)
        x, v, time, last, collisions, contacts, status, correction, islands_from = ffi_evolve(
            put(state.position), put(state.velocity), put(state.time), put(jnp.full(state.time.shape, t)),
            put(law_buffer(law)), put(guard_buffer(gas.active_guard)), put(last), length=float(state.length),
            step=bool(law.restitution.step), threads=self.threads_used(), mode=self.mode)
        last = state.time[:, None] + last if law.remembers else None
        return EngineResult(State(x, v, time, state.length, last), collisions, contacts, status, time, self.name,
                            correction, islands_from)


@register
@dataclasses.dataclass(frozen=True)
class GhostEngine(NativeEngine):
    """The island ("ghost") engine, in the same C++ kernel, for every gas whose
    restitution is exactly 1 below a relative speed T (:attr:`CollisionLaw.elastic_below`:
    the step restitution's delta, an elastic velocity, an elastic tolerance). A
    contiguous run of particles whose velocities span less than T (an island)
    collides only elastically inside, for ever (equal masses swap velocities: free
    ghosts passing through each other), so only collisions across island
    boundaries (with the ordered loop's r(v_rel)) and changes of an island's end
    ghost are processed; collisions inside islands are counted exactly as ghost
    crossings. The sorted (x, v) multiset, hence every observable, and the
    collision counts are those of the ordered loop, to rounding; contact
    predictions are not counted, and no guard is needed (r = 1 below T: no
    collapse). switch: run the ordered loop until the state's islands reach a
    particle-weighted mean size of 24 (where islands win at sigma = inf:
    docs/performance.md), then islands; False: islands from the start of every
    call. threads as :class:`NativeEngine`."""

    switch: bool = True

    name = "ghost"
    preference = 30
    bytes_per_particle: ClassVar[int] = GHOST_BYTES_PER_PARTICLE

    def __post_init__(self):
        super().__post_init__()
        validate.flag("switch", self.switch)

    def describe(self) -> dict:
        return dict(super().describe(), ghost_switch=int(self.switch))

    @property
    def mode(self) -> KernelMode:
        return KernelMode.ORDERED_THEN_ISLANDS if self.switch else KernelMode.ISLANDS

    def unsupported(self, gas) -> str | None:
        """It needs a law that is exactly elastic below some relative speed and no
        collision memory (the TC model)."""
        if gas is None:
            return "it runs only the gases it supports, and none is given"
        law = gas.law
        if law.remembers:
            return "it has no collision memory: tc_time must be None"
        if not law.elastic_below > 0:
            return ("its restitution is exactly 1 below no relative speed (sigma = inf with delta > 0, "
                    "elastic_velocity or elastic_tolerance makes one)")
        return None

    def pays(self, gas) -> bool:
        """Where :class:`AutoEngine` picks it: the step restitution. At sigma = 1/5
        under an elastic velocity islands pay only from a mean size of ~120, not 24
        (docs/performance.md), so other laws run it when asked for (engine="ghost")."""
        return bool(gas.law.restitution.step)


LAW_FIELDS = ("r0", "delta", "sigma", "elastic_tolerance", "elastic_velocity", "tc_time")
"""The kernel's float64 law buffer, in the order of ``enum gj_law_field`` of
``granular_ffi.cc``, which reads each field by that name (a test checks the two agree)."""


def law_buffer(law: CollisionLaw) -> jax.Array:
    """The law as the kernel's buffer (:data:`LAW_FIELDS`); an absent departure
    is its neutral value 0, which no collision meets (1 - r < 0, |v_rel| < 0,
    a collision less than 0 ago)."""
    restitution = law.restitution
    neutral = lambda leaf: jnp.float64(0.0) if leaf is None else jnp.asarray(leaf, jnp.float64)
    return jnp.stack([restitution.r0, restitution.delta, restitution.sigma, neutral(law.elastic_tolerance),
                      neutral(law.elastic_velocity), neutral(law.tc_time)])


GUARD_FIELDS = ("window", "patience", "max_contact_share", "max_collision_rate", "contact_rate_floor",
                "stall_patience")
"""The kernel's float64 guard buffer, in the order of ``enum gj_guard_field`` of
``granular_ffi.cc``, which reads each field by that name (a test checks the two agree)."""


def guard_buffer(guard: CollapseGuard) -> jax.Array:
    """The guard as the kernel's float64 buffer (:data:`GUARD_FIELDS`)."""
    values = guard.values()
    return jnp.stack([jnp.float64(values.window), jnp.float64(values.patience), values.max_contact_share,
                      values.max_collision_rate, values.contact_rate_floor, jnp.float64(values.stall_patience)])


@functools.partial(jax.jit, static_argnames=("length", "step", "threads", "mode"))
def ffi_evolve(x, v, time, t_end, model, guard, last, *, length, step, threads, mode=0):
    """The FFI call itself, jit-compatible, no checks: (R, N) float64 positions
    (unwrapped, as :class:`State`) and velocities, (R,) start and end times,
    model (:func:`law_buffer`), guard (:func:`guard_buffer`), last: (R, N) last
    collision times relative to the start (the TC model) or (1,) (no memory),
    static ring length, step (sigma = inf), thread count and
    :class:`KernelMode`. Returns x, v, time reached, last,
    collisions, contact predictions, status, the order correction and the time
    the island loop took over (:class:`granjax.EngineResult`)."""
    reason = unavailable_reason()
    if reason is not None:
        raise InputError(f"the native engine is not available: {reason}")
    rows = x.shape[0]
    shapes = (jax.ShapeDtypeStruct(x.shape, jnp.float64), jax.ShapeDtypeStruct(v.shape, jnp.float64),
              jax.ShapeDtypeStruct((rows,), jnp.float64), jax.ShapeDtypeStruct(last.shape, jnp.float64),
              jax.ShapeDtypeStruct((rows,), jnp.int64),
              jax.ShapeDtypeStruct((rows,), jnp.int64), jax.ShapeDtypeStruct((rows,), jnp.int32),
              jax.ShapeDtypeStruct((rows,), jnp.float64), jax.ShapeDtypeStruct((rows,), jnp.float64))
    call = jax.ffi.ffi_call(_build.TARGET, shapes, vmap_method="sequential",
                            input_output_aliases={0: 0, 1: 1, 6: 3})
    return call(x, v, time, t_end, model, guard, last, length=np.float64(length), step=np.int64(step),
                threads=np.int64(threads), mode=np.int64(int(mode)))
