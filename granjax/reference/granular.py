"""Reference granular engine: numpy and heapq, one event at a time, one realization.

Same physics and contact handling as the engines of :mod:`granjax.granular`, written for
reading, not speed: absolute positions and times, lazy free streaming, a heap of
(time, pair) entries with stale ones skipped, ties broken by pair index. A pair
closing at gap <= 0 collides at once; colliding particles are placed at their
midpoint; a pair that just collided cannot meet again until a neighbour
collides with one of them.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from ..restitution import (CollisionLaw, PythonFloats, Restitution, elementary_exp, elementary_log, power_steps,
                           raise_to)


def evolve(x, v, length, t, law, max_collisions=10**7, events=None, ties=None):
    """Advance one realization from time 0 to ``t``.

    x: (N,) sorted positions in [0, length); v: (N,) velocities;
    law: a :class:`granjax.restitution.CollisionLaw` (or a
    :class:`granjax.restitution.Restitution`: its exact law), evaluated
    here from its parameters with plain floats; under its TC time no particle
    has collided before time 0; events: None, or a list that
    gets (time, pair, contact) for each collision in order, contact: the pair
    was predicted at gap <= 0 (in contact to rounding); ties: which of the
    collisions due at one time comes first: None, the lower pair index (the
    engines' rule), or a sequence of N distinct numbers, the lowest first (a
    system whose result changes with them has simultaneous collisions whose
    outcome depends on their order).
    Returns (x, v, collisions) at t, x unwrapped (non-decreasing, as State).
    """
    x = np.array(x, np.float64)
    v = np.array(v, np.float64)
    n = len(x)
    if isinstance(law, Restitution):
        law = CollisionLaw(law)
    r_of = law_coefficient(law)
    tc_time = 0.0 if law.tc_time is None else float(law.tc_time)
    last = np.zeros(n)
    collided = np.full(n, -math.inf)
    due = np.full(n, math.inf)
    touching = np.zeros(n, bool)
    heap = []
    priority = np.arange(n) if ties is None else np.asarray(ties)
    if priority.shape != (n,) or len(set(priority.tolist())) != n:
        raise ValueError(f"ties must be None or {n} distinct numbers, one per pair; got {ties!r}")

    def position(k, time):
        return x[k] + v[k] * (time - last[k])

    def schedule(p):
        a, b = p, (p + 1) % n
        t0 = max(last[a], last[b])
        gap = position(b, t0) + (length if b == 0 else 0.0) - position(a, t0)
        closing = v[a] - v[b]
        touching[p] = gap <= 0
        due[p] = math.inf if closing <= 0 else (t0 if gap <= 0 else t0 + gap / closing)
        if due[p] < math.inf:
            heapq.heappush(heap, (due[p], priority[p], p))

    for p in range(n):
        schedule(p)
    collisions = 0
    while heap and heap[0][0] <= t:
        when, _, p = heapq.heappop(heap)
        if when != due[p]:
            continue
        if collisions == max_collisions:
            raise RuntimeError(f"more than {max_collisions} collisions before t = {t}")
        i, j = p, (p + 1) % n
        wrap = length if j == 0 else 0.0
        xi, xj = position(i, when), position(j, when) + wrap
        middle = 0.5 * (xi + xj)
        x[i], x[j] = middle, middle - wrap
        r = 1.0 if when - collided[i] < tc_time or when - collided[j] < tc_time else r_of(v[i] - v[j])
        collided[i] = collided[j] = when
        v[i], v[j] = v[i] * (1 - r) / 2 + v[j] * (1 + r) / 2, v[j] * (1 - r) / 2 + v[i] * (1 + r) / 2
        last[i] = last[j] = when
        collisions += 1
        if events is not None:
            events.append((when, p, bool(touching[p])))
        due[p] = math.inf
        schedule((p - 1) % n)
        schedule((p + 1) % n)
    return x + v * (t - last), v, collisions


def law_coefficient(law: CollisionLaw):
    """r(v_rel) of ``law`` without its TC time, with plain floats: r = 1 where
    1 - r < its elastic tolerance or |v_rel| < its elastic velocity."""
    restitution = coefficient(**law.restitution.describe())
    tolerance = -math.inf if law.elastic_tolerance is None else float(law.elastic_tolerance)
    floor = 0.0 if law.elastic_velocity is None else float(law.elastic_velocity)

    def r(v_rel):
        value = restitution(v_rel)
        if 1.0 - value < tolerance or abs(float(v_rel)) < floor:
            return 1.0
        return value

    return r


def coefficient(r0, delta, sigma):
    """r(v_rel) = (1 - r0) exp(-|v_rel / delta|^sigma) + r0 in float64 with the
    engines' arithmetic: the power by :func:`granjax.restitution.raise_to`, else
    e^(sigma ln s), and exp and ln by :func:`granjax.restitution.elementary_exp` and
    :func:`~granjax.restitution.elementary_log` on Python floats (no libm decides a bit)."""
    steps = power_steps(sigma)

    def r(v_rel):
        u = abs(float(v_rel))
        if math.isinf(sigma):
            return 1.0 if u < delta else r0
        if delta == 0 or u == math.inf:
            return r0
        s = u / delta
        if steps:
            power = raise_to(s, sigma, steps, math.sqrt)
        else:
            power = elementary_exp(sigma * elementary_log(s, PythonFloats), PythonFloats) if s > 0 else 0.0
        return float((1 - r0) * elementary_exp(-power, PythonFloats) + r0)

    return r
