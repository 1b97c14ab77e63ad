"""Native exact engine for the granular gas: an XLA FFI kernel, CPU only.

Same physics, contact handling, (time, pair index) event order, collapse guard
and stop-exactly-at-t semantics as :mod:`granjax.events`, with the same
floating-point operations in the same order (``granular_core.h``); the two
differ in the last bit only where XLA fuses a multiply-add or evaluates
``exp``/``pow`` differently from the C library, which chaos later amplifies.
Each realization runs the sequential algorithm with a 4-ary heap; realizations
are split over ``threads`` std::threads (default: every core this process may
use), and the result does not depend on the thread count.

Use it through :func:`granjax.events.evolve` / :func:`granjax.events.run` with
``EventOptions(engine="native")`` (or "auto"); :func:`run` here also takes the
thread count. It is a ``jax.ffi.ffi_call`` (works under ``jax.jit``: see
:func:`evolve_arrays`) registered for the CPU platform only: inputs are placed
on one CPU device (the kernel's own threads use every core, so no sharding over
host devices is needed). The kernel is compiled on first use
(:mod:`granjax.native._build`); :func:`available` is False, with
:func:`unavailable_reason` saying why, where that cannot be done.
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError
from ..restitution import VelocityDependent
from ..state import State
from ..x64 import require_x64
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


def run(state: State, t: float, restitution: VelocityDependent, options=None, *,
        threads: int | None = None):
    """Advance every realization exactly to absolute time ``t``; collapse is
    reported in the status of the returned :class:`granjax.events.EventResult`
    (a stopped realization comes back at the time of its last collision)."""
    from ..events import EventOptions, EventResult, checked_end_time

    require_x64()
    options = options if options is not None else EventOptions()
    reason = unavailable_reason()
    if reason is not None:
        raise InputError(f"the native engine is not available: {reason}")
    t = checked_end_time(state, t, restitution)
    threads = default_threads() if threads is None else int(threads)
    if threads < 1:
        raise InputError(f"threads must be >= 1; got {threads}")
    tolerance = 0.0 if options.elastic_tolerance is None else float(options.elastic_tolerance)
    device = jax.devices("cpu")[0]
    put = lambda a: jax.device_put(jnp.asarray(a, jnp.float64), device)
    model = jnp.stack([restitution.r0, restitution.delta, restitution.sigma, jnp.float64(tolerance)])
    x, v, time, collisions, contacts, status = evolve_arrays(
        put(state.position), put(state.velocity), put(state.time),
        put(jnp.full(state.time.shape, t)), put(model),
        length=float(state.length), step=bool(restitution.step), threads=threads,
        guard_window=int(options.guard_window), guard_patience=int(options.guard_patience),
        max_contact_share=float(options.max_contact_share),
        max_collision_rate=float(options.max_collision_rate),
        contact_rate_floor=float(options.contact_rate_floor))
    return EventResult(State(x, v, time, state.length), collisions, contacts, status, time)


@functools.partial(jax.jit, static_argnames=(
    "length", "step", "threads", "guard_window", "guard_patience", "max_contact_share",
    "max_collision_rate", "contact_rate_floor"))
def evolve_arrays(x, v, time, t_end, model, *, length, step, threads, guard_window, guard_patience,
                  max_contact_share, max_collision_rate, contact_rate_floor):
    """The FFI call itself, jit-compatible, no checks: (R, N) float64 positions
    (unwrapped, as :class:`State`) and velocities, (R,) start and end times,
    model = [r0, delta, sigma, elastic tolerance] (tolerance 0: exact), static
    ring length, step (sigma = inf), thread count and guard (as EventOptions).
    Returns x, v, time reached, collisions, contact predictions, status."""
    reason = unavailable_reason()
    if reason is not None:
        raise InputError(f"the native engine is not available: {reason}")
    rows = x.shape[0]
    shapes = (jax.ShapeDtypeStruct(x.shape, jnp.float64), jax.ShapeDtypeStruct(v.shape, jnp.float64),
              jax.ShapeDtypeStruct((rows,), jnp.float64), jax.ShapeDtypeStruct((rows,), jnp.int64),
              jax.ShapeDtypeStruct((rows,), jnp.int64), jax.ShapeDtypeStruct((rows,), jnp.int32))
    call = jax.ffi.ffi_call(_build.TARGET, shapes, vmap_method="sequential",
                            input_output_aliases={0: 0, 1: 1})
    return call(x, v, time, t_end, model, length=np.float64(length), step=np.int64(step),
                threads=np.int64(threads), guard_window=np.int64(guard_window),
                guard_patience=np.int64(guard_patience),
                max_contact_share=np.float64(max_contact_share),
                max_collision_rate=np.float64(max_collision_rate),
                contact_rate_floor=np.float64(contact_rate_floor))
