"""Throughput of the exact sticky engine: one projection from the paper's initial
condition (N particles, L = N, R realizations) to time t.

Compilation is excluded from ``wall_seconds``: the first call (same shapes) is
timed separately as ``compile_seconds`` (compile plus one run); ``wall_seconds``
is the minimum over ``repeats`` further calls (the median is reported too), the
fairer figure on a machine shared with other work.
"""

from __future__ import annotations

import os
import statistics
import time

import jax
import numpy as np

from ..state import initial_state
from ..sticky import evolve
from ..x64 import require_x64


def benchmark(n: int, realizations: int, t: float, seed: int = 0, repeats: int = 3) -> dict:
    """Time ``granjax.sticky.evolve`` from t = 0 to ``t``; returns a JSON-ready dict."""
    require_x64()
    state = initial_state(seed, n, float(n), realizations)
    jax.block_until_ready(state)

    began = time.perf_counter()
    _, merges = evolve(state, t)
    merges = np.asarray(merges)
    compile_seconds = time.perf_counter() - began

    walls, cpus = [], []
    for _ in range(max(int(repeats), 1)):
        began, cpu_began = time.perf_counter(), time.process_time()
        new, _ = evolve(state, t)
        jax.block_until_ready(new)
        walls.append(time.perf_counter() - began)
        cpus.append(time.process_time() - cpu_began)
    wall = min(walls)
    return dict(
        benchmark="sticky",
        n=int(n),
        realizations=int(realizations),
        t=float(t),
        seed=int(seed),
        repeats=len(walls),
        timing="wall_seconds: min over repeats, compile excluded",
        wall_seconds=wall,
        wall_seconds_median=statistics.median(walls),
        cpu_seconds=min(cpus),
        compile_seconds=compile_seconds,
        particles_per_second=n * realizations / wall,
        merges_mean=float(merges.mean()),
        clusters_mean=float(n - merges.mean()),
        device=jax.devices()[0].device_kind,
        platform=jax.default_backend(),
        cpu_count=os.cpu_count(),
        load_average=os.getloadavg()[0],
    )
