"""Event-driven sticky gas on a ring: slow (heapq, one merge at a time), obviously
correct, for the tests of :mod:`granjax.sticky`.

Clusters are runs of ring-consecutive particles. A cluster with first particle s
and mass m holds particles s, ..., s + m - 1 (mod N) and moves as
``X(t) = p + u (t - tau)`` in the unwrapped frame of particle s; its members past
the wrap sit at X - L. Ring neighbours meet when their gap closes; they merge
conserving mass and momentum. A merged cluster that ends at the position and
with the velocity of a neighbour (an exact tie) is one cluster with it, as a
State stores clusters. Predictions are invalidated lazily (versions).
"""

from __future__ import annotations

import heapq

import numpy as np


def evolve(x, v, length: float, dt: float):
    """Evolve one realization by ``dt``. ``x``: (N,) unwrapped ring coordinates as
    in :class:`granjax.state.State`, particles with the same position and velocity
    (wrap pair: ``x[N-1] == x[0] + L``) form a cluster.

    Returns ``(x, v, cluster, merges)``: positions in the frame of the input,
    velocities, each particle's cluster label (the label of the cluster's first
    particle in ring order) and the number of merges.
    """
    x = np.asarray(x, np.float64)
    v = np.asarray(v, np.float64)
    n = len(x)
    length = float(length)
    start, mass, p, u = [], [], [], []
    for i in range(n):
        if i > 0 and x[i] == x[i - 1] and v[i] == v[i - 1]:
            mass[-1] += 1
        else:
            start.append(i)
            mass.append(1)
            p.append(x[i])
            u.append(v[i])
    if len(start) > 1 and x[-1] == x[0] + length and v[-1] == v[0]:
        mass[-1] += mass[0]
        start, mass, p, u = start[1:], mass[1:], p[1:], u[1:]
    k = len(start)
    tau = [0.0] * k
    right = [(c + 1) % k for c in range(k)]
    left = [(c - 1) % k for c in range(k)]
    version = [0] * k
    alive = [True] * k
    clusters = k
    heap = []

    def position(c, t):
        return p[c] + u[c] * (t - tau[c])

    def predict(a, now):
        b = right[a]
        if a == b:
            return
        wrap = length if start[a] + mass[a] >= n else 0.0
        gap = position(b, now) + wrap - position(a, now)
        closing = u[a] - u[b]
        if closing <= 0:
            return
        meet = now + max(gap, 0.0) / closing
        if meet <= dt:
            heapq.heappush(heap, (meet, a, version[a], b, version[b]))

    def merge(a, now):
        """The right neighbour of ``a`` joins it at time ``now``."""
        nonlocal clusters
        b = right[a]
        xa = position(a, now)
        u[a] = (mass[a] * u[a] + mass[b] * u[b]) / (mass[a] + mass[b])
        p[a], tau[a] = xa, now
        mass[a] += mass[b]
        alive[b] = False
        version[a] += 1
        right[a] = right[b]
        left[right[a]] = a
        clusters -= 1

    def touching_and_comoving(a, now):
        """``a`` and its right neighbour are at one point with one velocity:
        one cluster, as a State stores it (shared position and velocity)."""
        b = right[a]
        wrap = length if start[a] + mass[a] >= n else 0.0
        return a != b and u[a] == u[b] and position(b, now) + wrap == position(a, now)

    for c in range(k):
        predict(c, 0.0)
    while heap:
        meet, a, va, b, vb = heapq.heappop(heap)
        if not (alive[a] and alive[b] and version[a] == va and version[b] == vb):
            continue
        merge(a, meet)
        while touching_and_comoving(a, meet):
            merge(a, meet)
        while touching_and_comoving(left[a], meet):
            a = left[a]
            merge(a, meet)
        predict(left[a], meet)
        predict(a, meet)

    out_x = np.empty(n)
    out_v = np.empty(n)
    cluster = np.empty(n, np.int64)
    for c in range(k):
        if not alive[c]:
            continue
        members = (start[c] + np.arange(mass[c])) % n
        out_x[members] = np.where(members < start[c], position(c, dt) - length, position(c, dt))
        out_v[members] = u[c]
        cluster[members] = start[c]
    return out_x, out_v, cluster, k - clusters
