"""The pure-JAX granular engine: exact, batched event-driven dynamics on a ring.

Physics: N unit masses on a ring of length L stream freely until neighbours
i, j = i + 1 (mod N) meet; then, with r = r(u_i - u_j) from
:mod:`granjax.restitution`,
``u_i' = u_i (1 - r)/2 + u_j (1 + r)/2`` and ``u_j' = u_j (1 - r)/2 + u_i (1 + r)/2``.
Pair p is (p, p + 1); pair N - 1 is the wrap pair (N - 1, 0). Order never
changes, and every event is processed exactly, in (time, pair index) order.

Algorithm: all realizations advance one event per step in flat batch arrays.

- particle rows ``[x - origin, v, t_last, origin_next - origin]``: lazy free
  streaming; ``origin`` is floor(x) at the start of the call (exact integers),
  so gaps resolve to the rounding of O(1) numbers instead of O(L) ones (its
  effect on contact predictions: docs/physics.md); times are relative to the
  start of the call for the same reason. One gather reads particles
  i - 1 .. i + 2, one scatter writes i and i + 1;
- a min tree over pair times: blocks of 32 pair times, their minima in blocks
  of 16, and so on until at most 64 nodes are left. The next event scans the
  top and descends through the first child equal to the minimum, which is
  (time, pair index) order; an event rewrites three pair times and two nodes
  a level (three when N = 1 mod 32, where the wrap pair is alone in its block);
- a collision puts both particles at their midpoint; the collided pair cannot
  meet again before a neighbour changes one of their velocities (it is
  receding, or comoving for r = 0), so its time is set to infinity;
- a pair predicted at gap <= 0 and closing collides at once (never lost); such
  predictions are counted (``contact_predictions``), which is also the collapse
  signal (:class:`granjax.granular.CollapseGuard`);
- ``events_per_turn`` events are unrolled per ``lax.while_loop`` turn; the loop
  carry is updated in place. Events later than the stop time are never
  processed; at the end every particle is streamed to the stop time and
  rounding is kept from breaking the order (running max, then the wrap); the
  largest distance that clamp moves a particle is reported
  (``order_correction``).

The result is a deterministic function of (state, t) and the options: the
same sequence of stop times gives the same bits. With ``portable_math`` (the
default) a realization's bits also do not depend on the other realizations in
the batch or on the number of devices (realizations are split over local
devices by :mod:`granjax.sharding`); without it they do, at the last bit,
which chaos amplifies.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from .. import sharding, validate
from ..restitution import CollisionLaw
from ..state import State
from ..x64 import require_x64
from ._shared import EngineResult, Status, checked_end_time, last_collision_since
from .engine import Engine, register

_LEAF_BLOCK, _NODE_BLOCK, _TOP = 32, 16, 64


JAX_ENGINE_BYTES_PER_PARTICLE = 80
"""JAX engine temporaries per particle and realization: above XLA's memory
analysis of the kernel at N = 1e3 to 1e6 (docs/reliability.md); a test keeps it so."""


@register
@dataclasses.dataclass(frozen=True)
class JaxEngine(Engine):
    """The pure-JAX engine: runs on any JAX device and splits the realizations
    over the local devices.

    events_per_turn: events unrolled per ``while_loop`` turn (speed only).
    portable_math: evaluate r(v_rel) with exp and log written in elementary
        arithmetic (:func:`granjax.restitution.portable_coefficient`), so each
        realization's bits do not depend on how many realizations share a device
        (its cost in speed: docs/physics.md). False uses ``restitution(v_rel)``
        (XLA's exp and pow).
    """

    events_per_turn: int = 8
    portable_math: bool = True

    name = "jax"
    preference = 10
    device_memory = True

    def __post_init__(self):
        validate.integer("events_per_turn", self.events_per_turn, 1)
        validate.flag("portable_math", self.portable_math)

    def describe(self) -> dict:
        return dict(engine=self.name, events_per_turn=int(self.events_per_turn),
                    portable_math=int(self.portable_math))

    def evolve(self, state: State, t: float, gas) -> EngineResult:
        require_x64()
        t = checked_end_time(state, t)
        law = gas.law
        stop = t - state.time
        last = last_collision_since(state) if law.remembers else jnp.zeros((state.realizations, 0))
        x, v, reached, collisions, contacts, status, correction, last = sharding.map_realizations(
            _kernel, (state.position, state.velocity, stop, last), (law, gas.active_guard.values()),
            static=dict(length=float(state.length), events_per_turn=int(self.events_per_turn),
                        portable=self.portable_math))
        time = jnp.where(status == Status.OK, t, state.time + reached)
        last = state.time[:, None] + last if law.remembers else None
        return EngineResult(State(x, v, time, state.length, last), collisions, contacts, status, time, self.name,
                            correction)

    def work_bytes(self, particles: int, realizations: int) -> int:
        """XLA's temporaries: the particle rows, the pair-time tree and the initial
        predictions (``JAX_ENGINE_BYTES_PER_PARTICLE`` per particle), for the
        realizations padded to a whole number per local device."""
        devices = len(sharding.local_devices())
        return JAX_ENGINE_BYTES_PER_PARTICLE * -(-realizations // devices) * devices * particles


# The kernel.


def predict(fa, va, ta, fb, vb, tb, offset):
    """Next collision time of particles a and b (b to the right of a).

    Particle rows hold position relative to an origin (``offset`` = origin_b -
    origin_a, plus L across the wrap), velocity and time of last update. Both
    are streamed to the later of their times t0; a closing pair at gap > 0
    meets at t0 + gap / closing speed, at gap <= 0 at once (t0); a pair that is
    not closing never meets (inf). Returns (time, gap <= 0).
    """
    t0 = jnp.maximum(ta, tb)
    gap = offset + ((fb + vb * (t0 - tb)) - (fa + va * (t0 - ta)))
    closing = va - vb
    contact = gap <= 0
    meet = jnp.where(contact, t0, t0 + gap / jnp.where(closing > 0, closing, 1.0))
    return jnp.where(closing > 0, meet, jnp.inf), contact


def collide(vi, vj, law: CollisionLaw, portable=True, recent=None):
    """Post-collision velocities of the left particle i and the right one j
    under ``law`` (:meth:`CollisionLaw.coefficient`; ``recent``: where True, a
    particle collided less than the law's ``tc_time`` ago)."""
    r = law.coefficient(vi - vj, portable, recent)
    keep, give = (1.0 - r) / 2, (1.0 + r) / 2
    return vi * keep + vj * give, vj * keep + vi * give


def _first_min(values):
    """Minimum along the last axis and the first index that attains it."""
    low = jnp.min(values, axis=-1)
    return low, jnp.argmax(values == low[..., None], axis=-1)


def _tree_fanouts(n):
    fanouts, size = [], n
    while size > _TOP:
        fanouts.append(_LEAF_BLOCK if not fanouts else _NODE_BLOCK)
        size = -(-size // fanouts[-1])
    return fanouts


def _build_tree(pair_times, fanouts):
    """Minima of blocks, of blocks of blocks, ...: level 0 is the pair times,
    each level padded with inf to a whole number of its parents' blocks and
    flattened over realizations."""
    rows = pair_times.shape[0]
    values = [pair_times]
    for fan in fanouts:
        nodes = -(-values[-1].shape[1] // fan)
        values[-1] = jnp.pad(values[-1], ((0, 0), (0, nodes * fan - values[-1].shape[1])),
                             constant_values=jnp.inf)
        values.append(jnp.min(values[-1].reshape(rows, nodes, fan), axis=-1))
    return [level.reshape(-1) for level in values]


def _update_tree(values, changed, fanouts, rows):
    """Recompute the nodes above the changed pair indices ``changed`` (R, k)."""
    row = jnp.arange(rows, dtype=changed.dtype)[:, None]
    for level, fan in enumerate(fanouts):
        changed = changed // fan
        children = (row * (values[level].shape[0] // rows) + changed * fan)[..., None] + jnp.arange(fan)
        parent = row * (values[level + 1].shape[0] // rows) + changed
        values[level + 1] = values[level + 1].at[parent].set(jnp.min(values[level][children], axis=-1))
    return values


def _next_event(values, fanouts, rows):
    """Earliest pair time per realization and its pair, first index on ties:
    scan the top level, then descend through the first child equal to it."""
    low, node = _first_min(values[-1].reshape(rows, -1))
    row = jnp.arange(rows, dtype=node.dtype)
    for level, fan in reversed(list(enumerate(fanouts))):
        children = (row * (values[level].shape[0] // rows) + node * fan)[:, None] + jnp.arange(fan)
        node = node * fan + jnp.argmax(values[level][children] == low[:, None], axis=-1)
    return low, node


@functools.partial(jax.jit, static_argnames=("length", "events_per_turn", "portable"))
def _kernel(x, v, stop, last, law, guard, *, length, events_per_turn, portable):
    """Event loop on (R, N) positions/velocities to relative times ``stop`` (R,),
    under the :class:`CollisionLaw` ``law`` with the collapse guard ``guard``
    (:class:`GuardValues`); where the law remembers (the TC model), ``last``
    (R, N) holds each particle's last collision time relative to the start.

    Returns positions, velocities, relative time reached, collisions, contact
    predictions, status, the order correction (all per realization) and ``last``
    at the end.
    """
    rows, n = x.shape
    memory = law.remembers
    window, patience = guard.window, guard.patience
    max_share, max_rate, rate_floor = guard.max_contact_share, guard.max_collision_rate, guard.contact_rate_floor
    fanouts = _tree_fanouts(n)
    index = jnp.int32 if rows * n < 2**30 else jnp.int64
    # pairs p - 1, p, p + 1 change; p shares a block with p - 1 or p + 1 unless
    # the last block holds the wrap pair alone
    changed_span = jnp.asarray([-1, 0, 1] if n % _LEAF_BLOCK == 1 else [-1, 1], index)

    origin = jnp.floor(x)
    offset = jnp.roll(origin, -1, axis=1) - origin
    offset = offset.at[:, -1].add(length)
    zero = jnp.zeros_like(x)
    initial, initial_contact = predict(x - origin, v, zero, jnp.roll(x - origin, -1, axis=1),
                                       jnp.roll(v, -1, axis=1), zero, offset)
    values = _build_tree(initial, fanouts)
    # row k: position relative to its origin, velocity, time of last update,
    # origin of k + 1 minus origin of k (pair k's offset; read only) and, with
    # memory, the time of its last collision
    columns = [x - origin, v, zero, offset] + ([last] if memory else [])
    particles = jnp.stack(columns, axis=-1).reshape(rows * n, len(columns))
    base = (jnp.arange(rows, dtype=index) * n)[:, None]
    pair_base = (jnp.arange(rows, dtype=index) * (values[0].shape[0] // rows))[:, None]
    neighbourhood = jnp.arange(-1, 3, dtype=index)
    counts = jnp.zeros(rows, jnp.int64)

    def event(carry):
        particles, values, collisions, contacts, clock, status = carry
        when, p = _next_event(values, fanouts, rows)
        p = p.astype(index)
        active = (when <= stop) & (status == Status.OK)
        labels = (p[:, None] + neighbourhood) % n
        gathered = particles[base + labels]
        left, a, b, right = (gathered[:, k] for k in range(4))
        d = gathered[:, :3, 3]
        at_i = a[:, 0] + a[:, 1] * (when - a[:, 2])
        at_j = b[:, 0] + b[:, 1] * (when - b[:, 2])
        half_gap = (d[:, 1] + (at_j - at_i)) / 2
        recent = (when - a[:, 4] < law.tc_time) | (when - b[:, 4] < law.tc_time) if memory else None
        vi, vj = collide(a[:, 1], b[:, 1], law, portable, recent)
        memory_column = [when] if memory else []
        new_a = jnp.stack([at_i + half_gap, vi, when, d[:, 1]] + memory_column, -1)
        new_b = jnp.stack([at_j - half_gap, vj, when, d[:, 2]] + memory_column, -1)
        if n == 2:
            left, right = new_b, new_a
        t_left, c_left = predict(left[:, 0], left[:, 1], left[:, 2], new_a[:, 0], vi, when, d[:, 0])
        t_right, c_right = predict(new_b[:, 0], vj, when, right[:, 0], right[:, 1], right[:, 2], d[:, 2])
        new_rows = jnp.where(active[:, None, None], jnp.stack([new_a, new_b], 1), gathered[:, 1:3])
        particles = particles.at[base + labels[:, 1:3]].set(new_rows, unique_indices=n > 2)
        slots = pair_base + labels[:, :3]
        new_times = jnp.stack([t_left, jnp.full_like(t_left, jnp.inf), t_right], -1)
        values = list(values)
        values[0] = values[0].at[slots].set(jnp.where(active[:, None], new_times, values[0][slots]))
        values = _update_tree(values, (p[:, None] + changed_span) % n, fanouts, rows)
        collisions = collisions + active
        contacts = contacts + active * (c_left.astype(jnp.int64) + c_right)
        clock = jnp.where(active, when, clock)
        return particles, values, collisions, contacts, clock, status

    def turn(carry):
        core, window_collisions, window_contacts, window_start, strikes, stalls = carry
        for _ in range(events_per_turn):
            core = event(core)
        particles, values, collisions, contacts, clock, status = core
        window_collisions = window_collisions + (collisions - carry[0][2])
        window_contacts = window_contacts + (contacts - carry[0][3])
        full = window_collisions >= window
        elapsed = n * (clock - window_start)
        too_fast = window_collisions > max_rate * elapsed
        too_many_contacts = ((window_contacts > max_share * window_collisions)
                             & (window_collisions > rate_floor * elapsed))
        flagged = too_many_contacts | too_fast
        strikes = jnp.where(full, jnp.where(flagged, strikes + 1, 0), strikes)
        stalls = jnp.where(full, jnp.where(elapsed == 0, stalls + 1, 0), stalls)
        stalled = stalls >= guard.stall_patience
        stop = full & (status == Status.OK) & (stalled | (flagged & (strikes >= patience)))
        verdict = jnp.where(too_many_contacts & ~stalled, Status.CONTACT_COLLAPSE, Status.RATE_COLLAPSE)
        status = jnp.where(stop, verdict, status)
        core = particles, values, collisions, contacts, clock, status
        return (core, jnp.where(full, 0, window_collisions), jnp.where(full, 0, window_contacts),
                jnp.where(full, clock, window_start), strikes, stalls)

    def pending(carry):
        values, status = carry[0][1], carry[0][5]
        when = jnp.min(values[-1].reshape(rows, -1), axis=-1)
        return jnp.any((when <= stop) & (status == Status.OK))

    status = jnp.full(rows, Status.OK, jnp.int32)
    core = (particles, values, counts, jnp.sum(initial_contact, axis=1, dtype=jnp.int64),
            jnp.zeros(rows), status)
    core, *_ = jax.lax.while_loop(pending, turn, (core, counts, counts, jnp.zeros(rows), counts, counts))
    particles, _, collisions, contacts, clock, status = core
    reached = jnp.where(status == Status.OK, stop, clock)
    f, v, updated = (particles[:, k].reshape(rows, n) for k in range(3))
    streamed = origin + (f + v * (reached[:, None] - updated))
    x = jax.lax.cummax(streamed, axis=1)
    x = jnp.minimum(x, x[:, :1] + length)
    last = particles[:, 4].reshape(rows, n) if memory else last
    return x, v, reached, collisions, contacts, status, jnp.max(jnp.abs(x - streamed), axis=1), last
