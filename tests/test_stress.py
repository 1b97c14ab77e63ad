"""Numerical stress tests of the exact granular engines.

Small, fast versions of benchmarks/bench_stress.py (docs/stress.md has the
measured table at large N and the discussion). Every case must end in one of two
ways: a healthy run (finite state, the final order clamp moving no particle by
more than rounding, momentum to rounding, energy not above its start, status
OK), or an early stop by the collapse guard that names the realization, time and
collision count. Never NaN, never a hang: each case is bounded by the guard
(stall_patience windows after the clock stalls, 1e6 collisions; its patience,
1e7 collisions, for a run whose clock creeps). Random initial states only check these endings; what the guard
decides is checked on hand-built states whose collisions are known.

The paper could not run sigma = 1/5 or 1/4 ("particle overlap and inelastic
collapse"); with the engines' local origins both run through cascades of ~1e5
collisions at rounding-level gaps, and the guard stops a realization where the
clock stands still for stall_patience whole windows.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from granjax import CollapseGuard, GranularGas, JaxEngine, NativeEngine, Status, granular
from granjax.errors import InelasticCollapseError
from granjax.granular import native
from granjax.reference import granular as reference
from granjax.restitution import constant, velocity_dependent
from granjax.state import initial_state, kinetic_energy, momentum, state_from_arrays
from test_granular import assert_ordered_by_the_engine

needs_native = pytest.mark.skipif(not native.available(),
                                  reason=f"native engine unavailable: {native.unavailable_reason()}")
ENGINES = [pytest.param("native", marks=needs_native), "jax"]
NO_CONTACT_GUARD = dict(max_contact_share=math.inf)  # the rate backstop stays on


def options(engine, **guard):
    """Keyword arguments of GranularGas: the engine by name and the guard's fields."""
    return dict(engine=NativeEngine() if engine == "native" else JaxEngine(), guard=CollapseGuard(**guard))


NATIVE, JAX = options("native"), options("jax")


def run(start, t, model, opts):
    return granular.evolve_result(GranularGas(model, **opts), start, t)


def evolve(start, t, model, opts):
    return GranularGas(model, **opts).evolve(start, t)


def check_invariants(start, result):
    """Finite, in order up to rounding, momentum kept, energy not increased; per realization."""
    x = np.asarray(result.state.position)
    v = np.asarray(result.state.velocity)
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v))
    assert_ordered_by_the_engine(start, result)
    scale = np.sum(np.abs(np.asarray(start.velocity)), axis=1)
    drift = np.abs(np.asarray(momentum(result.state)) - np.asarray(momentum(start)))
    assert np.all(drift <= 1e-12 * np.maximum(scale, 1.0)), drift
    assert np.all(np.asarray(kinetic_energy(result.state)) <= np.asarray(kinetic_energy(start)) * (1 + 1e-12))
    reached = np.asarray(result.time_reached)
    assert np.all(np.isfinite(reached)) and np.all(reached >= np.asarray(start.time))


def ends_healthy_or_named(start, t, model, opts):
    """run() and evolve() agree: OK everywhere, or an InelasticCollapseError
    naming the first stopped realization with its time and collisions."""
    result = run(start, t, model, opts)
    check_invariants(start, result)
    status = np.asarray(result.status)
    assert set(status.tolist()) <= {Status.OK, Status.CONTACT_COLLAPSE, Status.RATE_COLLAPSE}
    if result.ok:
        np.testing.assert_array_equal(result.time_reached, t)
        end, collisions = evolve(start, t, model, opts)
        np.testing.assert_array_equal(collisions, result.collisions)
        return result, None
    stopped = np.nonzero(status != Status.OK)[0]
    assert np.all(np.asarray(result.time_reached)[stopped] < t)
    with pytest.raises(InelasticCollapseError) as caught:
        evolve(start, t, model, opts)
    error = caught.value
    first = int(stopped[0])
    assert error.realization == first
    assert error.time == pytest.approx(float(result.time_reached[first]), rel=1e-6)
    assert error.collisions == int(result.collisions[first]) > 0
    message = str(error)
    assert f"realization {first}" in message and "collisions" in message and "t = " in message
    assert Status(int(status[first])).label in message
    return result, error


# ------------------------------------------------- sigma = 1/5 and 1/4 (viscoelastic)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("sigma", [0.2, 0.25])
def test_small_sigma_ends_healthy_or_named(engine, sigma):
    # random states through their contact cascades: either ending, by name,
    # with the default guard and with one that stops at the first flagged window
    start = initial_state(seed=0, n=200, length=200.0, realizations=2)
    model = velocity_dependent(r0=0.5, delta=0.001, sigma=sigma)
    healthy, _ = ends_healthy_or_named(start, 30.0, model, options(engine))
    assert np.all(np.asarray(healthy.collisions) > 10_000)
    ends_healthy_or_named(start, 30.0, model, options(engine, patience=1))


@functools.cache
def reference_impact(sigma):
    """The reference loop's (x, v, collisions) after the impact of :func:`impact` at t = 30."""
    start = impact()
    return reference.evolve(np.asarray(start.position[0]), np.asarray(start.velocity[0]), 200.0, 30.0,
                            velocity_dependent(r0=0.5, delta=0.001, sigma=sigma))


def impact(resting=27, speed=0.5, length=200.0):
    """One particle at x = 90 moving at ``speed`` hits ``resting`` particles at
    rest, all at x = 100 (gaps exactly 0), at t = 20."""
    x = np.concatenate([[90.0], np.full(resting, 100.0)])
    v = np.concatenate([[speed], np.zeros(resting)])
    return state_from_arrays(x, v, length)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("sigma, cascade", [(0.2, 152_854), (0.25, 105_456)])
def test_impact_on_a_cluster_in_contact_is_a_finite_cascade_at_one_instant(engine, sigma, cascade):
    # v_rel = 0.5 >> delta on a cluster at gap 0: every collision is a contact
    # collision at t = 20 (two contact predictions each), and r -> 1 as
    # v_rel -> 0 ends it; the same count on both engines and for impact speeds
    # 1e-12 apart, so no chaos decides it
    model = velocity_dependent(r0=0.5, delta=0.001, sigma=sigma)
    start = impact()
    off = options(engine, max_contact_share=math.inf, max_collision_rate=math.inf, stall_patience=math.inf)
    result, error = ends_healthy_or_named(start, 30.0, model, off)
    x_ref, v_ref, count = reference_impact(sigma)
    assert error is None and int(result.collisions[0]) == cascade == count
    np.testing.assert_allclose(np.asarray(result.state.velocity[0]), v_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(result.state.position[0]), x_ref, rtol=0, atol=1e-9)
    assert 1.9 < int(result.contact_predictions[0]) / cascade < 2.0
    nudged = run(impact(speed=0.5 * (1 + 1e-12)), 30.0, model, off)
    np.testing.assert_array_equal(nudged.collisions, result.collisions)
    # fewer than two default windows: the default guard lets it through
    np.testing.assert_array_equal(run(start, 30.0, model, options(engine)).status, Status.OK)
    # windows of 1e4: the second to the last full one inside the cascade have no
    # clock advance (t = 20); stall_patience k stops the (k + 1)-th window, and one
    # more than the stalled windows lets the cascade through
    stalled_windows = cascade // 10_000 - 1
    for patience in (1, stalled_windows):
        stalled, error = ends_healthy_or_named(start, 30.0, model,
                                               options(engine, window=10_000, stall_patience=patience))
        np.testing.assert_array_equal(stalled.status, Status.RATE_COLLAPSE)
        assert int(stalled.collisions[0]) == (patience + 1) * 10_000 and float(stalled.time_reached[0]) == 20.0
    through = run(start, 30.0, model, options(engine, window=10_000, stall_patience=stalled_windows + 1))
    np.testing.assert_array_equal(through.status, Status.OK)
    np.testing.assert_array_equal(through.collisions, result.collisions)
    # the contact signal alone at the threshold of a gas that can collapse (no
    # rate floor, patience 1) flags the first window; this gas's default leaves it off
    contact = run(start, 30.0, model, options(engine, window=10_000, max_contact_share=1.0,
                                              max_collision_rate=math.inf, contact_rate_floor=0.0, patience=1))
    np.testing.assert_array_equal(contact.status, Status.CONTACT_COLLAPSE)
    assert int(contact.collisions[0]) == 10_000


@needs_native
def test_engines_agree_on_small_sigma_over_a_short_horizon():
    start = initial_state(seed=3, n=200, length=200.0, realizations=2)
    model = velocity_dependent(r0=0.5, delta=0.001, sigma=0.2)
    ours = run(start, 4.0, model, NATIVE)
    theirs = run(start, 4.0, model, JAX)
    np.testing.assert_array_equal(ours.status, Status.OK)
    np.testing.assert_array_equal(ours.collisions, theirs.collisions)
    np.testing.assert_allclose(ours.state.position, theirs.state.position, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.state.velocity, theirs.state.velocity, rtol=0, atol=1e-9)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("delta, sigma, before", [(1e-12, 0.2, 10.0), (1e-3, 0.01, 20.0)])
def test_nearly_constant_r_collapses_and_is_stopped_early(engine, delta, sigma, before):
    # delta = 1e-12 (r ~ r0 down to v_rel ~ 1e-13) or sigma = 0.01 (r ~ 0.68 for
    # every v_rel that is not absurdly small): an inelastic collapse in floating
    # point; the default patiences of such a gas (r -> 1) would stop it after 1e4
    # stalled windows, those of a gas that can collapse stop it early
    start = initial_state(seed=0, n=200, length=200.0, realizations=2)
    model = velocity_dependent(r0=0.5, delta=delta, sigma=sigma)
    result, error = ends_healthy_or_named(start, 30.0, model, options(engine, stall_patience=5, patience=100))
    assert error is not None and error.time < before
    # the clock stops: the guard ends it at the stall_patience-th consecutive window
    # without clock advance (stall_patience 1: t = 7.1-8.0 and 13.0-13.5, the same for
    # initial velocities 1e-12 apart; 5: t = 7.2-9.3 and 13.4-15.8, the engines' own
    # realizations of the collapse)
    np.testing.assert_array_equal(result.status, Status.RATE_COLLAPSE)
    assert np.all(np.asarray(result.contact_predictions) > np.asarray(result.collisions))
    assert np.all(np.asarray(result.collisions) <= 40 * CollapseGuard().window)  # measured: 3-30


# ------------------------------------------------------------- delta = 1e-4


@needs_native
@pytest.mark.parametrize("sigma", [3.0, math.inf])
def test_small_delta_is_healthy_at_short_times(sigma):
    start = initial_state(seed=0, n=500, length=500.0, realizations=2)
    model = velocity_dependent(r0=0.5, delta=1e-4, sigma=sigma)
    result, error = ends_healthy_or_named(start, 8.0, model, NATIVE)
    assert error is None and np.all(np.asarray(result.collisions) > 1000)
    result, _ = ends_healthy_or_named(start, 40.0, model, NATIVE)  # either ending is fine


# ------------------------------------------------------- dense initial states


def dense_state(length=20000.0, n_gas=100, n_cluster=100, gap=1e-13, seed=0, comoving=False):
    """A uniform gas plus a cluster near x = L - 0.5 with nominal gaps ``gap``:
    near L = 2e4 a double resolves 3.6e-12, so most cluster gaps are exactly 0."""
    rng = np.random.default_rng(seed)
    gas = np.sort(rng.uniform(0.0, length - 1.0, n_gas))
    cluster = (length - 0.5) + gap * np.arange(n_cluster)
    x = np.concatenate([gas, cluster])
    v = rng.standard_normal(x.size)
    if comoving:
        v[n_gas:] = 0.25
    v -= v.mean()
    return state_from_arrays(np.stack([x, x]), np.stack([v, -v]), length)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("model", [velocity_dependent(0.5, 0.001, 3.0), velocity_dependent(0.5, 0.001, 0.2),
                                   velocity_dependent(0.5, 0.001, math.inf)], ids=["sigma3", "sigma0.2", "step"])
def test_dense_cluster_at_rounding_level_gaps_keeps_order_and_momentum(engine, model):
    start = dense_state()
    assert np.sum(np.diff(np.asarray(start.position[0])) == 0) > 50  # the gaps really are 0
    # at sigma 1/5 the cluster holds the clock; the patiences of a gas that can
    # collapse end that after 5 windows, the default ones after 1e4 (1e9 collisions)
    result, _ = ends_healthy_or_named(start, 2.0, model, options(engine, stall_patience=5, patience=100))
    assert np.all(np.asarray(result.collisions) > 100)


@needs_native
def test_dense_cluster_engines_agree_at_once():
    start = dense_state()
    model = velocity_dependent(0.5, 0.001, 3.0)
    ours = run(start, 0.05, model, NATIVE)
    theirs = run(start, 0.05, model, JAX)
    np.testing.assert_array_equal(ours.collisions, theirs.collisions)
    np.testing.assert_array_equal(ours.contact_predictions, theirs.contact_predictions)
    np.testing.assert_allclose(ours.state.velocity, theirs.state.velocity, rtol=0, atol=1e-12)


@pytest.mark.parametrize("engine", ENGINES)
def test_comoving_cluster_in_contact_never_collides_with_itself(engine):
    # v_rel = 0 at gap 0: not closing, so no event and no contact collision loop
    start = dense_state(comoving=True, n_gas=2)
    x0 = np.asarray(start.position)
    result = run(start, 0.1, velocity_dependent(0.5, 0.001, 0.2), options(engine))
    check_invariants(start, result)
    np.testing.assert_array_equal(result.status, Status.OK)
    # only the two gas particles, if anything, collide in 0.1; the cluster streams as one
    assert np.all(np.asarray(result.collisions) <= 3)
    v = np.asarray(result.state.velocity)[:, 2:]
    assert np.all(v == v[:, :1])
    gaps = np.diff(np.asarray(result.state.position)[:, 2:], axis=1)
    np.testing.assert_allclose(gaps, np.diff(x0[:, 2:], axis=1), rtol=0, atol=1e-11)


# ------------------------------------------- v_rel = 0 and huge (v_rel / delta)^sigma


@pytest.mark.parametrize("sigma", [0.2, 0.25, 3.0, 1e6, math.inf])
def test_restitution_at_zero_and_huge_relative_velocity(sigma):
    model = velocity_dependent(0.5, 0.001, sigma)
    u = np.array([0.0, 1e-300, 1e-3 * (1 - 1e-15), 1e3, 1e300, np.finfo(float).max])
    r = np.asarray(model(u))
    assert np.all(np.isfinite(r)) and np.all((0.5 <= r) & (r <= 1.0))
    assert r[0] == 1.0 and r[1] == 1.0 and r[-1] == 0.5 and r[-2] == 0.5
    tiny = velocity_dependent(0.5, 1e-300, sigma)
    assert float(tiny(1.0)) == 0.5 and float(tiny(0.0)) == 1.0


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("sigma", [0.2, 3.0])
def test_huge_scaled_velocity_is_exactly_the_constant_r0_gas(engine, sigma):
    # (v_rel / delta)^sigma overflows to inf: r = r0 exactly, the same bits as delta = 0
    start = initial_state(seed=2, n=200, length=200.0, realizations=2)
    huge = run(start, 1.0, velocity_dependent(0.5, 1e-300, sigma), options(engine))
    plain = run(start, 1.0, constant(0.5), options(engine))
    check_invariants(start, huge)
    np.testing.assert_array_equal(huge.collisions, plain.collisions)
    np.testing.assert_array_equal(huge.state.velocity, plain.state.velocity)
    np.testing.assert_array_equal(huge.state.position, plain.state.position)


@pytest.mark.parametrize("engine", ENGINES)
def test_fast_particles_against_a_tiny_delta(engine):
    # velocities ~1e6 against delta 1e-4: every collision at r = r0 (saturated), finite
    start = initial_state(seed=4, n=200, length=200.0, realizations=2)
    fast = dataclasses.replace(start, velocity=start.velocity * 1e6)
    result, _ = ends_healthy_or_named(fast, 1e-6, velocity_dependent(0.5, 1e-4, 0.25), options(engine))
    assert np.all(np.asarray(result.collisions) > 10)


# ------------------------------------------------------- guard calibration


@needs_native
def test_native_collapse_guard_is_silent_on_the_papers_parameters_at_n_5000():
    # r0 0.5, sigma 3, delta 0.001, N = 5000 to t = 40: clusters and their
    # bursts of contact collisions, none stopped (also for initial velocities
    # 1e-12 apart); the guard's thresholds themselves are checked in
    # tests/test_granular.py on constructed windows
    start = initial_state(seed=0, n=5000, length=5000.0, realizations=2)
    result = run(start, 40.0, velocity_dependent(0.5, 0.001, 3.0), NATIVE)
    check_invariants(start, result)
    np.testing.assert_array_equal(result.status, Status.OK)
