"""The island ("ghost") engine for sigma = inf: the ordered loop's sorted (x, v)
multiset and collision counts to rounding, on a non-chaotic horizon, against the
native ordered engine and the reference; the same statistics over long runs;
the engine auto picks; the gases it refuses."""

import dataclasses
import json
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

import granjax
from granjax import GhostEngine, GranularGas, InputError, NativeEngine, granular
from granjax.granular import native
from granjax.reference import granular as reference
from granjax.restitution import CollisionLaw
from test_native import run_c_program
from test_properties import rotated

pytestmark = pytest.mark.skipif(not native.available(),
                                reason=f"native engine unavailable: {native.unavailable_reason()}")

INF = math.inf


def step(delta=0.004, r0=0.5):
    return granjax.velocity_dependent(r0, delta, INF)


def multiset(state):
    """(x mod L, v) of each realization, sorted: what every box observable reads."""
    x = np.mod(np.asarray(state.position), state.length)
    v = np.asarray(state.velocity)
    order = np.lexsort((v, x), axis=-1)
    return np.take_along_axis(x, order, -1), np.take_along_axis(v, order, -1)


def assert_same_multiset(a, b, atol=1e-9):
    (xa, va), (xb, vb) = multiset(a), multiset(b)
    np.testing.assert_allclose(xa, xb, rtol=0, atol=atol)
    np.testing.assert_allclose(va, vb, rtol=0, atol=atol)


def evolve(engine, state, t, restitution):
    return GranularGas(restitution, engine=engine).evolve(state, t)


@pytest.mark.parametrize("delta", [0.004, 0.05])
def test_islands_from_the_start_match_the_ordered_engine_and_the_reference(delta):
    state = granjax.initial_state(3, 200, 200.0, 3)
    ghost, ghost_collisions = evolve(GhostEngine(switch=False), state, 20.0, step(delta))
    ordered, ordered_collisions = evolve(NativeEngine(), state, 20.0, step(delta))
    np.testing.assert_array_equal(ghost_collisions, ordered_collisions)
    assert_same_multiset(ghost, ordered)
    for r in range(state.realizations):
        x, v, collisions = reference.evolve(np.asarray(state.position[r]), np.asarray(state.velocity[r]),
                                            200.0, 20.0, step(delta))
        assert collisions == int(ghost_collisions[r])
        row = granjax.State(ghost.position[r:r + 1], ghost.velocity[r:r + 1], ghost.time[r:r + 1], 200.0)
        assert_same_multiset(row, granjax.State(x[None], v[None], ghost.time[r:r + 1], 200.0))


def test_clustered_state_with_large_islands():
    """From a clustered state (islands of tens of particles that merge, split and
    cross the ring's wrap) the engines agree over a further stretch."""
    warm, _ = evolve(NativeEngine(), granjax.initial_state(5, 500, 500.0, 2), 200.0, step())
    ghost, ghost_collisions = evolve(GhostEngine(switch=False), warm, 215.0, step())
    ordered, ordered_collisions = evolve(NativeEngine(), warm, 215.0, step())
    np.testing.assert_array_equal(ghost_collisions, ordered_collisions)
    assert int(np.sum(ghost_collisions)) > 5_000
    assert_same_multiset(ghost, ordered)
    # so every observable is the same
    ours, theirs = granjax.measure(ghost, "all", 500), granjax.measure(ordered, "all", 500)
    for name in ours:
        np.testing.assert_allclose(ours[name], theirs[name], rtol=1e-7, atol=1e-9, err_msg=name)
    # ring order is kept: unwrapped positions non-decreasing, within one length
    x = np.asarray(ghost.position)
    assert np.all(np.diff(x, axis=1) >= 0) and np.all(x[:, -1] <= x[:, 0] + ghost.length)


@pytest.mark.parametrize("spread", [0.5, 3.0])
def test_one_or_few_islands_around_the_whole_ring(spread):
    """Velocities within delta of each other: one island (spread 0.5 delta) or a
    few, whose ends meet across the wrap."""
    rng = np.random.default_rng(0)
    n, length, delta = 40, 10.0, 0.01
    x = np.sort(rng.uniform(0, length, (2, n)), axis=1)
    v = rng.uniform(0, spread * delta, (2, n))
    state = granjax.state_from_arrays(x, v - v.mean(axis=1, keepdims=True), length)
    ghost, ghost_collisions = evolve(GhostEngine(switch=False), state, 3000.0, step(delta))
    ordered, ordered_collisions = evolve(NativeEngine(), state, 3000.0, step(delta))
    np.testing.assert_array_equal(ghost_collisions, ordered_collisions)
    assert int(np.sum(ghost_collisions)) > 300
    assert_same_multiset(ghost, ordered)


def mean_island_size(velocity, delta=0.004):
    """Particle-weighted mean size of the greedy islands of each row (the switch's measure)."""
    sizes = []
    for row in np.asarray(velocity):
        weighted, start = 0, 0
        while start < len(row):
            end = start + 1
            while end < len(row) and np.ptp(row[start:end + 1]) < delta:
                end += 1
            weighted, start = weighted + (end - start) ** 2, end
        sizes.append(weighted / len(row))
    return np.array(sizes)


def test_the_switch_takes_over_at_the_first_check_where_islands_pay():
    """From t = 40 the switch checks the islands at 40, 41, 43, 47, 55, 71, 103,
    167 (intervals 1, 2, 4, ...) and hands over at the first check where their
    particle-weighted mean size reaches 24, read from the ordered engine's
    states at those times; the engine's own islands_from says when it did, and
    its result is the ordered engine over those intervals followed by islands,
    bit for bit (not the ordered engine to t = 200: a triple meeting decided by
    rounding parts them)."""
    state, _ = evolve(NativeEngine(), granjax.initial_state(2, 400, 400.0, 2), 40.0, step())
    checks, expected, at = (40.0, 41.0, 43.0, 47.0, 55.0, 71.0, 103.0, 167.0), np.full(2, INF), state
    for when in checks:
        at = at if when == at.time[0] else evolve(NativeEngine(), at, when, step())[0]
        expected = np.where(np.isinf(expected) & (mean_island_size(at.velocity) >= 24), when, expected)
    assert expected[0] > 40 and expected[1] == 71  # both take the ordered loop first, and both switch
    result = granular.evolve_result(GranularGas(step(), engine=GhostEngine()), state, 200.0)
    np.testing.assert_array_equal(result.islands_from, expected)
    # the switching run is the ordered loop over those intervals, then islands from that state, bit for bit
    for r, switch in enumerate(expected):
        row = granjax.State(state.position[r:r + 1], state.velocity[r:r + 1], state.time[r:r + 1], state.length)
        collisions = 0
        for begin, end in zip(checks, checks[1:]):
            if begin < switch:
                row, counted = evolve(NativeEngine(), row, end, step())
                collisions += int(counted[0])
        row, counted = evolve(GhostEngine(switch=False), row, 200.0, step())
        assert collisions + int(counted[0]) == int(result.collisions[r])
        np.testing.assert_array_equal(row.position[0], result.state.position[r])
        np.testing.assert_array_equal(row.velocity[0], result.state.velocity[r])
    ordered = granular.evolve_result(GranularGas(step(), engine=NativeEngine()), state, 200.0)
    np.testing.assert_array_equal(ordered.islands_from, INF)
    from_the_start = granular.evolve_result(GranularGas(step(), engine=GhostEngine(switch=False)), state, 200.0)
    np.testing.assert_array_equal(from_the_start.islands_from, 40.0)
    never = granular.evolve_result(GranularGas(step(), engine=GhostEngine()), state, 70.0)  # before either switch
    np.testing.assert_array_equal(never.islands_from, INF)


def test_a_users_guard_acts_on_the_ordered_loop_and_not_on_islands():
    """A guard that flags every window (rate floor 0.01 per particle and unit
    time, far below the gas's) stops the ordered loop as it stops the ordered
    engine; where its patience runs out only after the switch (realization 1
    switches at t = 71, test above), the island loop takes over first and the
    run reaches t: below T every collision is elastic, so there is nothing to
    guard against. A stop in a later interval of the ordered loop is at the time and
    count of the ordered engine called over the same intervals."""
    from granjax import CollapseGuard, Status

    state, _ = evolve(NativeEngine(), granjax.initial_state(2, 400, 400.0, 2), 40.0, step())
    before_switch = granular.evolve_result(GranularGas(step(), engine=NativeEngine()), state, 71.0)
    windows = int(before_switch.collisions[1]) // 100 + 5  # the patience runs out after t = 71 in realization 1
    # patience 300: each call of the ordered loop starts its windows afresh, and only the
    # interval 55 -> 71 holds 300 windows (5e4 collisions, the earlier ones at most 2.5e4):
    # the switching engine stops where the ordered engine called over the same intervals does
    later = CollapseGuard(window=100, max_collision_rate=0.01, patience=300, max_contact_share=INF,
                          stall_patience=INF)
    intervals, split = state, None
    for t in (41.0, 43.0, 47.0, 55.0, 71.0):
        step_result = granular.evolve_result(GranularGas(step(), engine=NativeEngine(), guard=later), intervals, t)
        assert step_result.ok or t == 71.0
        split = step_result if split is None else dataclasses.replace(
            step_result, collisions=split.collisions + step_result.collisions)
        intervals = step_result.state
    ghost = granular.evolve_result(GranularGas(step(), engine=GhostEngine(), guard=later), state, 200.0)
    np.testing.assert_array_equal(split.status, Status.RATE_COLLAPSE)
    for name in ("status", "collisions", "time_reached"):
        np.testing.assert_array_equal(getattr(ghost, name), getattr(split, name))
    assert np.all((np.asarray(ghost.time_reached) > 55.0) & (np.asarray(ghost.time_reached) < 71.0))
    for patience, engine_stops in ((2, True), (windows, False)):
        guard = CollapseGuard(window=100, max_collision_rate=0.01, patience=patience, max_contact_share=INF,
                              stall_patience=INF)
        ghost = granular.evolve_result(GranularGas(step(), engine=GhostEngine(), guard=guard), state, 200.0)
        ordered = granular.evolve_result(GranularGas(step(), engine=NativeEngine(), guard=guard), state, 200.0)
        assert int(ordered.status[1]) == Status.RATE_COLLAPSE
        if engine_stops:
            for name in ("status", "collisions", "time_reached"):
                np.testing.assert_array_equal(getattr(ghost, name), getattr(ordered, name))
        else:
            assert float(ordered.time_reached[1]) > 71.0 and int(ghost.status[1]) == Status.OK
            assert float(ghost.islands_from[1]) == 71.0 and float(ghost.time_reached[1]) == 200.0
        islands = granular.evolve_result(GranularGas(step(), engine=GhostEngine(switch=False), guard=guard),
                                         state, 200.0)
        np.testing.assert_array_equal(islands.status, Status.OK)


def test_same_statistics_over_long_runs_paired_on_the_same_initial_states():
    """Past the chaotic horizon a realization of the two engines parts, the
    ensemble does not: the paired differences (ghost - ordered, same initial
    state) of <rho^2> and of the kinetic energy at t = 1000 have a mean within 3
    standard errors of their own spread. Every realization switches to islands
    and at least 6 of the 8 pairs' <rho^2> have parted (at N = 1000 most pairs
    have not), so the spread is measured, not zero."""
    from granjax import observables
    from granjax.state import kinetic_energy

    state = granjax.initial_state(11, 2000, 2000.0, 8)
    results = {name: granular.evolve_result(GranularGas(step(), engine=engine), state, 1000.0)
               for name, engine in (("ghost", GhostEngine()), ("ordered", NativeEngine()))}
    assert np.all(np.asarray(results["ghost"].islands_from) < 1000.0)
    rho2 = lambda s: observables.measure(s, ("rho2",), 2000)["rho2"]
    differences = {measure: np.asarray(measure(results["ghost"].state)) - np.asarray(measure(results["ordered"].state))
                   for measure in (rho2, kinetic_energy)}
    assert np.count_nonzero(differences[rho2]) >= 6
    for difference in differences.values():
        assert abs(difference.mean()) < 3 * difference.std(ddof=1) / math.sqrt(len(difference))


def test_auto_runs_the_ghost_engine_where_it_can():
    assert granular.resolve(granjax.AutoEngine(), GranularGas(step())) == GhostEngine()
    assert granular.resolve(granjax.AutoEngine(), GranularGas(step(), elastic_velocity=0.01)) == GhostEngine()
    assert granular.resolve(granjax.AutoEngine(), GranularGas(granjax.velocity_dependent(0.5, 0.004, 3.0))) \
        == NativeEngine()
    # islands are exact at finite sigma with an elastic velocity, but their switch size is measured at sigma = inf
    assert granular.resolve(granjax.AutoEngine(), GranularGas(granjax.velocity_dependent(0.5, 0.004, 3.0),
                                                               elastic_velocity=4e-5)) == NativeEngine()
    assert granular.resolve(granjax.AutoEngine()) == NativeEngine()
    assert GranularGas(step()).provenance() == dict(engine_used="ghost", threads=0, ghost_switch=1,
                                                    kernel=native._build.source_digest())


@pytest.mark.parametrize("gas, message", [
    (GranularGas(granjax.velocity_dependent(0.5, 0.004, 3.0)), "exactly 1 below no relative speed"),
    (GranularGas(granjax.constant(0.5)), "exactly 1 below no relative speed"),
    (GranularGas(step(), tc_time=0.1), "tc_time must be None"),
])
def test_gases_it_cannot_run_are_refused(gas, message):
    state = granjax.initial_state(0, 50, 50.0, 1)
    with pytest.raises(InputError, match=message):
        GranularGas(gas.restitution, gas.elastic_tolerance, GhostEngine(), elastic_velocity=gas.elastic_velocity,
                    tc_time=gas.tc_time).evolve(state, 1.0)
    assert granular.resolve(granjax.AutoEngine(), gas) == NativeEngine()


DYADIC_VE = 2.0**-7  # 0.0078125: v_rel = v_e exactly in binary
THRESHOLD_GASES = [
    pytest.param(granjax.velocity_dependent(0.5, 0.05, 3.0), dict(elastic_velocity=DYADIC_VE), id="sigma 3, v_e"),
    pytest.param(granjax.velocity_dependent(0.1, 0.05, 0.2), dict(elastic_velocity=DYADIC_VE), id="sigma 1/5, v_e"),
    pytest.param(granjax.velocity_dependent(0.9, 0.05, 0.25), dict(elastic_velocity=DYADIC_VE),
                 id="sigma 1/4, r0 0.9, v_e"),
    pytest.param(granjax.velocity_dependent(0.0, 0.05, 0.5), dict(elastic_velocity=DYADIC_VE), id="sigma 1/2, r0 0"),
    pytest.param(granjax.velocity_dependent(0.5, 0.01, INF), dict(elastic_velocity=4 * DYADIC_VE),
                 id="step, v_e above delta"),
    pytest.param(granjax.velocity_dependent(0.3, 0.05, 3.0), dict(elastic_tolerance=1e-3), id="sigma 3, tolerance"),
    pytest.param(granjax.velocity_dependent(0.5, 0.05, 1.0), dict(elastic_tolerance=1e-4, elastic_velocity=1e-3),
                 id="sigma 1, both"),
    pytest.param(granjax.velocity_dependent(0.5, 0.01, INF), dict(elastic_tolerance=0.6), id="every collision elastic"),
]


@pytest.mark.parametrize("restitution, departures", THRESHOLD_GASES)
def test_islands_of_every_elastic_threshold_match_the_ordered_engine(restitution, departures):
    """Velocities spread over a few T on a small ring: islands that merge, split and
    meet across the wrap, boundary collisions at every r(v_rel) of the law; the
    ordered loop's collisions and (x, v) multiset, and the reference's counts."""
    rng = np.random.default_rng(7)
    n, length = 40, 10.0
    law = granjax.restitution.CollisionLaw.of(restitution, **departures)
    spread = min(law.elastic_below, 1.0)
    x = np.sort(rng.uniform(0, length, (3, n)), axis=1)
    v = rng.uniform(0, 10 * spread, (3, n))
    state = granjax.state_from_arrays(x, v - v.mean(axis=1, keepdims=True), length)
    gas = lambda engine: GranularGas(restitution, engine=engine, **departures)
    ghost, ghost_collisions = gas(GhostEngine(switch=False)).evolve(state, 400.0)
    ordered, ordered_collisions = gas(NativeEngine()).evolve(state, 400.0)
    np.testing.assert_array_equal(ghost_collisions, ordered_collisions)
    assert int(np.min(ghost_collisions)) > 50
    assert_same_multiset(ghost, ordered)
    x_ref, v_ref, collisions = reference.evolve(x[0], np.asarray(state.velocity[0]), length, 400.0, law)
    assert collisions == int(ghost_collisions[0])
    assert_same_multiset(granjax.State(ghost.position[:1], ghost.velocity[:1], ghost.time[:1], length),
                         granjax.State(x_ref[None], v_ref[None], ghost.time[:1], length))


@pytest.mark.parametrize("offset", [0.0, 2.0**-30, -(2.0**-30)])
def test_a_pair_exactly_the_elastic_velocity_apart_is_inelastic(offset):
    """|v_rel| = v_e (dyadic, exact) is not below v_e: the pair are two islands and
    collide with r(v_e) < 1; a hair below, one island (elastic); a hair above, two."""
    restitution = granjax.velocity_dependent(0.5, 0.05, 3.0)
    v_rel = DYADIC_VE + offset
    # they meet at t = 0.5 / v_rel = 64 (at offset 0)
    state = granjax.state_from_arrays(np.array([[0.0, 0.5, 5.0]]), np.array([[v_rel / 2, -v_rel / 2, 0.0]]), 10.0)
    runs = {}
    for engine in (GhostEngine(switch=False), NativeEngine()):
        runs[engine.name] = GranularGas(restitution, engine=engine, elastic_velocity=DYADIC_VE).evolve(state, 100.0)
    (ghost, ghost_collisions), (ordered, ordered_collisions) = runs["ghost"], runs["native"]
    np.testing.assert_array_equal(ghost_collisions, ordered_collisions)
    assert_same_multiset(ghost, ordered, atol=1e-12)
    if offset < 0:
        np.testing.assert_array_equal(np.sort(np.asarray(ghost.velocity[0])), [-v_rel / 2, 0.0, v_rel / 2])
    else:
        assert np.ptp(np.asarray(ghost.velocity[0])) < v_rel  # the inelastic collision slowed them down


C_ELASTIC_BELOW = r"""
#include <stdio.h>
#include "island_core.h"
int main(void) {
    /* r0, delta, sigma, step, tolerance, v_e, tc */
    const gj_law laws[4] = {{0.5, 0.05, 3.0, 0, 1e-3, 0.0, 0.0}, {0.1, 0.05, 0.2, 0, 1e-6, 1e-9, 0.0},
                            {0.5, 0.01, 1.0, 1, 0.0, 0.03, 0.0}, {0.5, 0.01, 1.0, 1, 0.6, 0.0, 0.0}};
    int i;
    for (i = 0; i < 4; ++i) {
        const double t = ig_elastic_below(&laws[i]), s = gj_saturation(&laws[i]);
        const int steps = gj_power_steps(laws[i].sigma);
        printf("%.17g %.17g %.17g\n", t, gj_coefficient(&laws[i], s, steps, nextafter(t, 0.0)),
               isinf(t) ? 1.0 : gj_coefficient(&laws[i], s, steps, t * (1 + 1e-6)));
    }
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_the_kernels_elastic_speed_is_the_laws_and_r_is_1_below_it(tmp_path):
    words = [float(word) for word in run_c_program(tmp_path, C_ELASTIC_BELOW)]
    laws = [granjax.restitution.CollisionLaw.of(granjax.velocity_dependent(0.5, 0.05, 3.0), elastic_tolerance=1e-3),
            granjax.restitution.CollisionLaw.of(granjax.velocity_dependent(0.1, 0.05, 0.2), elastic_tolerance=1e-6,
                                                elastic_velocity=1e-9),
            granjax.restitution.CollisionLaw.of(step(0.01), elastic_velocity=0.03),
            granjax.restitution.CollisionLaw.of(step(0.01), elastic_tolerance=0.6)]
    for (below, just_below, just_above), law in zip(np.reshape(words, (4, 3)), laws):
        assert below == pytest.approx(law.elastic_below, rel=1e-8) and just_below == 1.0
        if math.isfinite(below):
            assert just_above < 1.0
    assert words[6] == 0.03 and math.isinf(words[9])
    # the tolerance's speed: where (1 - r0)(1 - exp(-(u/delta)^3)) = 1e-3
    assert laws[0].elastic_below == pytest.approx(0.05 * (-math.log(1 - 1e-3 / 0.5)) ** (1 / 3), rel=1e-12)
    assert granjax.restitution.CollisionLaw.of(granjax.velocity_dependent(0.5, 0.05, 3.0)).elastic_below == 0.0


C_NO_MEMORY = r"""
#include <stdio.h>
#include "island_core.h"
int main(void) {
    double x[2] = {0.0, 1.0}, v[2] = {1.0, -1.0};
    const gj_law law = {0.5, 0.004, 1.0, 1, 0.0, 0.0, 0.0};
    /* islands for 2^46 particles exceed any address space; 2^62 overflows size_t */
    gj_result huge = ig_evolve((int64_t)1 << 46, 10.0, x, v, 1.0, &law);
    gj_result overflow = ig_evolve((int64_t)1 << 62, 10.0, x, v, 1.0, &law);
    gj_result fine = ig_evolve(2, 10.0, x, v, 1.0, &law);
    printf("%d %d %d %lld %.17g %zu %zu\n", huge.status, overflow.status, fine.status, (long long)fine.collisions, x[0],
           sizeof(ig_island), sizeof(it_node));
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_islands_that_cannot_be_allocated_are_no_memory_not_a_crash(tmp_path):
    huge, overflow, fine, collisions, x0, island_bytes, node_bytes = run_c_program(tmp_path, C_NO_MEMORY)
    assert int(huge) == int(overflow) == granjax.Status.NO_MEMORY and int(fine) == granjax.Status.OK
    assert int(collisions) == 1 and float(x0) != 0.0  # the small call ran; the refused ones left x alone
    # the memory estimate counts what a lone ghost's island holds: its record, member arrays of
    # capacity 4, a tournament of 2 leaves (4 nodes) and a rank counter of 16 entries
    from granjax import resources
    assert native.GHOST_BYTES_PER_PARTICLE == int(island_bytes) + 96 + 4 * int(node_bytes) + 16 * 8 + 56
    run = resources.describe_run(GranularGas(step(), engine=GhostEngine(threads=2)), 1000, 4)
    assert resources.estimate(run)["engine work space"] == 2 * (native.GHOST_BYTES_PER_PARTICLE * 1000 + 128)


# ------------------------------------------------------------ ties between co-members


def well_posed_reference(x, v, length, t, restitution):
    """The reference's (x, v, collisions) at t, or the example is skipped where
    the sequential picture itself does not fix the result: collisions due at
    one instant whose order changes it (the reference under other tie
    priorities disagrees), a contact of four or more particles at one instant
    (the order of its inelastic collisions is no physics), or where rounding
    decides (two pairs arriving within rounding of each other, or a collision
    within rounding of t; a count that changes when the ring's origin moves)."""
    n, rng = len(x), np.random.default_rng(0)
    found = reference.evolve(x, v, length, t, restitution, events=(events := []))
    for ties in (np.arange(n)[::-1], rng.permutation(n), rng.permutation(n)):
        other = reference.evolve(x, v, length, t, restitution, ties=ties)
        assume(other[2] == found[2] and same_points(other[0], other[1], found[0], found[1], length))
    for near in (t * (1 - 1e-12), t * (1 + 1e-12)):  # a collision due within rounding of t
        assume(reference.evolve(x, v, length, near, restitution)[2] == found[2])
    moved = reference.evolve(*rotated(x, v, length, 0.3819660112501051 * length), length, t, restitution)
    assume(moved[2] == found[2])  # a near tie that the rounding of absolute positions decides
    instants = np.array([when for when, _, _ in events])
    for when in np.unique(instants):
        group = [(pair, contact) for at, pair, contact in events if abs(at - when) <= 1e-9 * max(1.0, when)]
        pairs = {pair for pair, _ in group}
        assume(len(pairs | {(pair + 1) % n for pair in pairs}) < 4)
        # two arrivals (not contacts that a collision just made) within rounding: rounding orders them
        assume(sum(not contact for _, contact in group) < 2)
    return found


def same_points(x, v, other_x, other_v, length, atol=1e-9):
    """Whether the (x mod L, v) multisets agree to ``atol`` (times L for x),
    matched one by one: coincident particles may come in either order and
    a particle at 0 is one just below L."""
    unmatched = list(zip(np.asarray(other_x, float), np.asarray(other_v, float)))
    for position, velocity in zip(np.asarray(x, float), np.asarray(v, float)):
        distance = [max(abs((position - y + length / 2) % length - length / 2) / length, abs(velocity - u))
                    for y, u in unmatched]
        if not distance or min(distance) > atol:
            return False
        unmatched.pop(int(np.argmin(distance)))
    return not unmatched


@st.composite
def tied_step_systems(draw):
    """(x, v, L, t, restitution) at sigma = inf with ties between co-members:
    exact copies (coincident comoving particles), bundles at one point whose
    velocities differ by less than delta (elastic crossings at t = 0),
    particles at 0 and just below L (the wrap), velocities on a grid of
    delta / 4 (boundary collisions at |v_rel| = delta exactly); r0 = 0,
    where inelastic collisions make comoving pairs, and r0 in [0.01, 1)."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n, length = draw(st.integers(2, 9)), draw(st.sampled_from([1.0, 10.0, 1e3]))
    delta = draw(st.sampled_from([0.1, 0.5, 1.0]))
    x = rng.uniform(0.0, length, n)
    v = rng.integers(-8, 9, n) * (delta / 4) if draw(st.booleans()) else rng.standard_normal(n)
    if draw(st.booleans()):
        x[0], x[-1] = 0.0, length * (1 - 1e-6)  # closer, rounding would decide the first collision
    copies = rng.random(n) < draw(st.sampled_from([0.2, 0.5, 1.0]))
    bundle = rng.uniform(-0.4, 0.4, n) * delta * draw(st.sampled_from([0.0, 1.0]))
    x, v = np.concatenate([x, x[copies]]), np.concatenate([v, v[copies] + bundle[copies]])
    order = np.argsort(x, kind="stable")
    # 0 < r0 << 1 leaves pairs whose velocities differ by rounding: whether they cross is rounding's call
    r0 = draw(st.sampled_from([0.0, 0.25, 0.5]) | st.floats(0.01, 0.999))
    t = draw(st.sampled_from([0.5, 2.0, 5.0])) * (length / len(x)) / float(np.abs(v).max() or 1.0)
    return x[order], v[order], length, t, granjax.velocity_dependent(r0, delta, INF)


@given(system=tied_step_systems())
def test_ties_between_co_members_are_ordered_as_the_ordered_engine_orders_them(system):
    """Islands from the start against the reference wherever the sequential
    picture fixes the result: the same collisions, (x mod L, v) multisets to
    rounding, and the ordered engine's counts."""
    x, v, length, t, restitution = system
    x_ref, v_ref, count = well_posed_reference(x, v, length, t, restitution)
    start = granjax.state_from_arrays(x, v, length)
    ghost = granular.evolve_result(GranularGas(restitution, engine=GhostEngine(switch=False, threads=1)), start, t)
    assert int(ghost.collisions[0]) == count
    assert same_points(ghost.state.position[0], ghost.state.velocity[0], x_ref, v_ref, length)


@st.composite
def tied_threshold_systems(draw):
    """(x, v, L, t, law) of :func:`tied_step_systems` under a law elastic below the
    drawn delta, T, by other means: an elastic velocity T at sigma 3, 1, 1/2 or 1/5
    (the law's delta 2 T; velocities on the grid of T / 4 meet |v_rel| = T exactly),
    an elastic velocity T above the step's delta T / 2, or an elastic tolerance at
    sigma 3 (the law's delta 2 T)."""
    x, v, length, t, step_law = draw(tied_step_systems())
    threshold, r0 = float(step_law.delta), float(step_law.r0)
    kind = draw(st.sampled_from(["elastic velocity", "above the step", "tolerance"]))
    if kind == "elastic velocity":
        sigma = draw(st.sampled_from([3.0, 1.0, 0.5, 0.2]))
        law = CollisionLaw.of(granjax.velocity_dependent(r0, 2 * threshold, sigma), elastic_velocity=threshold)
    elif kind == "above the step":
        law = CollisionLaw.of(granjax.velocity_dependent(r0, threshold / 2, INF), elastic_velocity=threshold)
    else:
        law = CollisionLaw.of(granjax.velocity_dependent(r0, 2 * threshold, 3.0),
                              elastic_tolerance=draw(st.sampled_from([1e-3, 0.05])) * (1 - r0))
    return x, v, length, t, law


@given(system=tied_threshold_systems())
def test_islands_of_every_threshold_on_tied_systems_match_the_reference(system):
    """The island loop under elastic velocities and tolerances at finite sigma (and
    above the step) against the reference wherever the sequential picture fixes the
    result: the same collisions and (x mod L, v) multisets to rounding."""
    x, v, length, t, law = system
    x_ref, v_ref, count = well_posed_reference(x, v, length, t, law)
    start = granjax.state_from_arrays(x, v, length)
    gas = GranularGas(law.restitution, engine=GhostEngine(switch=False, threads=1),
                      elastic_velocity=law.elastic_velocity, elastic_tolerance=law.elastic_tolerance)
    ghost = granular.evolve_result(gas, start, t)
    assert int(ghost.collisions[0]) == count
    assert same_points(ghost.state.position[0], ghost.state.velocity[0], x_ref, v_ref, length)


def test_coincident_comoving_particles_do_not_cross():
    """x = (0, 0, 2), v = (1, 1, 0), delta 0.5: the front one of the comoving
    pair hits the third at t = 2 (r0: v -> 0.25, 0.75), the one behind it then
    hits it at once (|v_rel| 0.75: 0.4375, 0.8125), and those two part:
    3 collisions to t = 3, none between the comoving pair before t = 2."""
    start = granjax.state_from_arrays([0.0, 0.0, 2.0], [1.0, 1.0, 0.0], 100.0)
    for t, collisions, velocities in ((1.5, 0, [0.0, 1.0, 1.0]), (3.0, 3, [0.4375, 0.75, 0.8125])):
        end, count = evolve(GhostEngine(switch=False), start, t, step(0.5))
        assert int(count[0]) == collisions
        np.testing.assert_array_equal(np.sort(np.asarray(end.velocity[0])), velocities)


@pytest.mark.parametrize("x, v", [([0.0, 0.0, 0.1, 2.0], [1.0, 1.0, 0.8, 0.0]),
                                  ([0.0, 0.0, 98.0, 99.9], [-1.0, -1.0, 0.0, -0.8])], ids=["lead", "trail"])
def test_copies_that_overtake_together_hand_the_end_to_the_outer_one(x, v):
    """Two copies (x 0, v 1) overtake the island's slower lead (x 0.1, v 0.8) at
    t = 0.5 at one instant; the front copy (the higher rank) is the lead that
    then hits the slow particle at x = 2 (inelastic). Were the copy behind it
    the lead, leaving it would count a crossing of the two copies. The mirror
    image hands over the trailing end, across the wrap."""
    start = granjax.state_from_arrays(x, v, 100.0)
    x_ref, v_ref, count = reference.evolve(np.array(x), np.array(v), 100.0, 3.0, step(0.5))
    assert count > 2  # the two crossings at t = 0.5, then the cascade at x = 2
    end, collisions = evolve(GhostEngine(switch=False), start, 3.0, step(0.5))
    assert int(collisions[0]) == count
    assert same_points(end.position[0], end.velocity[0], x_ref, v_ref, 100.0)


def test_a_pair_stuck_across_the_wrap_never_crosses():
    """Two particles meet across the wrap at r0 = 0 and move on together: one
    collision. Their ghosts join one island with one of them shifted by L,
    which splits the pair by rounding here; the pair is comoving, so its order
    is its ranks', and the final sort counts no crossing."""
    x, v, length, t = [0.5677739835398896, 2.8624803553910176], [-1.2528835532097835, 1.316329268797793], 3.1, 4.25
    start = granjax.state_from_arrays(x, v, length)
    end, collisions = evolve(GhostEngine(switch=False), start, t, step(0.1, r0=0.0))
    assert int(collisions[0]) == 1 == reference.evolve(np.array(x), np.array(v), length, t, step(0.1, r0=0.0))[2]
    np.testing.assert_array_equal(np.asarray(end.velocity[0]), [(v[0] + v[1]) / 2] * 2)


@pytest.mark.parametrize("x, v, t, collisions", [
    ([0.0, 1.0], [0.5, -0.5], 1.0, 1),                  # a pair that meets exactly at the end time
    ([0.0, 1.0, 2.0], [0.5, 0.0, -0.5], 2.0, 3),        # three ghosts at one point at the end time
    ([0.0, 1.0, 9.0], [0.5, -0.5, 0.25], 1.0, 1),       # the same pair beside a ghost that is not there
    ([9.0, 9.5], [0.25, -0.25], 1.0, 1),                 # a pair meeting at x = 9.75, near the wrap
], ids=["pair", "three", "beside", "near the wrap"])
def test_ghosts_that_meet_at_the_end_time_have_crossed(x, v, t, collisions):
    """Inside one island (|v_rel| < delta = 2, elastic) ghosts that meet exactly
    at the end time have collided there, as the reference processes a collision
    at time t: the final order puts the faster ghost ahead at a tie, so the
    crossing is counted (dyadic numbers: the meeting is exact)."""
    start = granjax.state_from_arrays(x, v, 10.0)
    expected = reference.evolve(np.array(x), np.array(v), 10.0, t, step(2.0))[2]
    assert expected == collisions
    for engine in (GhostEngine(switch=False), NativeEngine()):
        end, count = evolve(engine, start, t, step(2.0))
        assert int(count[0]) == collisions, engine


C_ISLAND_SIZE = r"""
#include <stdio.h>
#include "island_core.h"
int main(void) {
    /* delta 0.5: greedy islands {0, 0.25} (0.5 spans delta: a new island), {0.5}, {2, 2}, {5} */
    double v[6] = {0.0, 0.25, 0.5, 2.0, 2.0, 5.0}, same[4] = {1.0, 1.0, 1.0, 1.0};
    printf("%.17g %.17g %.17g\n", ig_mean_island_size(6, v, 0.5), ig_mean_island_size(4, same, 0.5),
           ig_mean_island_size(6, v, 100.0));
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_the_switch_reads_the_particle_weighted_mean_size_of_the_greedy_islands(tmp_path):
    """The measure the switch compares with its threshold: sum of size^2 over N,
    islands spanning less than delta (a span equal to delta starts a new one)."""
    mixed, one, everything = (float(word) for word in run_c_program(tmp_path, C_ISLAND_SIZE))
    assert mixed == (4 + 1 + 4 + 1) / 6 and one == 4.0 and everything == 6.0


C_INVARIANTS = r"""
#define IG_CHECK
#include "island_core.h"
#include <stdio.h>

static uint64_t seed = 88172645463325252ull;
static double uniform(void) { /* xorshift64, [0, 1) */
    seed ^= seed << 13, seed ^= seed >> 7, seed ^= seed << 17;
    return (double)(seed >> 11) * 0x1.0p-53;
}
static double normal(void) { return sqrt(-2.0 * log(1.0 - uniform())) * cos(6.283185307179586 * uniform()); }
static int by_value(const void *a, const void *b) {
    const double p = *(const double *)a, q = *(const double *)b;
    return (p > q) - (p < q);
}

int main(void) {
    const int64_t sizes[] = {2, 3, 5, 9, 33, 100};
    const double r0s[] = {0.0, 0.25, 0.5, 0.9};
    gj_guard off = {0, 1, INFINITY, INFINITY, 0.0, 1};
    int64_t k, i, n, events = 0;
    for (k = 0; k < 480; ++k) {
        double x[100], v[100], length, threshold = 0.05 + uniform(), speed = 0.0;
        const int kind = (int)(k % 4), grid = (k / 4) % 2, warm = (k / 8) % 3 == 0;
        gj_law law = {(k / 24) % 5 < 4 ? r0s[(k / 24) % 5] : uniform(), threshold, INFINITY, 1, 0.0, 0.0, 0.0};
        gj_result result;
        n = sizes[k % 6], length = (double)n * (0.5 + uniform());
        if (kind == 1 || kind == 2) /* an elastic velocity at sigma 3 or 1/5 */
            law.step = 0, law.sigma = kind == 1 ? 3.0 : 0.2, law.delta = 2.0 * threshold, law.elastic_velocity = threshold;
        if (kind == 3) /* an elastic tolerance at sigma 3 */
            law.step = 0, law.sigma = 3.0, law.delta = 2.0 * threshold, law.elastic_tolerance = 0.05 * (1.0 - law.r0);
        for (i = 0; i < n; ++i) x[i] = length * uniform();
        qsort(x, (size_t)n, sizeof x[0], by_value);
        for (i = 0; i < n; ++i) {
            v[i] = grid ? floor(17.0 * uniform() - 8.5) * threshold / 4 : 3.0 * threshold * normal();
            if (i > 0 && uniform() < 0.2) x[i] = x[i - 1], v[i] = uniform() < 0.5 ? v[i - 1] : v[i]; /* copies */
            speed = fmax(speed, fabs(v[i]));
        }
        if (warm) gj_evolve(2, n, length, x, v, NULL, 3.0 * length / n / (speed + 1e-9), &law, &off);
        result = ig_evolve(n, length, x, v, 5.0 * length / n / (speed + 1e-9), &law);
        if (result.status != GJ_OK) return 3;
        events += result.collisions;
    }
    printf("%lld\n", (long long)events);
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_the_island_engines_invariants_hold_after_every_event(tmp_path):
    """The debug build (-DIG_CHECK) checks, after every event, every invariant of the
    islands by scans (ig_check: one ring holding each ghost once, spans below T,
    distinct ranks, the end ghosts, certificates and boundary times equal to fresh
    scans, ring order, heap keys) and aborts on the first that fails: 480 random
    systems of 2-100 particles, copies and comoving pairs, velocities on a grid of
    T / 4, r0 in {0, 1/4, 1/2, 0.9} and random, under the step, an elastic velocity
    at sigma 3 and 1/5 and an elastic tolerance, a third warmed by the ordered loop."""
    (events,) = run_c_program(tmp_path, C_INVARIANTS)
    assert int(events) > 10_000


def test_a_pair_at_exactly_delta_apart_in_velocity_collides_inelastically():
    """|v_rel| = delta is r0 in the step restitution: such neighbours are two
    islands from the start, and their collision is the boundary's (dyadic
    numbers: v_rel is exactly delta = 0.5, r0 0.25: v -> 0.1875, 0.3125)."""
    start = granjax.state_from_arrays([0.0, 1.0], [0.5, 0.0], 10.0)
    x_ref, v_ref, count = reference.evolve(np.array([0.0, 1.0]), np.array([0.5, 0.0]), 10.0, 3.0, step(0.5, 0.25))
    assert count == 1 and sorted(v_ref.tolist()) == [0.1875, 0.3125]
    for engine in (GhostEngine(switch=False), NativeEngine()):
        end, collisions = evolve(engine, start, 3.0, step(0.5, 0.25))
        assert int(collisions[0]) == 1
        np.testing.assert_array_equal(np.sort(np.asarray(end.velocity[0])), [0.1875, 0.3125])


def _address_sanitizer_works(tmp_path) -> bool:
    probe = tmp_path / "probe.c"
    probe.write_text("int main(void) { return 0; }\n")
    done = subprocess.run(["cc", "-fsanitize=address", "-o", str(tmp_path / "probe"), str(probe)],
                          capture_output=True)
    return done.returncode == 0 and subprocess.run([str(tmp_path / "probe")], capture_output=True).returncode == 0


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_three_ghosts_meeting_at_one_point_stay_inside_their_arrays(tmp_path):
    """Ghosts that meet at one point in exact arithmetic differ by rounding, so a leaving
    ghost can be its island's other end too; the island engine then read past an island's
    arrays in a merge. Realization 9 of seed 0 (N = L = 20000, sigma inf, delta 0.001,
    r0 0.5) meets it between t = 68.1 and 100, run here under AddressSanitizer."""
    if not _address_sanitizer_works(tmp_path):
        pytest.skip("the C compiler cannot build with AddressSanitizer")
    gas = GranularGas(step(delta=0.001), engine=GhostEngine(threads=1))
    state = granjax.initial_state(seed=0, n=20000, length=20000.0, realizations=1, first_realization=9)
    times = np.geomspace(1, 1e4, 25)[:12]  # the output times of the run that met it
    for t in times:
        state, _ = granjax.evolve(gas, state, float(t))
    path = tmp_path / "state.bin"
    np.concatenate([np.asarray(state.position)[0], np.asarray(state.velocity)[0]]).astype("<f8").tofile(path)
    harness = Path(__file__).resolve().parents[1] / "benchmarks" / "c" / "island_engine.c"
    binary = tmp_path / "island_engine"
    subprocess.run(["cc", "-O1", "-g", "-fsanitize=address", "-fno-omit-frame-pointer", "-o", str(binary),
                    str(harness), "-lm"], check=True)
    done = subprocess.run([str(binary), "--n", "20000", "--delta", "0.001", "--state", str(path), "--t",
                           repr(100.0 - float(times[-1])), "--switch-t", "-1"], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "ASAN_OPTIONS": "detect_leaks=0"})
    assert "AddressSanitizer" not in done.stderr, done.stderr[:2000]
    assert done.returncode == 0 and json.loads(done.stdout)["island_collisions"] > 0
