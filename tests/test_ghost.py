"""The island ("ghost") engine for sigma = inf: the ordered loop's sorted (x, v)
multiset and collision counts to rounding, on a non-chaotic horizon, against the
native ordered engine and the reference; the same statistics over long runs;
the engine auto picks; the gases it refuses."""

import math
import shutil

import numpy as np
import pytest

import granjax
from granjax import GhostEngine, GranularGas, InputError, NativeEngine, granular
from granjax.granular import native
from granjax.reference import granular as reference
from test_native import run_c_program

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


def test_the_switch_runs_the_ordered_loop_first_and_islands_later():
    """From t = 40 (islands too small) the switch checks at 41, 43, 47, 55, 71, ...;
    realization 1 passes the switch size by t = 71, so that call runs both."""
    state, _ = evolve(NativeEngine(), granjax.initial_state(2, 400, 400.0, 2), 40.0, step())
    at_71, _ = evolve(NativeEngine(), state, 71.0, step())
    assert np.all(mean_island_size(state.velocity) < 24) and mean_island_size(at_71.velocity)[1] >= 24
    switching, switching_collisions = evolve(GhostEngine(), state, 200.0, step())
    ordered, ordered_collisions = evolve(NativeEngine(), state, 200.0, step())
    np.testing.assert_array_equal(switching_collisions, ordered_collisions)
    assert_same_multiset(switching, ordered)


def test_same_statistics_over_long_runs():
    """Past the chaotic horizon the realizations part, not the ensemble: <rho^2>
    and the kinetic energy at t = 1000 agree within 3 standard errors."""
    from granjax import observables
    from granjax.state import kinetic_energy

    state = granjax.initial_state(11, 1000, 1000.0, 8)
    means = {}
    for name, engine in (("ghost", GhostEngine()), ("native", NativeEngine())):
        final, _ = evolve(engine, state, 1000.0, step())
        rho2 = np.asarray(observables.measure(final, ("rho2",), 1000)["rho2"])
        energy = np.asarray(kinetic_energy(final))
        means[name] = [(values.mean(), values.std(ddof=1) / np.sqrt(len(values))) for values in (rho2, energy)]
    for (a, error_a), (b, error_b) in zip(means["ghost"], means["native"]):
        assert abs(a - b) < 3 * math.hypot(error_a, error_b)


def test_auto_runs_the_ghost_engine_where_it_can():
    assert granular.resolve(granjax.AutoEngine(), GranularGas(step())) == GhostEngine()
    assert granular.resolve(granjax.AutoEngine(), GranularGas(granjax.velocity_dependent(0.5, 0.004, 3.0))) \
        == NativeEngine()
    assert granular.resolve(granjax.AutoEngine()) == NativeEngine()
    assert GranularGas(step()).provenance() == dict(engine_used="ghost", threads=0, ghost_switch=1)


@pytest.mark.parametrize("gas, message", [
    (GranularGas(granjax.velocity_dependent(0.5, 0.004, 3.0)), "sigma = inf"),
    (GranularGas(step(), elastic_tolerance=1e-3), "elastic_tolerance must be None"),
    (GranularGas(step(), tc_time=0.1), "tc_time must be None"),
    (GranularGas(step(), elastic_velocity=0.01), "elastic velocity above delta"),
])
def test_gases_it_cannot_run_are_refused(gas, message):
    state = granjax.initial_state(0, 50, 50.0, 1)
    with pytest.raises(InputError, match=message):
        GranularGas(gas.restitution, gas.elastic_tolerance, GhostEngine(), elastic_velocity=gas.elastic_velocity,
                    tc_time=gas.tc_time).evolve(state, 1.0)
    assert granular.resolve(granjax.AutoEngine(), gas) == NativeEngine()


C_NO_MEMORY = r"""
#include <stdio.h>
#include "island_core.h"
int main(void) {
    double x[2] = {0.0, 1.0}, v[2] = {1.0, -1.0};
    /* islands for 2^46 particles exceed any address space; 2^62 overflows size_t */
    gj_result huge = ig_evolve((int64_t)1 << 46, 10.0, x, v, 1.0, 0.5, 0.004);
    gj_result overflow = ig_evolve((int64_t)1 << 62, 10.0, x, v, 1.0, 0.5, 0.004);
    gj_result fine = ig_evolve(2, 10.0, x, v, 1.0, 0.5, 0.004);
    printf("%d %d %d %lld %.17g %zu\n", huge.status, overflow.status, fine.status, (long long)fine.collisions, x[0],
           sizeof(ig_island));
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_islands_that_cannot_be_allocated_are_no_memory_not_a_crash(tmp_path):
    huge, overflow, fine, collisions, x0, island_bytes = run_c_program(tmp_path, C_NO_MEMORY)
    assert int(huge) == int(overflow) == granjax.Status.NO_MEMORY and int(fine) == granjax.Status.OK
    assert int(collisions) == 1 and float(x0) != 0.0  # the small call ran; the refused ones left x alone
    # the memory estimate counts the island record the kernel allocates per particle
    from granjax import resources
    assert resources.GHOST_BYTES_PER_PARTICLE == int(island_bytes) + 96 + 56
    run = resources.describe_run(GranularGas(step(), engine=GhostEngine(threads=2)), 1000, 4)
    assert run.engine == "ghost"
    assert resources.estimate(run)["engine work space"] == 2 * (resources.GHOST_BYTES_PER_PARTICLE * 1000 + 128)
