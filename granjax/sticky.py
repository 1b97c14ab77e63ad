"""The sticky gas (ballistic aggregation) on a ring, exact at any time.

Theorem (E, Rykov & Sinai 1996; Brenier & Grenier 1998): the sticky positions at
time t + dt are the mass-weighted isotonic regression (projection onto
non-decreasing sequences) of the free-streamed positions ``y_i = x_i + dt v_i``;
a cluster moves with the mass-weighted mean velocity of its members. The map is a
semigroup, so one projection per output time is exact for any dt.

On the ring the periodic extension ``y_{i+kN} = y_i + kL`` is projected. Its
blocks are shorter than N; neighbours are compared cyclically (the wrap pair
compares ``y_{N-1}`` with ``y_0 + L``), so a block may run across the wrap.

Algorithm (pool adjacent violators, vectorized): each pass pools every maximal
run of blocks with non-increasing means at once with one segment sum (exact: the
pooled mean of a descending run still violates its neighbours); passes repeat
until no violator is left. Exact ties pool too: particles that meet exactly at
the output time are merged. Pooled blocks are compacted to the front, and once
every realization fits in a smaller capacity (0.6 N after the first pass, then
0.3 of the last) the block arrays are cut, so a pass costs in proportion to the
current capacity; from the paper's initial condition a projection costs O(N)
(pass and block counts: docs/physics.md).

Clusters are stored one slot per particle: members share position and velocity
bitwise, and a cluster across the wrap has ``position[N-1] == position[0] + L``
exactly. Each row is re-centred by a multiple of L so that ``position[:, 0]`` lies
in [0, L). Units as in :mod:`granjax.state`.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import validate
from .errors import InputError
from .state import State
from .x64 import require_x64

# Below this many blocks in all realizations together the remaining passes run at
# one size (a pass there costs little more than the loop overhead).
_MIN_BLOCKS = 1 << 16
# Each cut shrinks the block capacity by this factor. The first pass leaves about
# N/2 blocks, a few more than N/2 for large dt. Later cuts skip a level or two of
# halving, with about half the levels to compile (their speed: docs/performance.md).
_FIRST_SHRINK = 0.6
_SHRINK = 0.3


STICKY_BYTES_PER_PARTICLE = 64
"""Sticky projection temporaries per particle and realization: above XLA's
memory analysis of the projection (docs/reliability.md); a test keeps it so."""


@dataclasses.dataclass(frozen=True)
class StickyGas:
    """The sticky gas: r = 0 and coalescence (the paper's delta = 0, r0 = 0)."""

    name = "sticky"
    remembers = False
    own_threads = False
    device_memory = True

    def describe(self) -> dict:
        return dict(model=self.name)

    def provenance(self) -> dict:
        return {}

    def resolved(self) -> StickyGas:
        return self

    def with_threads(self, threads: int) -> StickyGas:
        return self

    def work_bytes(self, particles: int, realizations: int) -> int:
        """The projection's temporaries, ``STICKY_BYTES_PER_PARTICLE`` per particle
        and realization."""
        return STICKY_BYTES_PER_PARTICLE * realizations * particles

    def evolve(self, state: State, t: float) -> tuple[State, jax.Array]:
        """:func:`evolve`: the state at time ``t`` and the merges per realization."""
        return evolve(state, t)


def evolve(state: State, t: float) -> tuple[State, jax.Array]:
    """Ballistic aggregation of every realization from ``state.time`` to the
    absolute time ``t``, exactly.

    Returns the new state and the merges per realization, shape (R,) int64: the
    number of clusters before minus after. Raises :class:`InputError` if ``t`` is
    not finite or earlier than some ``state.time``.
    """
    require_x64()
    if not isinstance(state, State):
        raise InputError(f"state must be a granjax State; got {type(state).__name__}")
    t = validate.end_time(t, state.time)
    return _evolve(state, t - np.asarray(state.time))


def evolve_by(state: State, dt) -> tuple[State, jax.Array]:
    """Evolve every realization by ``dt >= 0`` (a scalar, or one per realization):
    ``X(t + dt) = P(X(t) + dt V(t))``. Returns the new state and the merges (R,)."""
    require_x64()
    dt = np.asarray(dt, np.float64)
    if dt.ndim > 1 or (dt.ndim == 1 and dt.shape != (state.realizations,)):
        raise InputError(
            f"dt must be a scalar or have shape ({state.realizations},); got {dt.shape}"
        )
    if not np.all(np.isfinite(dt)) or np.any(dt < 0):
        raise InputError("dt must be finite and non-negative")
    return _evolve(state, np.broadcast_to(dt, (state.realizations,)))


def aggregate(state: State, t: float) -> tuple[State, jax.Array]:
    """Deprecated name of :func:`evolve`."""
    warnings.warn("granjax.sticky.aggregate is granjax.sticky.evolve now; aggregate goes in the next release",
                  DeprecationWarning, stacklevel=2)
    return evolve(state, t)


def step(state: State, dt) -> tuple[State, jax.Array]:
    """Deprecated name of :func:`evolve_by`."""
    warnings.warn("granjax.sticky.step is granjax.sticky.evolve_by now; step goes in the next release",
                  DeprecationWarning, stacklevel=2)
    return evolve_by(state, dt)


def _evolve(state: State, dt: np.ndarray) -> tuple[State, jax.Array]:
    """Project with host-side ``dt`` (R,) >= 0; rows with dt = 0 stay as they are."""
    if not np.any(dt > 0):
        merges = jnp.zeros(state.realizations, jnp.int64)
        return State(state.position, state.velocity, state.time + dt, state.length), merges
    return _project(state, jnp.asarray(dt), keep_still=bool(np.any(dt == 0)))


def same_cluster_as_next(state: State) -> jax.Array:
    """(R, N) bool: particle i is in the cluster of particle i + 1 (for i = N-1:
    of particle 0, across the wrap), i.e. has the same position and velocity."""
    return _same_cluster_as_next(state.position, state.velocity, state.length)


def cluster_count(state: State) -> jax.Array:
    """Number of clusters per realization, (R,) int64 (a lone particle counts)."""
    return _cluster_count(state.position, state.velocity, state.length)


def _bonds(x, v, length):
    return (x == _next(x, x[:, 0] + length)) & (v == _next(v, v[:, 0]))


def _next(a, wrapped, last=None):
    """``a`` shifted left by one along each row; the entry at index ``last`` (default:
    the last column) is ``wrapped``, (R,). (Pad, not concatenate: XLA fuses it.)"""
    index = jnp.arange(a.shape[1])
    last = a.shape[1] - 1 if last is None else last[:, None]
    shifted = jnp.pad(a[:, 1:], ((0, 0), (0, 1)))
    return jnp.where(index == last, wrapped[:, None], shifted)


@functools.partial(jax.jit, static_argnames="length")
def _same_cluster_as_next(x, v, length):
    return _bonds(x, v, length)


@functools.partial(jax.jit, static_argnames="length")
def _cluster_count(x, v, length):
    return x.shape[1] - jnp.sum(_bonds(x, v, length), axis=1, dtype=jnp.int64)


class _Blocks(NamedTuple):
    """Blocks of ring-consecutive particles, compacted to the front of each row.

    total: (R, C) sum of the members' free-streamed positions, in the frame of the
    block's first member (members past the wrap counted + L). first: (R, C) int32
    label of the block's first member; ``first[:, 0]`` particles at the row start
    belong to the last block, across the wrap. count: (R,) number of valid blocks.
    chain: (R, C) block b is to be pooled with block b + 1 (the last one: with 0).
    """

    total: jax.Array
    first: jax.Array
    count: jax.Array
    chain: jax.Array


@functools.partial(jax.jit, static_argnames="keep_still")
def _project(state: State, dt: jax.Array, keep_still: bool) -> tuple[State, jax.Array]:
    """Project every row; ``keep_still``: rows with dt = 0 are returned unchanged
    (otherwise every dt must be positive)."""
    x, v, length = state.position, state.velocity, state.length
    r, n = x.shape
    y = x + dt[:, None] * v
    bonds = jax.lax.optimization_barrier(_bonds(x, v, length))
    # Members of a cluster pool whatever the rounding of y (wrap cluster: y_0 + L).
    blocks = _Blocks(
        total=y,
        first=jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32), (r, n)),
        count=jnp.full(r, n, jnp.int32),
        chain=(y >= _next(y, y[:, 0] + length)) | bonds,
    )
    new_x, new_v, clusters = _solve(blocks, jnp.bool_(True), v, length)
    merges = n - jnp.sum(bonds, axis=1, dtype=jnp.int32) - clusters
    if keep_still:
        moved = dt > 0
        new_x = jnp.where(moved[:, None], new_x, x)
        new_v = jnp.where(moved[:, None], new_v, v)
        merges = jnp.where(moved, merges, 0)
    return State(new_x, new_v, state.time + dt, length), merges.astype(jnp.int64)


def _solve(blocks: _Blocks, pending, v, length):
    """Pool until no violator is left (``pending``: some row may still have one),
    cutting the capacity whenever every row fits in a smaller one; then expand."""
    rows, capacity = blocks.chain.shape
    smaller = int(capacity * (_FIRST_SHRINK if capacity == v.shape[1] else _SHRINK))
    final = rows * capacity <= _MIN_BLOCKS

    def go_on(carry):
        blocks, pending = carry
        return pending if final else pending & (jnp.max(blocks.count) > smaller)

    blocks, pending = jax.lax.while_loop(
        go_on, lambda carry: _pool(carry[0], v.shape[1], length), (blocks, pending)
    )
    if final:
        return _expand(blocks, v, length)
    return jax.lax.cond(
        pending,
        lambda b: _solve(_cut(b, smaller), jnp.bool_(True), v, length),
        lambda b: _expand(b, v, length),
        blocks,
    )


def _cut(blocks: _Blocks, capacity: int) -> _Blocks:
    return blocks._replace(
        total=blocks.total[:, :capacity],
        first=blocks.first[:, :capacity],
        chain=blocks.chain[:, :capacity],
    )


def _row_starts(r, stride):
    """Flat index of the first element of each row, (R, 1)."""
    dtype = jnp.int32 if r * stride < 2**31 else jnp.int64
    return (stride * jnp.arange(r, dtype=dtype))[:, None]


def _mass(first, count, n):
    """Members per block, (R, C) (garbage past ``count``)."""
    return _next(first, first[:, 0] + n, last=count - 1) - first


def _pool(blocks: _Blocks, n, length):
    """One pass: pool every maximal chained run of blocks (cyclically per row)."""
    total, first, count, chain = blocks
    r, c = total.shape
    index = jnp.arange(c)
    last = (count - 1)[:, None]
    valid = index < count[:, None]
    chain_before = jnp.where(
        index == 0,
        jnp.take_along_axis(chain, last, axis=1),
        jnp.pad(chain[:, :-1], ((0, 0), (1, 0))),
    )
    # int32 from the start: a separate bool -> int32 conversion costs a full pass.
    start = jnp.where(valid & chain_before, 0, 1).astype(jnp.int32)
    segment = jnp.cumsum(start, axis=1) - 1
    pooled = jnp.take_along_axis(segment, last, axis=1)[:, 0] + 1
    # Blocks before the first start (the head) join the last segment across the wrap.
    segment = jnp.where(segment < 0, pooled[:, None] - 1, segment)
    rows = _row_starts(r, c)
    flat = (segment + rows).reshape(-1)
    total = jax.ops.segment_sum(total.reshape(-1), flat, r * c)
    leaders = jnp.where((start > 0) & valid, segment + rows, r * c).reshape(-1)
    new_first = jnp.zeros(r * c, jnp.int32).at[leaders].set(first.reshape(-1), mode="drop")
    new_first = new_first.reshape(r, c)
    head_mass = new_first[:, 0] - first[:, 0]
    total = total.at[rows[:, 0] + pooled - 1].add(length * head_mass).reshape(r, c)

    valid = index < pooled[:, None]
    mass = _mass(new_first, pooled, n)
    # Materialized once: XLA would otherwise recompute the division in each use.
    mean = jax.lax.optimization_barrier(
        jnp.where(valid, total / jnp.where(valid, mass, 1), 0.0)
    )
    chain = valid & (mean >= _next(mean, mean[:, 0] + length, last=pooled - 1))
    # Ties count as pending too: pooling them is exact, and they are rare.
    return _Blocks(total, new_first, pooled, chain), jnp.any(chain)


def _expand(blocks: _Blocks, v, length):
    """Block means back to one slot per particle, rows re-centred by multiples of
    L; a block's velocity is the mean of its members' velocities ``v``.
    Returns positions, velocities (R, N) and the block count (R,)."""
    total, first, count, _ = blocks
    r, c = total.shape
    n = v.shape[1]
    index = jnp.arange(c)
    last = (count - 1)[:, None]
    valid = index < count[:, None]
    mass = jnp.where(valid, _mass(first, count, n), 1)
    position = jnp.where(valid, total / mass, 0.0)
    offset = first[:, 0]
    # A single cluster is placed in the frame of particle 0, off the wrap.
    whole = count == 1
    position = jnp.where((whole & (offset > 0))[:, None], position - length, position)
    offset = jnp.where(whole, 0, offset)
    wraps = offset > 0
    wrapped_last = jnp.take_along_axis(position, last, axis=1)[:, 0] - length
    origin = jnp.where(wraps, wrapped_last, position[:, 0])
    position = position - (jnp.floor(origin / length) * length)[:, None]
    # Wrap cluster: head + L == tail exactly (tail in [L, 2L), so tail - L is exact).
    tail = jnp.take_along_axis(position, last, axis=1)[:, 0]
    tail = (tail - length) + length
    head = tail - length
    position = jnp.where(wraps[:, None] & (index == last), tail[:, None], position)

    flat = jnp.where(valid, first + _row_starts(r, n), r * n)
    starts = jnp.zeros(r * n, jnp.int32).at[flat.reshape(-1)].add(1, mode="drop")
    block = jnp.cumsum(starts.reshape(r, n), axis=1, dtype=jnp.int32) - 1
    block = jnp.where(block < 0, last, block)
    flat_block = (block + _row_starts(r, c)).reshape(-1)
    velocity = jax.ops.segment_sum(v.reshape(-1), flat_block, r * c) / mass.reshape(-1)
    # Flat gathers: take_along_axis would build (row, column) index pairs.
    x = position.reshape(-1)[flat_block].reshape(r, n)
    x = jnp.where(jnp.arange(n) < offset[:, None], head[:, None], x)
    return x, velocity[flat_block].reshape(r, n), count
