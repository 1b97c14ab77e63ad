"""Numerical stress tests of the exact granular engines.

Small, fast versions of benchmarks/bench_stress.py (docs/stress.md has the
measured table at large N and the discussion). Every case must end in one of two
ways: a healthy run (finite state, ring order, momentum to rounding, energy not
above its start, status OK), or an early stop by the collapse guard that names
the realization, time and collision count. Never NaN, never a hang: each case
is bounded by the guard (a window after the clock stalls; its patience, 1e7
collisions, for a run whose clock creeps).

The paper could not run sigma = 1/5 or 1/4 ("particle overlap and inelastic
collapse"); with the engines' local origins both run through bursts of ~1e6
collisions at rounding-level gaps, and the guard stops a realization where the
clock stands still for a whole window.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from granjax import CollapseGuard, GranularGas, JaxEngine, NativeEngine, Status, granular
from granjax.errors import InelasticCollapseError
from granjax.granular import native
from granjax.restitution import constant, velocity_dependent
from granjax.state import initial_state, kinetic_energy, momentum, ring_order_preserved, state_from_arrays

needs_native = pytest.mark.skipif(not native.available(),
                                  reason=f"native engine unavailable: {native.unavailable_reason()}")
ENGINES = [pytest.param("native", marks=needs_native), "jax"]
NO_CONTACT_GUARD = dict(max_contact_share=math.inf)  # the rate backstop stays on


def options(engine, **guard):
    """Keyword arguments of GranularGas: the engine by name and the guard's fields."""
    return dict(engine=NativeEngine() if engine == "native" else JaxEngine(), guard=CollapseGuard(**guard))


NATIVE, JAX = options("native"), options("jax")


def run(start, t, model, opts):
    return granular.advance(GranularGas(model, **opts), start, t)


def evolve(start, t, model, opts):
    return GranularGas(model, **opts).evolve(start, t)


def check_invariants(start, result):
    """Finite, ordered, momentum kept, energy not increased; per realization."""
    x = np.asarray(result.state.position)
    v = np.asarray(result.state.velocity)
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(v))
    assert np.all(np.asarray(ring_order_preserved(result.state)))
    scale = np.sum(np.abs(np.asarray(start.velocity)), axis=1)
    drift = np.abs(np.asarray(momentum(result.state)) - np.asarray(momentum(start)))
    assert np.all(drift <= 1e-12 * np.maximum(scale, 1.0)), drift
    assert np.all(np.asarray(kinetic_energy(result.state)) <= np.asarray(kinetic_energy(start)) * (1 + 1e-12))
    reached = np.asarray(result.time_reached)
    assert np.all(np.isfinite(reached)) and np.all(reached >= np.asarray(start.time))
    assert np.all(np.asarray(result.collisions) >= 0)
    assert np.all(np.asarray(result.contact_predictions) >= 0)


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
def test_small_sigma_bursts_pass_and_patience_one_stops_them_by_name(engine, sigma):
    # measured (N = 200, seed 0): near t = 17 realization 0 has a burst that holds
    # the contact signal for 6-8 consecutive windows of 1e5 collisions, then ends
    start = initial_state(seed=0, n=200, length=200.0, realizations=2)
    model = velocity_dependent(r0=0.5, delta=0.001, sigma=sigma)
    healthy, error = ends_healthy_or_named(start, 30.0, model, options(engine))
    assert error is None and np.all(np.asarray(healthy.collisions) > 100_000)
    impatient = options(engine, patience=1)
    late, error = ends_healthy_or_named(start, 30.0, model, impatient)
    assert error is not None and 10.0 < error.time < 30.0
    assert error.collisions >= impatient["guard"].window  # stopped at the end of a window


@needs_native
@pytest.mark.parametrize("sigma", [0.2, 0.25])
def test_small_sigma_clock_stall_is_stopped_at_once(sigma):
    # N = 200, seed 0, realization 2: the clock stands still for a whole window of
    # 1e5 collisions (sigma 1/5 at t = 39.13, 1/4 at t = 58.86; rounding, not
    # dynamics, decides there), and the guard stops it at that window
    start = initial_state(seed=0, n=200, length=200.0, realizations=4)
    model = velocity_dependent(r0=0.5, delta=0.001, sigma=sigma)
    result, error = ends_healthy_or_named(start, 60.0, model, NATIVE)
    assert error is not None and error.realization == 2 and 30.0 < error.time < 60.0
    assert "rate collapse" in str(error)
    np.testing.assert_array_equal(result.status, [Status.OK, Status.OK, Status.RATE_COLLAPSE, Status.OK])


@needs_native
@pytest.mark.parametrize("sigma", [0.2, 0.25])
def test_small_sigma_burst_is_a_finite_contact_cascade(sigma):
    # Realization 0 (seed 0, N = 200) near t ~ 17.1: an impact at
    # v_rel ~ 0.5 >> delta on a ~27-particle cluster sets off ~1e6 collisions at
    # gap <= 0, nearly all at one instant (the rate backstop alone flags those
    # windows). It is finite: r -> 1 as v_rel -> 0 ends it, within the default
    # patience, and with both signals off the run reaches t (measured 1.4e6 /
    # 9.8e5 collisions).
    start = initial_state(seed=0, n=200, length=200.0, realizations=2)
    model = velocity_dependent(r0=0.5, delta=0.001, sigma=sigma)
    rate_only = options("native", **NO_CONTACT_GUARD)
    result, error = ends_healthy_or_named(start, 30.0, model, options("native", **NO_CONTACT_GUARD, patience=1))
    assert error is not None and "rate collapse" in str(error)
    assert int(result.status[1]) == Status.OK
    result, error = ends_healthy_or_named(start, 30.0, model, rate_only)
    assert error is None
    off = options("native", max_contact_share=math.inf, max_collision_rate=math.inf)
    result, error = ends_healthy_or_named(start, 30.0, model, off)
    assert error is None
    share = np.asarray(result.contact_predictions) / np.asarray(result.collisions)
    assert np.all(share > 1.0)  # rounding-dominated, as the guard said
    assert np.all(np.asarray(result.collisions) < 3_000_000)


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
@pytest.mark.parametrize("delta, sigma, before", [(1e-12, 0.2, 10.0), (1e-3, 0.01, 15.0)])
def test_nearly_constant_r_collapses_and_is_stopped_early(engine, delta, sigma, before):
    # delta = 1e-12 (r ~ r0 down to v_rel ~ 1e-13) or sigma = 0.01 (r ~ 0.68 for
    # every v_rel that is not absurdly small): a true inelastic collapse
    start = initial_state(seed=0, n=200, length=200.0, realizations=2)
    model = velocity_dependent(r0=0.5, delta=delta, sigma=sigma)
    result, error = ends_healthy_or_named(start, 30.0, model, options(engine))
    assert error is not None and error.time < before
    # the clock stops: the guard ends it at the first window without clock advance
    np.testing.assert_array_equal(result.status, Status.RATE_COLLAPSE)
    assert np.all(np.asarray(result.contact_predictions) > np.asarray(result.collisions))
    assert np.all(np.asarray(result.collisions) <= 10 * CollapseGuard().window)  # measured: 2-5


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
    result, _ = ends_healthy_or_named(start, 2.0, model, options(engine))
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
    # r0 0.5, sigma 3, delta 0.001, seed 0, N = 5000: realization 1 has a healthy,
    # finite burst near t = 35.6 (one window of 1e5 collisions with 1-2 contact
    # predictions per collision; with both contact thresholds off it reaches
    # t = 40, E = 0.019564), which the rate floor lets through. The jax engine's
    # version is tests/test_granular.py::test_contact_signal_ignores_a_slow_burst_of_contacts.
    start = initial_state(seed=0, n=5000, length=5000.0, realizations=2)
    result = run(start, 40.0, velocity_dependent(0.5, 0.001, 3.0), NATIVE)
    check_invariants(start, result)
    np.testing.assert_array_equal(result.status, Status.OK)
