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
import functools
import os

import jax
import jax.numpy as jnp
import numpy as np

from ... import validate
from ...errors import InputError
from ...state import State
from ...x64 import require_x64
from .._shared import CollapseGuard, EngineResult, checked_end_time, last_collision_since
from . import _build


def available() -> bool:
    """True when the kernel is built (building it now if needed) and JAX runs on CPU."""
    return unavailable_reason() is None


def unavailable_reason() -> str | None:
    """Why the native engine cannot run here, or None when it can."""
    if jax.default_backend() != "cpu":
        return f"the native engine is CPU-only; the default JAX backend is {jax.default_backend()!r}"
    loaded = _build.load()
    return None if isinstance(loaded, str) else str(loaded)


def default_threads() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


@dataclasses.dataclass(frozen=True)
class NativeEngine:
    """The C++ engine. threads: realizations run on this many threads at once
    (None: every core this process may use)."""

    threads: int | None = None

    name = "native"

    def __post_init__(self):
        validate.optional_integer("threads", self.threads, 1)

    def describe(self) -> dict:
        """``threads`` 0 stands for "every core"."""
        return dict(engine=self.name, threads=0 if self.threads is None else int(self.threads))

    def with_threads(self, threads: int) -> NativeEngine:
        """This engine, with every option kept, on ``threads`` threads where it
        leaves them to the machine (None), as on a worker that owns a share of
        its host's cores; the thread count never changes a result."""
        return dataclasses.replace(self, threads=threads) if self.threads is None else self

    def advance(self, state: State, t: float, gas) -> EngineResult:
        """Advance every realization of ``gas`` (a :class:`granjax.GranularGas`)
        exactly to absolute time ``t``; realizations stopped by the guard come
        back at the time of their last collision."""
        return self._advance(state, t, gas, mode=0)

    def _advance(self, state: State, t: float, gas, mode: int) -> EngineResult:
        require_x64()
        reason = unavailable_reason()
        if reason is not None:
            raise InputError(f"the native engine is not available: {reason}")
        t = checked_end_time(state, t)
        threads = default_threads() if self.threads is None else self.threads
        restitution = gas.restitution
        tolerance = 0.0 if gas.elastic_tolerance is None else float(gas.elastic_tolerance)
        device = jax.devices("cpu")[0]
        put = lambda a: jax.device_put(jnp.asarray(a, jnp.float64), device)
        model = jnp.stack([restitution.r0, restitution.delta, restitution.sigma, jnp.float64(tolerance),
                           jnp.float64(gas.velocity_floor), jnp.float64(gas.memory_time)])
        memory = gas.tc_time is not None
        last = last_collision_since(state) if memory else jnp.zeros(1)
        x, v, time, last, collisions, contacts, status, correction = ffi_evolve(
            put(state.position), put(state.velocity), put(state.time), put(jnp.full(state.time.shape, t)),
            put(model), put(guard_buffer(gas.active_guard)), put(last), length=float(state.length),
            step=bool(restitution.step), threads=int(threads), mode=mode)
        last = state.time[:, None] + last if memory else None
        return EngineResult(State(x, v, time, state.length, last), collisions, contacts, status, time, self.name,
                            correction)


@dataclasses.dataclass(frozen=True)
class GhostEngine(NativeEngine):
    """The island ("ghost") engine for the step restitution (sigma = inf), in
    the same C++ kernel. A contiguous run of particles whose velocities span
    less than delta (an island) collides only elastically inside, for ever
    (equal masses swap velocities: free ghosts passing through each other), so
    only collisions across island boundaries and changes of an island's end
    ghost are processed; collisions inside islands are counted exactly as ghost
    crossings. The sorted (x, v) multiset, hence every observable, and the
    collision counts are those of the ordered loop, to rounding; contact
    predictions are not counted, and no guard is needed (r = 1 below delta:
    no collapse). switch: run the ordered loop until the state's islands pay
    (particle-weighted mean size 24, measured), then islands; False: islands
    from the start of every call. threads as :class:`NativeEngine`."""

    switch: bool = True

    name = "ghost"

    def __post_init__(self):
        super().__post_init__()
        validate.flag("switch", self.switch)

    def describe(self) -> dict:
        return dict(super().describe(), ghost_switch=int(self.switch))

    def advance(self, state: State, t: float, gas) -> EngineResult:
        """As :meth:`NativeEngine.advance`, for a gas :func:`ghost_unsupported` accepts."""
        reason = ghost_unsupported(gas)
        if reason is not None:
            raise InputError(f"the ghost engine cannot run this gas: {reason}; use NativeEngine() (engine native)")
        return self._advance(state, t, gas, mode=2 if self.switch else 1)


def ghost_unsupported(gas) -> str | None:
    """Why :class:`GhostEngine` cannot run ``gas``, or None: it needs the step
    restitution (sigma = inf) with delta > 0, the exact model (no elastic
    tolerance, no TC time) and an elastic velocity, if any, at most delta."""
    restitution = gas.restitution
    if not restitution.step:
        return f"it needs sigma = inf (the step restitution); sigma is {float(restitution.sigma)!r}"
    if not float(restitution.delta) > 0:
        return "it needs delta > 0"
    if gas.elastic_tolerance is not None:
        return "it runs the exact model: elastic_tolerance must be None"
    if gas.tc_time is not None:
        return "it has no collision memory: tc_time must be None"
    if gas.velocity_floor > float(restitution.delta):
        return "an elastic velocity above delta changes the step restitution"
    return None


def guard_buffer(guard: CollapseGuard) -> jax.Array:
    """The guard as the kernel's float64 buffer, in the field order of the C
    ``gj_guard`` struct (``granular_ffi.cc`` unpacks it)."""
    values = guard.values()
    return jnp.stack([jnp.float64(values.window), jnp.float64(values.patience), values.max_contact_share,
                      values.max_collision_rate, values.contact_rate_floor, jnp.float64(values.stall_patience)])


@functools.partial(jax.jit, static_argnames=("length", "step", "threads", "mode"))
def ffi_evolve(x, v, time, t_end, model, guard, last, *, length, step, threads, mode=0):
    """The FFI call itself, jit-compatible, no checks: (R, N) float64 positions
    (unwrapped, as :class:`State`) and velocities, (R,) start and end times,
    model = [r0, delta, sigma, elastic tolerance, elastic velocity, tc time] (0, 0, 0:
    exact), guard (:func:`guard_buffer`), last: (R, N) last collision times
    relative to the start (the TC model) or (1,) (no memory), static ring length,
    step (sigma = inf), thread count and mode (0 the ordered loop, 1 islands, 2
    the ordered loop until islands pay: :class:`GhostEngine`). Returns x, v, time reached, last,
    collisions, contact predictions, status and the order correction
    (:class:`granjax.EngineResult`)."""
    reason = unavailable_reason()
    if reason is not None:
        raise InputError(f"the native engine is not available: {reason}")
    rows = x.shape[0]
    shapes = (jax.ShapeDtypeStruct(x.shape, jnp.float64), jax.ShapeDtypeStruct(v.shape, jnp.float64),
              jax.ShapeDtypeStruct((rows,), jnp.float64), jax.ShapeDtypeStruct(last.shape, jnp.float64),
              jax.ShapeDtypeStruct((rows,), jnp.int64),
              jax.ShapeDtypeStruct((rows,), jnp.int64), jax.ShapeDtypeStruct((rows,), jnp.int32),
              jax.ShapeDtypeStruct((rows,), jnp.float64))
    call = jax.ffi.ffi_call(_build.TARGET, shapes, vmap_method="sequential",
                            input_output_aliases={0: 0, 1: 1, 6: 3})
    return call(x, v, time, t_end, model, guard, last, length=np.float64(length), step=np.int64(step),
                threads=np.int64(threads), mode=np.int64(mode))
