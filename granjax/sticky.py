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
until no violator is left. Pooled blocks are compacted to the front, and once
every realization fits in half the capacity the block arrays are cut in half.
Block counts roughly halve each pass, so a projection costs O(N).

Clusters are stored one slot per particle: members share position and velocity
bitwise, and a cluster across the wrap has ``position[N-1] == position[0] + L``
exactly. Each row is re-centred by a multiple of L so that ``position[:, 0]`` lies
in [0, L). Units as in :mod:`granjax.state`.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .errors import InputError
from .state import State
from .x64 import require_x64

# Below this many blocks in all realizations together the remaining passes run at
# one size (a pass there costs little more than the loop overhead).
_MIN_BLOCKS = 1 << 16
# Each cut shrinks the block capacity by this factor. The first pass leaves about
# N/2 blocks, a few more than N/2 for large dt.
_FIRST_SHRINK = 0.6
_SHRINK = 0.5


def evolve(state: State, t: float) -> tuple[State, jax.Array]:
    """Advance every realization from ``state.time`` to the absolute time ``t``.

    Returns the new state and the merges per realization, shape (R,) int64: the
    number of clusters before minus after. Raises :class:`InputError` if ``t`` is
    not finite or earlier than some ``state.time``.
    """
    require_x64()
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise InputError(f"t must be a number; got {t!r}") from None
    if not np.isfinite(t):
        raise InputError(f"t must be finite; got {t}")
    latest = float(np.max(np.asarray(state.time)))
    if t < latest:
        raise InputError(f"t = {t:g} is earlier than the state time {latest:g}")
    return _project(state, t - state.time)


def step(state: State, dt) -> tuple[State, jax.Array]:
    """Advance every realization by ``dt >= 0`` (a scalar, or one per realization):
    ``X(t + dt) = P(X(t) + dt V(t))``. Returns the new state and the merges (R,)."""
    require_x64()
    dt = np.asarray(dt, np.float64)
    if dt.ndim > 1 or (dt.ndim == 1 and dt.shape != (state.realizations,)):
        raise InputError(
            f"dt must be a scalar or have shape ({state.realizations},); got {dt.shape}"
        )
    if not np.all(np.isfinite(dt)) or np.any(dt < 0):
        raise InputError("dt must be finite and non-negative")
    return _project(state, jnp.broadcast_to(jnp.asarray(dt), (state.realizations,)))


def same_cluster_as_next(state: State) -> jax.Array:
    """(R, N) bool: particle i is in the cluster of particle i + 1 (for i = N-1:
    of particle 0, across the wrap), i.e. has the same position and velocity."""
    return _bonds(state.position, state.velocity, state.length)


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
def _cluster_count(x, v, length):
    return x.shape[1] - jnp.sum(_bonds(x, v, length), axis=1, dtype=jnp.int64)


class _Blocks(NamedTuple):
    """Blocks of consecutive particles, compacted to the front of each row.

    total: (R, C) sum of the members' free-streamed positions (members at the row
    start that belong to the last block counted + L). mass: (R, C) member count.
    count: (R,) number of valid blocks. offset: (R,) number of particles at the row
    start that belong to the last block (across the wrap). chain: (R, C) block b is
    to be pooled with block b + 1 (the last valid block: with block 0).
    """

    total: jax.Array
    mass: jax.Array
    count: jax.Array
    offset: jax.Array
    chain: jax.Array


@jax.jit
def _project(state: State, dt: jax.Array) -> tuple[State, jax.Array]:
    x, v, length = state.position, state.velocity, state.length
    r, n = x.shape
    y = x + dt[:, None] * v
    y_next = _next(y, y[:, 0] + length)
    bonds = _bonds(x, v, length)
    # Members of a cluster pool whatever the rounding of y (wrap cluster: y_0 + L).
    blocks = _Blocks(
        total=y,
        mass=jnp.ones_like(y),
        count=jnp.full(r, n),
        offset=jnp.zeros(r, jnp.int64),
        chain=(y >= y_next) | bonds,
    )
    new_x, new_v, clusters = _solve(blocks, jnp.bool_(True), v, length)
    moved = dt > 0
    new_x = jnp.where(moved[:, None], new_x, x)
    new_v = jnp.where(moved[:, None], new_v, v)
    merges = jnp.where(moved, n - jnp.sum(bonds, axis=1, dtype=jnp.int64) - clusters, 0)
    return State(new_x, new_v, state.time + dt, length), merges


def _solve(blocks: _Blocks, pending, v, length):
    """Pool until no violator is left (``pending``: some row still has one), cutting
    the capacity whenever every row fits in the next one; then expand to particles."""
    rows, capacity = blocks.chain.shape
    smaller = int(capacity * (_FIRST_SHRINK if capacity == v.shape[1] else _SHRINK))
    final = rows * capacity <= _MIN_BLOCKS

    def go_on(carry):
        blocks, pending = carry
        return pending if final else pending & (jnp.max(blocks.count) > smaller)

    blocks, pending = jax.lax.while_loop(
        go_on, lambda carry: _pool(carry[0], length), (blocks, pending)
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
        mass=blocks.mass[:, :capacity],
        chain=blocks.chain[:, :capacity],
    )


def _pool(blocks: _Blocks, length):
    """One pass: pool every maximal chained run of blocks (cyclically per row)."""
    total, mass, count, offset, chain = blocks
    r, c = total.shape
    index = jnp.arange(c)
    last = (count - 1)[:, None]
    valid = index < count[:, None]
    chain_before = jnp.where(
        index == 0,
        jnp.take_along_axis(chain, last, axis=1),
        jnp.pad(chain[:, :-1], ((0, 0), (1, 0))),
    )
    start = ~(valid & chain_before)
    segment = jnp.cumsum(start, axis=1, dtype=jnp.int32) - 1
    pooled_count = jnp.take_along_axis(segment, last, axis=1)[:, 0] + 1
    # Blocks before the first start join the last segment across the wrap.
    head = segment < 0
    segment = jnp.where(head, pooled_count[:, None] - 1, segment)
    total = total + jnp.where(head, length * mass, 0.0)
    offset = offset + jnp.sum(jnp.where(head, mass, 0.0), axis=1).astype(offset.dtype)
    flat = (segment + c * jnp.arange(r, dtype=jnp.int32)[:, None]).reshape(-1)
    total = jax.ops.segment_sum(total.reshape(-1), flat, r * c).reshape(r, c)
    mass = jax.ops.segment_sum(mass.reshape(-1), flat, r * c).reshape(r, c)

    valid = index < pooled_count[:, None]
    mean = jnp.where(valid, total / jnp.where(valid, mass, 1.0), 0.0)
    mean_next = _next(mean, mean[:, 0] + length, last=pooled_count - 1)
    chain = valid & (mean >= mean_next)
    pending = jnp.any(valid & (mean > mean_next))
    return _Blocks(total, mass, pooled_count, offset, chain), pending


def _expand(blocks: _Blocks, v, length):
    """Block means back to one slot per particle, rows re-centred by multiples of
    L; a block's velocity is the mean of its members' velocities ``v``."""
    total, mass, count, offset, _ = blocks
    r, c = total.shape
    n = v.shape[1]
    index = jnp.arange(c)
    last = (count - 1)[:, None]
    valid = index < count[:, None]
    position = jnp.where(valid, total / jnp.where(valid, mass, 1.0), 0.0)
    # A single cluster is placed in the coordinates of particle 0, off the wrap.
    whole = count == 1
    position = jnp.where((whole & (offset > 0))[:, None], position - length, position)
    offset = jnp.where(whole, 0, offset)
    wraps = offset > 0
    wrapped_last = jnp.take_along_axis(position, last, axis=1)[:, 0] - length
    first = jnp.where(wraps, wrapped_last, position[:, 0])
    position = position - (jnp.floor(first / length) * length)[:, None]
    # Wrap cluster: head + L == tail exactly (tail in [L, 2L), so tail - L is exact).
    tail = jnp.take_along_axis(position, last, axis=1)[:, 0]
    tail = (tail - length) + length
    head = tail - length
    position = jnp.where(wraps[:, None] & (index == last), tail[:, None], position)

    members = mass.astype(jnp.int32)
    first_particle = offset[:, None] + jnp.cumsum(members, axis=1) - members
    flat = jnp.where(valid, first_particle + n * jnp.arange(r)[:, None], r * n)
    starts = jnp.zeros(r * n, jnp.int32).at[flat.reshape(-1)].add(1, mode="drop")
    block = jnp.cumsum(starts.reshape(r, n), axis=1, dtype=jnp.int32) - 1
    block = jnp.where(block < 0, last, block)
    flat_block = (block + c * jnp.arange(r)[:, None]).reshape(-1)
    velocity = jax.ops.segment_sum(v.reshape(-1), flat_block, r * c).reshape(r, c)
    velocity = velocity / jnp.where(valid, mass, 1.0)
    x = jnp.take_along_axis(position, block, axis=1)
    x = jnp.where(jnp.arange(n) < offset[:, None], head[:, None], x)
    return x, jnp.take_along_axis(velocity, block, axis=1), count
