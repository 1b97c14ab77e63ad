"""Exact, batched event-driven dynamics of the granular gas on a ring.

Physics: N unit masses on a ring of length L stream freely until neighbours
i, j = i + 1 (mod N) meet; then, with r = r(u_i - u_j) from
:mod:`granjax.restitution`,
``u_i' = u_i (1 - r)/2 + u_j (1 + r)/2`` and ``u_j' = u_j (1 - r)/2 + u_i (1 + r)/2``.
Pair p is (p, p + 1); pair N - 1 is the wrap pair (N - 1, 0). Order never
changes, and every event is processed exactly, in (time, pair index) order.

Algorithm (DESIGN 3.2), all realizations advance one event per step in flat
batch arrays:

- particle rows ``[x - origin, v, t_last, origin_next - origin]``: lazy free
  streaming; ``origin`` is floor(x) at the start of the call (exact integers),
  so gaps resolve to the rounding of O(1) numbers instead of O(L) ones
  (contact predictions per collision, r0 0.5, sigma 3, delta 0.001: 1.3% at
  N = 20000 to t = 28, 4% at N = 1000 to t = 40, against 19-29% measured with
  absolute positions); times are relative to the start of the
  call for the same reason. One gather reads particles i - 1 .. i + 2, one
  scatter writes i and i + 1;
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
  signal (see :class:`EventOptions`);
- ``events_per_turn`` events are unrolled per ``lax.while_loop`` turn; the loop
  carry is updated in place. Events later than the stop time are never
  processed; at the end every particle is streamed to the stop time.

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
import math

import jax
import jax.numpy as jnp
import numpy as np

from . import sharding
from .errors import InelasticCollapseError, InputError
from .restitution import VelocityDependent
from .state import State
from .x64 import require_x64

ENGINES = ("auto", "jax", "native")

OK, CONTACT_COLLAPSE, RATE_COLLAPSE = 0, 1, 2
STATUS_NAMES = {OK: "ok", CONTACT_COLLAPSE: "contact collapse", RATE_COLLAPSE: "rate collapse"}

_LEAF_BLOCK, _NODE_BLOCK, _TOP = 32, 16, 64


@dataclasses.dataclass(frozen=True)
class EventOptions:
    """Options of the granular engine.

    engine: "jax" (this module), "native" (:mod:`granjax.native`, an XLA FFI
        engine, when built), or "auto" (the fastest exact engine available).
    events_per_turn: events unrolled per ``while_loop`` turn (speed only).
    Collapse guard, evaluated per realization at the end of each window of
    ``guard_window`` collisions. A window is flagged
    - "rate collapse" if it ran faster than ``max_collision_rate`` collisions
      per particle per unit time, or
    - "contact collapse" if it had more than ``max_contact_share`` contact
      predictions (a neighbour pair predicted at gap <= 0, in contact to
      rounding) per collision and ran faster than ``contact_rate_floor``.
    The realization stops at the ``guard_patience``-th consecutive flagged
    window, or at once at a window during which the clock did not move at all
    (rate collapse). Collapse stalls the clock for good (r = 0.05, N = 50:
    window after window with no advance, ~1.6 contact predictions per
    collision; a stall can even end by rounding, seed 0 at t = 3.1327, hence
    "at once"). Healthy clusters average 0.01-0.05 contact predictions per
    collision and ~30 collisions per particle per unit time (r0 0.5, sigma 3,
    delta 0.001, N = 20000), but have finite bursts when clusters meet at
    v_rel >> delta and r = r0 compresses them until r(v_rel) -> 1 stops it:
    N = 5000, seed 0, t = 35.46 (share 1-2 at <= 3.3e6 per particle per unit
    time, hence the floor); N = 20000, seed 0: one contact-flagged window at
    t = 476.587, one rate-flagged window (1e9-1e10) at t = 737.79, and with
    elastic_tolerance 1e-3 10-19 consecutive contact-flagged windows at
    t = 331.79 (realization 3). ``inf`` switches a signal off.
    guard_patience: consecutive flagged windows that stop a realization.
    elastic_tolerance: None (the exact model) or eps > 0: a collision with
        1 - r < eps is treated as elastic (r = 1), an approximation.
    portable_math: evaluate r(v_rel) with exp and log written in elementary
        arithmetic (:func:`coefficient`), so each realization's bits do not
        depend on how many realizations share a device (XLA's vectorized exp
        and pow round differently for different batch shapes, and chaos turns
        that into different collision counts after t ~ 10). Costs ~35% of the
        speed on CPU; False uses ``restitution(v_rel)`` directly.
    """

    engine: str = "auto"
    events_per_turn: int = 8
    guard_window: int = 100_000
    guard_patience: int = 100
    max_contact_share: float = 1.0
    max_collision_rate: float = 1e9
    contact_rate_floor: float = 1e7
    elastic_tolerance: float | None = None
    portable_math: bool = True

    def __post_init__(self):
        if self.engine not in ENGINES:
            raise InputError(f"engine must be one of {ENGINES}; got {self.engine!r}")
        _positive_int("events_per_turn", self.events_per_turn)
        _positive_int("guard_window", self.guard_window)
        _positive_int("guard_patience", self.guard_patience)
        for name in ("max_contact_share", "max_collision_rate"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not value > 0:
                raise InputError(f"{name} must be a number > 0 (inf switches it off); got {value!r}")
        floor = self.contact_rate_floor
        if not isinstance(floor, (int, float)) or not 0 <= floor < math.inf:
            raise InputError(f"contact_rate_floor must be a finite number >= 0; got {floor!r}")
        tol = self.elastic_tolerance
        if tol is not None and (not isinstance(tol, (int, float)) or not 0 < tol <= 1):
            raise InputError(f"elastic_tolerance must be None or a number in (0, 1]; got {tol!r}")
        if not isinstance(self.portable_math, bool):
            raise InputError(f"portable_math must be True or False; got {self.portable_math!r}")

    def describe(self) -> dict:
        """Plain scalars for netCDF attributes (elastic_tolerance -1: exact;
        engine_used: the engine that "auto" resolves to on this machine)."""
        return dict(
            engine=self.engine,
            engine_used=_engine(self),
            events_per_turn=int(self.events_per_turn),
            guard_window=int(self.guard_window),
            guard_patience=int(self.guard_patience),
            max_contact_share=float(self.max_contact_share),
            max_collision_rate=float(self.max_collision_rate),
            contact_rate_floor=float(self.contact_rate_floor),
            elastic_tolerance=-1.0 if self.elastic_tolerance is None else float(self.elastic_tolerance),
            portable_math=int(self.portable_math),
        )


@dataclasses.dataclass(frozen=True)
class EventResult:
    """What :func:`run` returns, per realization (R,).

    state: the state at ``time_reached`` (= t where status is OK).
    collisions: collisions during the call (int64).
    contact_predictions: pair predictions that found gap <= 0 (int64).
    status: OK, CONTACT_COLLAPSE or RATE_COLLAPSE (see STATUS_NAMES).
    time_reached: absolute time each realization was advanced to.
    """

    state: State
    collisions: jax.Array
    contact_predictions: jax.Array
    status: jax.Array
    time_reached: jax.Array

    @property
    def ok(self) -> bool:
        return bool(np.all(np.asarray(self.status) == OK))


def evolve(state: State, t: float, restitution: VelocityDependent,
           options: EventOptions | None = None) -> tuple[State, jax.Array]:
    """Advance every realization exactly from ``state.time`` to absolute time ``t``.

    Returns the state at t (every particle streamed to t) and the number of
    collisions per realization during the call, (R,) int64. Raises
    :class:`InelasticCollapseError` (naming the first stopped realization, its
    time and collision count) when the collapse guard stops a realization.
    ``options.engine`` "native", or "auto" where it is available, runs
    :mod:`granjax.native` instead of this module's kernel.
    """
    result = run(state, t, restitution, options)
    status = np.asarray(result.status)
    if np.any(status != OK):
        r = int(np.nonzero(status != OK)[0][0])
        time = float(result.time_reached[r])
        collisions = int(result.collisions[r])
        raise InelasticCollapseError(
            f"inelastic collapse ({STATUS_NAMES[int(status[r])]}) in realization {r} at "
            f"t = {time:.6g} after {collisions} collisions in this call "
            f"({int(result.contact_predictions[r])} contact predictions)",
            realization=r, time=time, collisions=collisions)
    return result.state, result.collisions


def run(state: State, t: float, restitution: VelocityDependent,
        options: EventOptions | None = None) -> EventResult:
    """Advance like :func:`evolve` but report collapse in ``status`` instead of raising.

    Realizations stopped by the guard are returned streamed to the time of
    their last collision (``time_reached``); the others reach t.
    """
    require_x64()
    options = options if options is not None else EventOptions()
    if _engine(options) == "native":
        from . import native

        return native.run(state, t, restitution, options)
    t = checked_end_time(state, t, restitution)
    tolerance = 0.0 if options.elastic_tolerance is None else float(options.elastic_tolerance)
    guard = jnp.asarray([options.guard_window, options.max_contact_share,
                         options.max_collision_rate, tolerance, options.contact_rate_floor,
                         options.guard_patience], jnp.float64)
    stop = t - state.time
    x, v, reached, collisions, contacts, status = sharding.map_realizations(
        _kernel, (state.position, state.velocity, stop), (restitution, guard),
        static=dict(length=float(state.length), events_per_turn=int(options.events_per_turn),
                    tolerant=options.elastic_tolerance is not None,
                    portable=options.portable_math))
    time = jnp.where(status == OK, t, state.time + reached)
    return EventResult(State(x, v, time, state.length), collisions, contacts, status, time)


def checked_end_time(state: State, t, restitution) -> float:
    """``t`` as a float, after checking it is finite and no earlier than any
    realization's time, and that ``restitution`` is a restitution model."""
    if not isinstance(restitution, VelocityDependent):
        raise InputError(f"restitution must be a VelocityDependent; got {type(restitution).__name__}")
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise InputError(f"t must be a number; got {t!r}") from None
    start = np.asarray(state.time)
    if not math.isfinite(t) or np.any(t < start):
        raise InputError(f"t must be finite and >= state.time (max {start.max():.6g}); got {t}")
    return t


def _engine(options: EventOptions) -> str:
    if options.engine == "jax":
        return "jax"
    try:
        from . import native

        usable = native.available()
    except (ImportError, AttributeError):
        usable = False
    if options.engine == "native" and not usable:
        raise InputError("engine 'native' requested but granjax.native is not built or not available")
    return "native" if usable else "jax"


def _positive_int(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name} must be an integer >= 1; got {value!r}")


# ---------------------------------------------------------------- the kernel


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


def collide(vi, vj, restitution, tolerance=None, portable=True):
    """Post-collision velocities of the left particle i and the right one j."""
    r = coefficient(restitution, vi - vj) if portable else restitution(vi - vj)
    if tolerance is not None:
        r = jnp.where(1.0 - r < tolerance, 1.0, r)
    keep, give = (1.0 - r) / 2, (1.0 + r) / 2
    return vi * keep + vj * give, vj * keep + vi * give


def coefficient(restitution: VelocityDependent, v_rel):
    """r(v_rel) of ``restitution``, the same formula as its ``__call__``, with
    exp and log written in + - * / so every realization gets the same bits
    whatever the batch shape (XLA's exp and pow round differently in vector
    and scalar code, which chaos amplifies into realization-count-dependent
    results). Agrees with ``restitution(v_rel)`` to a few ulp."""
    if restitution.step:
        return restitution(v_rel)
    u = jnp.abs(v_rel)
    delta = restitution.delta
    ratio = u / jnp.where(delta > 0, delta, 1.0)
    power = _exp(restitution.sigma * _log(ratio))
    power = jnp.where((delta > 0) & (ratio > 0), power, jnp.where(delta > 0, 0.0, jnp.inf))
    return (1.0 - restitution.r0) * _exp(-power) + restitution.r0


_LN2_HI, _LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10


def _exp(x):
    """e^x for float64 x (0 below -745, inf above 709.8), ~1 ulp."""
    k = jnp.round(x * (1 / math.log(2)))
    k = jnp.clip(k, -1100.0, 1100.0)
    r = (x - k * _LN2_HI) - k * _LN2_LO
    total = jnp.full_like(r, 1 / math.factorial(13))
    for n in range(12, -1, -1):
        total = total * r + 1 / math.factorial(n)
    half = jnp.floor(k / 2)
    scaled = total * _pow2(half) * _pow2(k - half)
    return jnp.where(x < -745.2, 0.0, jnp.where(x > 709.78, jnp.inf, scaled))


def _pow2(k):
    """2^k for integer-valued float64 k in [-550, 550], exactly."""
    bits = (k.astype(jnp.int64) + 1023) << 52
    return jax.lax.bitcast_convert_type(jnp.clip(bits, 1, 2046 << 52), jnp.float64)


def _log(x):
    """Natural log for positive normal float64 x, ~1 ulp (XLA on CPU treats
    subnormals as zero; callers mask x <= 0)."""
    x = jnp.where(x > 0, x, 1.0)
    bits = jax.lax.bitcast_convert_type(x, jnp.int64)
    exponent = ((bits >> 52) & 0x7FF) - 1023
    mantissa = jax.lax.bitcast_convert_type((bits & ((1 << 52) - 1)) | (1023 << 52), jnp.float64)
    big = mantissa > math.sqrt(2)
    mantissa = jnp.where(big, mantissa / 2, mantissa)
    k = (exponent + big).astype(jnp.float64)
    s = (mantissa - 1) / (mantissa + 1)
    s2 = s * s
    series = jnp.zeros_like(s)
    for n in range(23, 0, -2):
        series = series * s2 + 1.0 / n
    return k * _LN2_HI + (k * _LN2_LO + 2 * s * series)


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


@functools.partial(jax.jit, static_argnames=("length", "events_per_turn", "tolerant", "portable"))
def _kernel(x, v, stop, restitution, guard, *, length, events_per_turn, tolerant, portable):
    """Event loop on (R, N) positions/velocities to relative times ``stop`` (R,).

    Returns positions, velocities, relative time reached, collisions, contact
    predictions and status, all per realization.
    """
    rows, n = x.shape
    window, max_share, max_rate, rate_floor, patience = guard[0], guard[1], guard[2], guard[4], guard[5]
    tolerance = guard[3] if tolerant else None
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
    # origin of k + 1 minus origin of k (pair k's offset; read only)
    particles = jnp.stack([x - origin, v, zero, offset], axis=-1).reshape(rows * n, 4)
    base = (jnp.arange(rows, dtype=index) * n)[:, None]
    pair_base = (jnp.arange(rows, dtype=index) * (values[0].shape[0] // rows))[:, None]
    neighbourhood = jnp.arange(-1, 3, dtype=index)
    counts = jnp.zeros(rows, jnp.int64)

    def event(carry):
        particles, values, collisions, contacts, clock, status = carry
        when, p = _next_event(values, fanouts, rows)
        p = p.astype(index)
        active = (when <= stop) & (status == OK)
        labels = (p[:, None] + neighbourhood) % n
        gathered = particles[base + labels]
        left, a, b, right = (gathered[:, k] for k in range(4))
        d = gathered[:, :3, 3]
        at_i = a[:, 0] + a[:, 1] * (when - a[:, 2])
        at_j = b[:, 0] + b[:, 1] * (when - b[:, 2])
        half_gap = (d[:, 1] + (at_j - at_i)) / 2
        vi, vj = collide(a[:, 1], b[:, 1], restitution, tolerance, portable)
        new_a = jnp.stack([at_i + half_gap, vi, when, d[:, 1]], -1)
        new_b = jnp.stack([at_j - half_gap, vj, when, d[:, 2]], -1)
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
        core, window_collisions, window_contacts, window_start, strikes = carry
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
        stalled = too_fast & (elapsed == 0)
        stop = full & (status == OK) & (stalled | (flagged & (strikes >= patience)))
        verdict = jnp.where(too_many_contacts & ~stalled, CONTACT_COLLAPSE, RATE_COLLAPSE)
        status = jnp.where(stop, verdict, status)
        core = particles, values, collisions, contacts, clock, status
        return (core, jnp.where(full, 0, window_collisions), jnp.where(full, 0, window_contacts),
                jnp.where(full, clock, window_start), strikes)

    def pending(carry):
        values, status = carry[0][1], carry[0][5]
        when = jnp.min(values[-1].reshape(rows, -1), axis=-1)
        return jnp.any((when <= stop) & (status == OK))

    status = jnp.full(rows, OK, jnp.int32)
    core = (particles, values, counts, jnp.sum(initial_contact, axis=1, dtype=jnp.int64),
            jnp.zeros(rows), status)
    core, *_ = jax.lax.while_loop(pending, turn, (core, counts, counts, jnp.zeros(rows), counts))
    particles, _, collisions, contacts, clock, status = core
    reached = jnp.where(status == OK, stop, clock)
    f, v, last = (particles[:, k].reshape(rows, n) for k in range(3))
    x = jax.lax.cummax(origin + (f + v * (reached[:, None] - last)), axis=1)
    x = jnp.minimum(x, x[:, :1] + length)
    return x, v, reached, collisions, contacts, status
