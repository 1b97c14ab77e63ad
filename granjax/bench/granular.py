"""Throughput of the exact granular engines: collisions (events) per second.

Without ``warmup_t`` the R realizations start from the paper's initial
condition (N particles, L = N) and the interval [0, t] is timed. With
``warmup_t`` the interval [warmup_t, warmup_t + t] is timed on a clustered
state: WARMUP_DISTINCT realizations are evolved to warmup_t once per process
(untimed, fastest exact engine) and the first ``min(R, WARMUP_DISTINCT)`` are
repeated to fill R rows, so that large R does not pay R full warm-ups. Compilation is excluded: the engine first runs a short
interval on the same shapes (``compile_seconds`` is that call's wall time).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InputError
from ..granular import GranularGas, engine_named
from ..restitution import velocity_dependent
from ..state import State, initial_state
from ..x64 import require_x64

WARMUP_DISTINCT = 4


def benchmark(n: int, realizations: int, t: float, r0: float = 0.5, delta: float = 0.001,
              sigma: float = 3.0, seed: int = 0, engine: str = "auto",
              elastic_tolerance: float | None = None, warmup_t: float | None = None,
              threads: int | None = None, elastic_velocity: float | None = None) -> dict:
    """Time ``evolve`` over an interval of length ``t``; returns a JSON-ready dict
    (collisions_per_second = collisions summed over realizations / wall seconds;
    collisions_per_cpu_second divides by the CPU time of all this process's
    threads: the per-core figure, and the fairer one where other work shares the
    cores; events_per_second and events_per_cpu_second are the same numbers).
    threads: the engine's thread count, for an engine with threads of its own
    (None: every core). elastic_tolerance, elastic_velocity: the model's
    regularizations (None: the exact model)."""
    require_x64()
    gas = GranularGas(velocity_dependent(r0, delta, sigma), elastic_tolerance, engine=engine_named(engine),
                      elastic_velocity=elastic_velocity)
    chosen = gas.running_engine
    if threads is not None:
        if not chosen.own_threads:
            raise InputError(f"threads apply to an engine with threads of its own; engine {engine!r} runs "
                             f"{chosen.name!r}, which leaves them to XLA")
        chosen = chosen.with_threads(threads)
    gas = dataclasses.replace(gas, engine=chosen)
    used = chosen.name
    state, start = start_state(n, realizations, r0, delta, sigma, seed, elastic_tolerance, warmup_t,
                               elastic_velocity)

    began = time.perf_counter()
    _, collisions = gas.evolve(state, start + min(t, 1e-3))
    collisions.block_until_ready()
    compile_seconds = time.perf_counter() - began

    began, cpu_began = time.perf_counter(), time.process_time()
    _, collisions = gas.evolve(state, start + t)
    collisions = np.asarray(collisions)
    wall, cpu = time.perf_counter() - began, time.process_time() - cpu_began
    total = int(collisions.sum())
    per_wall = total / wall if wall > 0 else math.inf
    per_cpu = total / cpu if cpu > 0 else math.inf
    return dict(
        benchmark="granular", engine=used, engine_requested=engine, n=int(n),
        realizations=int(realizations), t=float(t), t_start=float(start),
        warmup_t=None if warmup_t is None else float(warmup_t),
        warmup_distinct=None if warmup_t is None else min(realizations, WARMUP_DISTINCT),
        r0=float(r0), delta=float(delta), sigma="inf" if math.isinf(sigma) else float(sigma),
        elastic_tolerance=elastic_tolerance, elastic_velocity=elastic_velocity, seed=int(seed),
        guard_window=gas.active_guard.window, guard_patience=gas.active_guard.patience,
        collisions=total, collisions_per_realization=float(collisions.mean()),
        wall_seconds=wall, cpu_seconds=cpu, compile_seconds=compile_seconds,
        collisions_per_second=per_wall, collisions_per_cpu_second=per_cpu,
        events_per_second=per_wall, events_per_cpu_second=per_cpu,
        device=jax.devices()[0].device_kind, platform=jax.default_backend(),
        device_count=jax.local_device_count(), threads=chosen.threads_used(),
        cpu_count=os.cpu_count(), load_average=os.getloadavg()[0])


def start_state(n: int, realizations: int, r0: float = 0.5, delta: float = 0.001, sigma: float = 3.0,
                seed: int = 0, elastic_tolerance: float | None = None,
                warmup_t: float | None = None, elastic_velocity: float | None = None) -> tuple[State, float]:
    """The state :func:`benchmark` times from, and its time (0 without
    ``warmup_t``): for timing another program on the same realizations."""
    require_x64()
    if warmup_t is None:
        return initial_state(seed, n, float(n), realizations), 0.0
    distinct = min(realizations, WARMUP_DISTINCT)
    x, v = _warm(seed, n, WARMUP_DISTINCT, float(r0), float(delta), float(sigma), elastic_tolerance,
                 float(warmup_t), elastic_velocity)
    rows = np.arange(realizations) % distinct
    return (State(jnp.asarray(x[rows]), jnp.asarray(v[rows]), jnp.full(realizations, float(warmup_t)),
                  float(n)), float(warmup_t))


@functools.lru_cache(maxsize=4)
def _warm(seed, n, distinct, r0, delta, sigma, elastic_tolerance, warmup_t, elastic_velocity):
    """Positions and velocities of ``distinct`` realizations at warmup_t (cached:
    a benchmark series over R warms up once)."""
    fastest = GranularGas(velocity_dependent(r0, delta, sigma), elastic_tolerance, elastic_velocity=elastic_velocity)
    warm, _ = fastest.evolve(initial_state(seed, n, float(n), distinct), warmup_t)
    return np.asarray(warm.position), np.asarray(warm.velocity)
