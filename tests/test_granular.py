"""The exact event-driven granular gas on every engine (JAX, native) against
hand-computed collisions, the numpy reference engine, conservation laws, the
collapse guard's rule on constructed windows, and early-time physics."""

import math
import re
from fractions import Fraction
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from granjax import (CollapseGuard, GranjaxError, GranularGas, InelasticCollapseError, InputError, JaxEngine,
                     NativeEngine, ResourceError, Status, initial_state, state_from_arrays, sticky)
import granjax
from granjax import granular
from granjax.granular import COLLAPSE_PATIENCE, native
from granjax.reference import granular as reference
from granjax.restitution import (CollisionLaw, constant, elastic, elementary_exp, elementary_log, portable_coefficient,
                                 velocity_dependent)
from granjax.state import State, kinetic_energy, momentum, ring_order_preserved

needs_native = pytest.mark.skipif(not native.available(),
                                  reason=f"native engine unavailable: {native.unavailable_reason()}")
ENGINES = ["jax", pytest.param("native", marks=needs_native)]
DEFAULTS = {
    "sigma 3": velocity_dependent(r0=0.5, delta=0.001, sigma=3.0),
    "sigma inf": velocity_dependent(r0=0.5, delta=0.004, sigma=math.inf),
}
EPS = np.finfo(np.float64).eps


def engine_named(name, events_per_turn=2):
    """The engine called ``name``; two JAX events a turn compile faster (the
    default unrolling is checked against the reference too)."""
    return NativeEngine() if name == "native" else JaxEngine(events_per_turn)


def gas(restitution, engine="jax", events_per_turn=2, elastic_tolerance=None, elastic_velocity=None, tc_time=None,
        **guard):
    """The granular gas on engine ``engine``, with guard fields overridden by ``guard``."""
    return GranularGas(restitution, elastic_tolerance, engine_named(engine, events_per_turn), CollapseGuard(**guard),
                       elastic_velocity, tc_time)


def advance(state, t, restitution, **options):
    """``GranularGas.evolve``: raises on collapse."""
    return gas(restitution, **options).evolve(state, t)


def run(state, t, restitution, **options):
    """``granjax.granular.evolve_result``: the status per realization."""
    return granular.evolve_result(gas(restitution, **options), state, t)


def numpy_state(state):
    return np.asarray(state.position), np.asarray(state.velocity)


def order_correction_bound(start, result):
    """The most the final order clamp may move a particle in a correct run, per
    realization: each particle is streamed to the end on its own, so neighbours
    in contact can come out of order by the rounding of their positions, of the
    streamed distance and of the wrap (x_0 + L), a few ulp of each."""
    x = np.abs(np.asarray(result.state.position)).max(axis=1)
    elapsed = np.asarray(result.time_reached) - np.asarray(start.time)
    streamed = np.abs(np.asarray(result.state.velocity)).max(axis=1) * elapsed
    return 16 * EPS * (x + result.state.length + 2 * streamed + 2)


def assert_ordered_by_the_engine(start, result):
    """The output keeps the State's order (the clamp's job) and the clamp only
    fixed rounding: no particle moved by more than its bound."""
    assert np.all(np.asarray(ring_order_preserved(result.state)))
    correction = np.asarray(result.order_correction)
    assert np.all(correction <= order_correction_bound(start, result)), correction


# ------------------------------------------------------------ hand-computed


@pytest.mark.parametrize("engine", ENGINES)
def test_two_particles_collide_then_meet_again_across_the_wrap(engine):
    state = state_from_arrays([1.0, 3.0], [1.0, -1.0], length=10.0)
    # t = 1: meet at x = 2; r = 0.5 gives u = (-0.5, 0.5). Apart by 10 around the
    # ring at closing speed 1: the wrap pair meets at t = 11 (x = -3 and 7).
    mid, collisions = advance(state, 5.0, constant(0.5), engine=engine)
    np.testing.assert_allclose(mid.position, [[0.0, 4.0]], atol=1e-14)
    np.testing.assert_allclose(mid.velocity, [[-0.5, 0.5]], atol=1e-15)
    assert int(collisions[0]) == 1 and float(mid.time[0]) == 5.0
    end, collisions = advance(mid, 12.0, constant(0.5), engine=engine)
    np.testing.assert_allclose(end.position, [[-2.75, 6.75]], atol=1e-13)
    np.testing.assert_allclose(end.velocity, [[0.25, -0.25]], atol=1e-15)
    assert int(collisions[0]) == 1


@pytest.mark.parametrize("engine", ENGINES)
def test_elastic_pair_meets_every_half_ring(engine):
    """Elastic pair on a ring of 10: meetings at t = 0.5, then every 5 (across the
    wrap); after an even number of exchanges both are back where they started."""
    state = state_from_arrays([0.0, 1.0], [1.0, -1.0], 10.0)
    for t, expected in ((0.49, 0), (0.5, 1), (5.49, 1), (5.5, 2), (20.0, 4)):
        end, collisions = advance(state, t, elastic(), engine=engine)
        assert int(collisions[0]) == expected, t
    np.testing.assert_array_equal(end.velocity[0], [1.0, -1.0])
    np.testing.assert_allclose(end.position[0] % 10.0, [0.0, 1.0], atol=1e-12)


@pytest.mark.parametrize("engine", ENGINES)
def test_three_particles_inelastic_chain(engine):
    # r = 0.5: 0 hits 1 at t = 1 (u = 1/4, 3/4); 1 hits 2 at t = 11/3 (3/16, 9/16);
    # next meetings at t = 18.6 (wrap) and 25, after t = 5.
    state = state_from_arrays([1.0, 2.0, 4.0], [1.0, 0.0, 0.0], length=6.0)
    end, collisions = advance(state, 5.0, constant(0.5), engine=engine)
    np.testing.assert_allclose(end.position, [[3.0, 4.25, 4.75]], atol=1e-13)
    np.testing.assert_allclose(end.velocity, [[0.25, 0.1875, 0.5625]], atol=1e-15)
    assert int(collisions[0]) == 2


@pytest.mark.parametrize("engine", ENGINES)
def test_three_particles_elastic_exchanges(engine):
    # r = 1 swaps velocities: collisions at t = 1 (x = 2), 1.5 (x = 2.5), 2 (x = 2).
    state = state_from_arrays([1.0, 2.0, 4.0], [1.0, 0.0, -1.0], length=6.0)
    end, collisions = advance(state, 2.5, elastic(), engine=engine)
    np.testing.assert_allclose(end.position, [[1.5, 2.0, 3.5]], atol=1e-14)
    np.testing.assert_array_equal(end.velocity, [[-1.0, 0.0, 1.0]])
    assert int(collisions[0]) == 3


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("x, v", [([0.5, 3.0], [0.0, 0.0]), ([0.5, 3.0, 7.0], [0.25, 0.25, 0.25]),
                                  ([1.0, 2.0, 3.0], [-1.0, 0.0, 1.0])])
def test_no_pair_closing_streams_freely(engine, x, v):
    # no pair ever meets (at rest, comoving, receding): nothing to schedule
    state = state_from_arrays(x, v, length=10.0)
    result = run(state, 2.0, constant(0.5), engine=engine)
    np.testing.assert_array_equal(result.collisions, 0)
    np.testing.assert_array_equal(result.state.position, [np.asarray(x) + 2.0 * np.asarray(v)])
    np.testing.assert_array_equal(result.state.velocity, [v])


@pytest.mark.parametrize("engine", ENGINES)
def test_wrap_pair_collision_and_unwrapped_order(engine):
    # particle 1 near L moves right, particle 0 near 0 moves left: they meet across the wrap
    state = state_from_arrays([0.5, 9.0], [-1.0, 1.0], length=10.0)
    end, collisions = advance(state, 2.0, constant(0.0), engine=engine)
    # meet at t = 0.75 at x = 9.75 (0 at -0.25), stick together with u = 0
    np.testing.assert_allclose(end.position, [[-0.25, 9.75]], atol=1e-14)
    np.testing.assert_array_equal(end.velocity, [[0.0, 0.0]])
    assert int(collisions[0]) == 1


@pytest.mark.parametrize("engine", ENGINES)
def test_wrap_pair_is_predicted_again_after_pair_zero_collides(engine):
    # 0 and 1 meet at x = 2 at t = 1 (r = 1: 0 turns back at speed 1); 0 and 3,
    # comoving until then, now meet across the wrap at t = 2.5 (x = 0.5 and
    # 10.5). Without that new prediction 0 would pass through 3.
    state = state_from_arrays([1.0, 3.0, 6.0, 8.0], [1.0, -1.0, 0.0, 1.0], length=10.0)
    result = run(state, 3.0, elastic(), engine=engine)
    assert int(result.collisions[0]) == 2
    np.testing.assert_allclose(result.state.position, [[1.0, 4.0, 6.0, 10.0]], atol=1e-14)
    np.testing.assert_array_equal(result.state.velocity, [[1.0, 1.0, 0.0, -1.0]])
    assert_ordered_by_the_engine(state, result)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("half_speed, elastic_collision", [
    (np.nextafter(0.25, 0.0), True),   # v_rel just below delta = 0.5: r = 1
    (0.25, False),                     # v_rel = delta: r = r0 = 0.2
])
def test_step_restitution_at_delta(engine, half_speed, elastic_collision):
    model = velocity_dependent(r0=0.2, delta=0.5, sigma=math.inf)
    state = state_from_arrays([1.0, 2.0], [half_speed, -half_speed], length=100.0)
    end, collisions = advance(state, 10.0, model, engine=engine)
    r = 1.0 if elastic_collision else 0.2
    assert int(collisions[0]) == 1
    np.testing.assert_allclose(end.velocity, [[-r * half_speed, r * half_speed]], rtol=1e-15)


RELATIVE_SPEEDS = [0.1, 0.5, np.nextafter(1.0, 0.0), 1.0, np.nextafter(1.0, 2.0), 1.5, 2.0, 3.0, 10.0, 1e3,
                   1e7, 1e12]
"""|v_rel| / delta at which r is read off one collision: around delta (the
step), where the formula is between 1 and r0, and far out (saturation)."""


def collide_rows(speeds, model, engine):
    """One collision per row: two particles closing at v_rel = speeds, each row
    starting 0.5 / u before its meeting time so that every row meets at t = 1;
    the state just after, checked to have made exactly one collision per row."""
    x = np.tile([1.0, 1.5], (len(speeds), 1))
    start = 1.0 - 0.5 / speeds
    state = state_from_arrays(x, np.stack([speeds / 2, -speeds / 2], 1), length=1e20, time=start - start.min())
    end, collisions = advance(state, 1.0 - start.min() + 1e-9, model, engine=engine)
    np.testing.assert_array_equal(collisions, 1)
    return end


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("sigma", [0.2, 0.5, 1.0, 3.0, 50.0, math.inf])
@pytest.mark.parametrize("r0", [0.0, 0.5, 1.0])
def test_one_collision_applies_the_restitution_model(engine, sigma, r0):
    """Rows of two particles closing at v_rel = u delta: after the collision
    each moves away at r(u) u / 2, r from the reference's plain-float formula."""
    delta = 1e-3
    speeds = delta * np.asarray(RELATIVE_SPEEDS)
    end = collide_rows(speeds, velocity_dependent(r0, delta, sigma), engine)
    r_of = reference.coefficient(r0, delta, sigma)
    expected = np.array([r_of(u) for u in speeds])
    np.testing.assert_allclose(np.asarray(end.velocity)[:, 1] / (speeds / 2), expected, rtol=0, atol=4 * EPS)


@needs_native
@pytest.mark.parametrize("sigma", [0.2, 0.25, 0.5, 1.0, 2.5, 3.0, 4.0, 10.0, 50.0])
def test_native_r_is_the_reference_r_to_the_bit(sigma):
    """The native kernel and the reference evaluate r(v_rel) by the same rule
    (power_steps) and the same exp and ln (granjax's own, no libm): one collision
    per row gives the reference's velocities bit for bit."""
    delta, r0 = 1e-3, 0.5
    speeds = delta * np.geomspace(0.05, 4.0, 300)
    end = collide_rows(speeds, velocity_dependent(r0, delta, sigma), "native")
    r_of = reference.coefficient(r0, delta, sigma)
    expected = []
    for u in speeds:
        r = r_of(u)
        vi, vj = u / 2, -u / 2
        expected.append([vi * ((1 - r) / 2) + vj * ((1 + r) / 2), vj * ((1 - r) / 2) + vi * ((1 + r) / 2)])
    np.testing.assert_array_equal(np.asarray(end.velocity), expected)


# ------------------------------------------------------------ against the reference


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("n, t, model, unroll", [
    (50, 3.0, velocity_dependent(r0=0.5, delta=0.001, sigma=3.0), 2),
    (120, 3.0, velocity_dependent(r0=0.5, delta=0.3, sigma=math.inf), 2),
    (200, 2.0, velocity_dependent(r0=0.1, delta=0.2, sigma=3.0), 2),
    (500, 1.5, velocity_dependent(r0=0.8, delta=0.004, sigma=math.inf), 8),
    (333, 2.0, velocity_dependent(r0=0.3, delta=0.5, sigma=1.5), 2),
    (97, 4.0, constant(0.7), 2),  # N = 1 mod 32: the wrap pair alone in its block
    (2100, 1.5, velocity_dependent(r0=0.5, delta=0.004, sigma=math.inf), 2),  # two tree levels
])
def test_matches_the_reference_engine(engine, n, t, model, unroll):
    state = initial_state(seed=n, n=n, length=float(n), realizations=2)
    result = run(state, t, model, engine=engine, events_per_turn=unroll)
    x, v = numpy_state(result.state)
    np.testing.assert_array_equal(result.status, Status.OK)
    for r in range(2):
        x_ref, v_ref, count = reference.evolve(*(a[r] for a in numpy_state(state)), n, t, model)
        assert int(result.collisions[r]) == count and count >= n / 2
        np.testing.assert_allclose(x[r], x_ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(v[r], v_ref, rtol=0, atol=1e-9)
    assert_ordered_by_the_engine(state, result)


def test_reference_agrees_with_hand_computed_chain():
    x, v, count = reference.evolve([1.0, 2.0, 4.0], [1.0, 0.0, 0.0], 6.0, 5.0, constant(0.5))
    np.testing.assert_allclose(x, [3.0, 4.25, 4.75], atol=1e-13)
    np.testing.assert_allclose(v, [0.25, 0.1875, 0.5625], atol=1e-15)
    assert count == 2


# ------------------------------------------------------------ invariants


@pytest.mark.parametrize("engine", ENGINES)
def test_elastic_gas_is_free_streaming_of_the_set_of_particles(engine):
    n, length, t = 200, 200.0, 7.0
    state = initial_state(seed=3, n=n, length=length, realizations=2)
    end, collisions = advance(state, t, elastic(), engine=engine)
    assert np.all(np.asarray(collisions) > 3 * n)
    x0, v0 = numpy_state(state)
    x, v = numpy_state(end)
    for r in range(2):
        free = np.mod(x0[r] + v0[r] * t, length)
        by_v0, by_v = np.argsort(v0[r]), np.argsort(v[r])
        np.testing.assert_array_equal(v0[r][by_v0], v[r][by_v])  # r = 1 swaps: energy kept exactly
        offset = np.mod(x[r][by_v] - free[by_v0] + length / 2, length) - length / 2
        np.testing.assert_allclose(offset, 0.0, atol=1e-9)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name", list(DEFAULTS))
def test_conservation_energy_and_order_through_clustering(engine, name):
    start = initial_state(seed=5, n=300, length=300.0, realizations=3)
    p0 = np.asarray(momentum(start))
    energy, current = np.asarray(kinetic_energy(start)), start
    for t in (2.0, 5.0, 12.0, 60.0):
        result = run(current, t, DEFAULTS[name], engine=engine)
        np.testing.assert_array_equal(result.status, Status.OK)
        assert np.all(np.asarray(result.collisions) > 0)
        np.testing.assert_array_equal(result.state.time, t)
        np.testing.assert_allclose(momentum(result.state), p0, atol=1e-11)
        assert np.all(np.asarray(kinetic_energy(result.state)) <= energy * (1 + 1e-12))
        assert_ordered_by_the_engine(current, result)
        current, energy = result.state, np.asarray(kinetic_energy(result.state))
    assert np.all(energy < 0.3 * np.asarray(kinetic_energy(start)))


@pytest.mark.parametrize("engine", ENGINES)
def test_batched_equals_looped_bit_for_bit_through_chaos(engine):
    # long enough for chaos to turn any last-bit difference into different counts
    model = DEFAULTS["sigma 3"]
    state = initial_state(seed=12, n=400, length=400.0, realizations=5)
    end, collisions = advance(state, 30.0, model, engine=engine)
    assert np.all(np.asarray(collisions) > 100 * 400)
    for r in (0, 3):
        alone, count = advance(jax.tree.map(lambda a: a[r:r + 1], state), 30.0, model, engine=engine)
        assert int(count[0]) == int(collisions[r])
        np.testing.assert_array_equal(alone.position[0], end.position[r])
        np.testing.assert_array_equal(alone.velocity[0], end.velocity[r])


def test_portable_coefficient_matches_the_restitution_model():
    v = np.concatenate([np.linspace(-0.05, 0.05, 2001), [1e300, -1e300, np.inf, 0.0, 1e-300]])
    models = [velocity_dependent(0.5, 0.001, 3.0), velocity_dependent(0.1, 0.004, 0.2),
              velocity_dependent(0.5, 1e-12, 50.0), constant(0.3), elastic(), DEFAULTS["sigma inf"]]
    for model in models:
        portable = np.asarray(jax.jit(lambda u: portable_coefficient(model, u))(v))
        np.testing.assert_allclose(portable, np.asarray(model(jax.numpy.asarray(v))), rtol=0, atol=4e-16)
    x = np.linspace(-700.0, 700.0, 10001)
    np.testing.assert_allclose(np.asarray(jax.jit(elementary_exp)(x)), np.exp(x), rtol=5e-16)
    y = np.logspace(-300, 300, 10001)
    np.testing.assert_allclose(np.asarray(jax.jit(elementary_log)(y)), np.log(y), rtol=3e-16, atol=3e-16)


@pytest.mark.parametrize("engine", ENGINES)
def test_stop_and_continue_is_bit_identical_through_a_checkpoint(engine):
    model = DEFAULTS["sigma inf"]
    state = initial_state(seed=2, n=200, length=200.0, realizations=2)
    stops = (1.0, 2.5, 4.0)
    direct = state
    for t in stops:
        direct, _ = advance(direct, t, model, engine=engine)
    resumed, _ = advance(state, stops[0], model, engine=engine)
    for t in stops[1:]:
        x, v, time = (np.array(a) for a in (resumed.position, resumed.velocity, resumed.time))
        resumed, _ = advance(State(jax.numpy.asarray(x), jax.numpy.asarray(v),
                                   jax.numpy.asarray(time), resumed.length), t, model, engine=engine)
    np.testing.assert_array_equal(direct.position, resumed.position)
    np.testing.assert_array_equal(direct.velocity, resumed.velocity)
    # stopping changes only rounding: within a non-chaotic horizon, one go agrees
    once, _ = advance(state, stops[-1], model, engine=engine)
    np.testing.assert_allclose(once.position, direct.position, rtol=0, atol=1e-9)
    # a second call to the same time has nothing left to do
    again, collisions = advance(direct, stops[-1], model, engine=engine)
    np.testing.assert_array_equal(collisions, 0)
    np.testing.assert_array_equal(again.velocity, direct.velocity)


@pytest.mark.parametrize("engine", ENGINES)
def test_realizations_may_start_at_different_times(engine):
    model = DEFAULTS["sigma 3"]
    state = initial_state(seed=4, n=100, length=100.0, realizations=2)
    first, _ = advance(jax.tree.map(lambda a: a[:1], state), 1.0, model, engine=engine)
    mixed = State(jax.numpy.concatenate([first.position, state.position[1:]]),
                  jax.numpy.concatenate([first.velocity, state.velocity[1:]]),
                  jax.numpy.asarray([1.0, 0.0]), state.length)
    end, _ = advance(mixed, 3.0, model, engine=engine)
    np.testing.assert_array_equal(end.time, [3.0, 3.0])
    alone, _ = advance(first, 3.0, model, engine=engine)
    np.testing.assert_allclose(end.position[0], alone.position[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("engine", ENGINES)
def test_run_reports_counts_status_and_order_correction(engine):
    state = initial_state(seed=1, n=100, length=100.0, realizations=2)
    result = run(state, 3.0, DEFAULTS["sigma 3"], engine=engine)
    assert result.ok and result.engine == engine
    np.testing.assert_array_equal(result.status, Status.OK)
    np.testing.assert_array_equal(result.time_reached, 3.0)
    assert result.collisions.dtype == np.int64 and result.contact_predictions.dtype == np.int64
    assert np.asarray(result.order_correction).shape == (2,)
    assert_ordered_by_the_engine(state, result)


# ------------------------------------------------------------ collapse guard: the rule


def cradle(resting=16, length=64.0):
    """Newton's cradle on a ring: one particle at x = 1 moving at 1 hits a block
    of ``resting`` particles at rest in contact at x = 5. Elastic collisions swap
    velocities exactly, so every ``length`` time units (first at t = 4) one burst
    of ``resting`` collisions happens at one instant, each with a contact
    prediction on either side but the first and the last: 2 resting - 2 per burst."""
    return state_from_arrays([1.0] + [5.0] * resting, [1.0] + [0.0] * resting, length)


def spec_verdict(windows, guard):
    """The guard's rule as documented (docs/physics.md), on window counters
    (collisions, contact predictions, particles x clock advance): the index of
    the window it stops at and the status, or (None, OK)."""
    strikes = stalls = 0
    for k, (collisions, contacts, elapsed) in enumerate(windows):
        fast = collisions > guard.max_collision_rate * elapsed
        contact = contacts > guard.max_contact_share * collisions and collisions > guard.contact_rate_floor * elapsed
        strikes = strikes + 1 if fast or contact else 0
        stalls = stalls + 1 if elapsed == 0 else 0
        if stalls >= guard.stall_patience:
            return k, Status.RATE_COLLAPSE
        if (fast or contact) and strikes >= guard.patience:
            return k, Status.CONTACT_COLLAPSE if contact else Status.RATE_COLLAPSE
    return None, Status.OK


def cradle_windows(window, resting=16, length=64.0, bursts=5):
    """The cradle's full windows of ``window`` collisions as counters
    (collisions, contact predictions, particles x clock advance), the clock
    starting at 0."""
    events = [(4.0 + length * burst, 1 if k in (0, resting - 1) else 2)
              for burst in range(bursts) for k in range(resting)]
    windows, clock = [], 0.0
    for start in range(0, len(events) - window + 1, window):
        chunk = events[start:start + window]
        windows.append((window, sum(contacts for _, contacts in chunk), (resting + 1) * (chunk[-1][0] - clock)))
        clock = chunk[-1][0]
    return windows


GUARDS = [
    dict(),                                                          # healthy: nothing flagged
    dict(window=8, stall_patience=1),                                # second window of a burst: no clock advance
    dict(window=4, stall_patience=3),                                # fourth window of a burst: three stalled
    dict(window=4, stall_patience=4),                                # a burst holds only three stalled windows
    dict(window=8, stall_patience=math.inf),                         # stall rule off
    dict(window=8, max_collision_rate=math.inf, stall_patience=1),   # the stall rule without the rate signal
    dict(window=16, contact_rate_floor=0.0, patience=3),             # contact signal, third window
    dict(window=16, contact_rate_floor=0.0, max_contact_share=30 / 16, patience=1),  # at the threshold: not above
    dict(window=16, contact_rate_floor=0.0, max_contact_share=1.87, patience=2),  # just below: flagged
    dict(window=16, contact_rate_floor=0.1, patience=2),             # only the first window is fast enough: reset
    dict(window=16, contact_rate_floor=0.01, patience=2),            # every window: stop at the second
    dict(window=16, max_collision_rate=0.2, patience=1),             # rate: 16 / (17 x 4) = 0.235 in the first
    dict(window=16, max_collision_rate=0.2, patience=2),             # later windows 0.0147: reset
    dict(window=16, max_collision_rate=0.01, patience=4),            # every window fast: the fourth stops
]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("guard", GUARDS, ids=lambda guard: ",".join(f"{k}={v:g}" for k, v in guard.items()) or "default")
def test_guard_decides_by_its_rule_on_constructed_windows(engine, guard):
    # the thresholds of a gas that can collapse (the cradle's elastic gas cannot)
    guard = CollapseGuard(**guard).for_gas(True)
    start = cradle()
    t = 4.0 + 64.0 * 4 + 1.0  # five bursts
    window, status = spec_verdict(cradle_windows(guard.window), guard)
    result = granular.evolve_result(GranularGas(elastic(), engine=engine_named(engine), guard=guard), start, t)
    assert int(result.status[0]) == status
    if window is None:
        assert int(result.collisions[0]) == 5 * 16 and float(result.time_reached[0]) == t
    else:
        collisions = (window + 1) * guard.window
        assert int(result.collisions[0]) == collisions
        assert float(result.time_reached[0]) == 4.0 + 64.0 * ((collisions - 1) // 16)
    assert int(result.contact_predictions[0]) == 15 + 30 * int(result.collisions[0]) // 16


def test_default_patiences_follow_whether_the_gas_can_collapse():
    collapsing = GranularGas(constant(0.5))
    assert collapsing.can_collapse
    assert (collapsing.active_guard.stall_patience, collapsing.active_guard.patience) == (5, 100)
    finite_cascades = [GranularGas(DEFAULTS["sigma 3"]), GranularGas(DEFAULTS["sigma inf"]), GranularGas(elastic()),
                       GranularGas(velocity_dependent(0.5, 1e-12, 0.2)), GranularGas(constant(0.5), elastic_velocity=1e-3),
                       GranularGas(constant(0.5), tc_time=1e-3), GranularGas(constant(0.9), elastic_tolerance=0.2)]
    for gas in finite_cascades:
        assert not gas.can_collapse
        assert (gas.active_guard.stall_patience, gas.active_guard.patience) == (10_000, 10_000)
        assert (gas.describe()["guard_stall_patience"], gas.describe()["guard_patience"]) == (10_000, 10_000)
    assert GranularGas(constant(0.9), elastic_tolerance=0.05).can_collapse
    chosen = GranularGas(DEFAULTS["sigma 3"], guard=CollapseGuard(patience=7)).active_guard
    assert (chosen.stall_patience, chosen.patience) == (10_000, 7)
    with pytest.raises(InputError, match="active_guard"):
        CollapseGuard().values()


@pytest.mark.parametrize("engine", ENGINES)
def test_a_gas_that_cannot_collapse_gets_the_long_patiences(engine):
    # the elastic cradle: the first window of 16 (one burst) runs at 0.235 collisions
    # per particle per unit time, the later ones at 0.0147; windows of 8: the second
    # of each burst has no clock advance
    start, t = cradle(), 4.0 + 64.0 * 4 + 1.0
    run_with = lambda guard: granular.evolve_result(GranularGas(elastic(), engine=engine_named(engine), guard=guard), start, t)
    for guard, ending in [(CollapseGuard(window=16, max_collision_rate=0.01), (Status.OK, 80)),
                          (CollapseGuard(window=16, max_collision_rate=0.01, patience=4), (Status.RATE_COLLAPSE, 64)),
                          (CollapseGuard(window=8), (Status.OK, 80)),
                          (CollapseGuard(window=8, stall_patience=1), (Status.RATE_COLLAPSE, 16))]:
        result = run_with(guard)
        assert (int(result.status[0]), int(result.collisions[0])) == ending


def three_particle_collapse_time(r: Fraction, collisions: int = 120) -> float:
    """The instant the three particles x = (0, 1, 3), v = (1, 0, -1) collapse at
    constant r: the collision times summed exactly in rational arithmetic (the
    two pairs alternate; the tail left after 120 collisions is 2e-17 at r = 0.07,
    where the intervals shrink by 0.74 per collision, and far less below)."""
    x, v, t = [Fraction(0), Fraction(1), Fraction(3)], [Fraction(1), Fraction(0), Fraction(-1)], Fraction(0)
    for _ in range(collisions):
        dt, i = min(((x[i + 1] - x[i]) / (v[i] - v[i + 1]), i) for i in (0, 1) if v[i] > v[i + 1])
        x, t = [a + b * dt for a, b in zip(x, v)], t + dt
        mean, half = (v[i] + v[i + 1]) / 2, (v[i] - v[i + 1]) / 2
        v[i], v[i + 1] = mean - r * half, mean + r * half
    return float(t)


@pytest.mark.parametrize("engine", ENGINES)
def test_three_particle_collapse_below_the_derived_threshold_is_stopped(engine):
    """The middle of three particles bouncing between the outer two collapses
    (infinitely many collisions before a finite time) exactly when r < 7 - 4
    sqrt(3) = 0.0718 (the pair-collision map's eigenvalues; Bernu & Mazighi
    1990, McNamara & Young 1994). In floating point the collision times stop
    advancing, and the guard stops at the stall_patience-th stalled window; above
    the threshold the sequence is finite and reaches t."""
    x, v = [0.0, 1.0, 3.0], [1.0, 0.0, -1.0]
    start = state_from_arrays(x, v, 100.0)
    threshold = 7 - 4 * math.sqrt(3)
    # the stop time against the collapse instant; near the threshold the collision
    # map is nearly marginal and rounding carries the float sequence further off
    for r, tolerance in ((Fraction(1, 50), 1e-12), (Fraction(1, 20), 1e-9), (Fraction(7, 100), 1e-4)):
        assert r < threshold
        result = run(start, 5.0, constant(float(r)), engine=engine, window=8)
        np.testing.assert_array_equal(result.status, Status.RATE_COLLAPSE)
        assert abs(float(result.time_reached[0]) - three_particle_collapse_time(r)) < tolerance
        # at least one window that advanced the clock, then stall_patience = 5 stalled ones
        assert int(result.collisions[0]) % 8 == 0 and int(result.collisions[0]) >= 6 * 8
    for r, collisions in ((0.075, 16), (0.1, 6), (0.2, 4)):
        assert r > threshold
        result = run(start, 5.0, constant(r), engine=engine, window=8)
        np.testing.assert_array_equal(result.status, Status.OK)
        assert int(result.collisions[0]) == collisions == reference.evolve(x, v, 100.0, 5.0, constant(r))[2]


@pytest.mark.parametrize("engine", ENGINES)
def test_collapse_guard_fires_on_strongly_inelastic_gas(engine):
    state = initial_state(seed=1, n=50, length=50.0, realizations=2)
    with pytest.raises(InelasticCollapseError) as caught:
        advance(state, 10.0, constant(0.05), engine=engine)
    error = caught.value
    assert f"realization {error.realization}" in str(error)
    result = run(state, 10.0, constant(0.05), engine=engine)
    assert np.all(np.asarray(result.status) != Status.OK)
    # the error names the first stopped realization with the result's time and count
    assert error.realization == 0
    assert error.time == float(result.time_reached[0]) and error.collisions == int(result.collisions[0])
    # stops come at the end of a full guard window, after at least stall_patience of them
    window, stall_patience = CollapseGuard().window, COLLAPSE_PATIENCE[0]
    assert np.all(np.asarray(result.collisions) % window == 0)
    assert np.all(np.asarray(result.collisions) >= stall_patience * window)
    assert np.all(np.asarray(result.time_reached) < 10.0)
    assert np.all(np.isfinite(np.asarray(result.state.position)))
    assert_ordered_by_the_engine(state, result)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("regularization", [dict(elastic_velocity=0.05), dict(tc_time=0.01)])
def test_a_regularization_runs_through_the_collapse_of_the_exact_model(engine, regularization):
    """Constant r = 0.05, N = 50 collapses (the guard stops both realizations);
    with an elastic velocity or a TC time the same gas reaches t = 10 with the
    reference's collisions, the default guard (a gas that cannot collapse) silent."""
    state = initial_state(seed=1, n=50, length=50.0, realizations=2)
    exact = run(state, 10.0, constant(0.05), engine=engine)
    assert np.all(np.asarray(exact.status) != Status.OK)
    regular = run(state, 10.0, constant(0.05), engine=engine, **regularization)
    np.testing.assert_array_equal(regular.status, Status.OK)
    np.testing.assert_array_equal(regular.time_reached, 10.0)
    law = CollisionLaw.of(constant(0.05), **regularization)
    for r in range(2):
        _, v_ref, count = reference.evolve(*(a[r] for a in numpy_state(state)), 50.0, 10.0, law)
        assert int(regular.collisions[r]) == count
        np.testing.assert_allclose(np.asarray(regular.state.velocity[r]), v_ref, rtol=0, atol=1e-9)
    assert not gas(constant(0.05), **regularization).can_collapse


@pytest.mark.parametrize("engine", ENGINES)
def test_each_signal_alone_stops_collapse(engine):
    state = initial_state(seed=1, n=50, length=50.0, realizations=1)
    rate = run(state, 10.0, constant(0.05), engine=engine, max_contact_share=math.inf)
    np.testing.assert_array_equal(rate.status, Status.RATE_COLLAPSE)
    contact = run(state, 10.0, constant(0.05), engine=engine, max_collision_rate=math.inf, stall_patience=math.inf,
                  window=10_000, patience=20)
    np.testing.assert_array_equal(contact.status, Status.CONTACT_COLLAPSE)
    assert int(contact.collisions[0]) >= 20 * 10_000 and int(contact.collisions[0]) % 10_000 == 0


@pytest.mark.parametrize("name", list(DEFAULTS))
def test_collapse_guard_silent_on_the_papers_parameters_and_dense_clusters(name):
    # windows ten times smaller than the default (noisier), so the guard is
    # evaluated tens of times, through dense clusters
    state = initial_state(seed=7, n=1000, length=1000.0, realizations=2)
    window = CollapseGuard().window // 10
    result = run(state, 40.0, DEFAULTS[name], window=window)
    np.testing.assert_array_equal(result.status, Status.OK)
    assert np.all(np.asarray(result.collisions) > 20 * window)
    share = np.asarray(result.contact_predictions) / np.asarray(result.collisions)
    assert np.all(share < 0.5 * CollapseGuard().max_contact_share)


# ------------------------------------------------------------ validation


@pytest.mark.parametrize("make", [
    lambda: JaxEngine(events_per_turn=0), lambda: JaxEngine(events_per_turn=True),
    lambda: JaxEngine(portable_math="yes"), lambda: granular.NativeEngine(threads=0),
    lambda: CollapseGuard(window=1.5), lambda: CollapseGuard(max_contact_share=0),
    lambda: CollapseGuard(max_collision_rate=-1.0), lambda: CollapseGuard(contact_rate_floor=-1.0),
    lambda: CollapseGuard(contact_rate_floor=math.inf), lambda: CollapseGuard(patience=0),
    lambda: CollapseGuard(patience=2.5), lambda: CollapseGuard(stall_patience=0),
    lambda: CollapseGuard(stall_patience=1.5),
    lambda: GranularGas(DEFAULTS["sigma 3"], elastic_tolerance=0.0),
    lambda: GranularGas(DEFAULTS["sigma 3"], elastic_tolerance=2.0),
    lambda: GranularGas(DEFAULTS["sigma 3"], elastic_velocity=0.0),
    lambda: GranularGas(DEFAULTS["sigma 3"], elastic_velocity=-1e-3),
    lambda: GranularGas(DEFAULTS["sigma 3"], elastic_velocity=math.inf),
    lambda: GranularGas(DEFAULTS["sigma 3"], elastic_velocity=math.nan),
    lambda: GranularGas(DEFAULTS["sigma 3"], tc_time=0.0),
    lambda: GranularGas(DEFAULTS["sigma 3"], tc_time=-1.0),
    lambda: GranularGas(DEFAULTS["sigma 3"], tc_time=math.inf),
    lambda: GranularGas(DEFAULTS["sigma 3"], engine="gpu"),
    lambda: GranularGas(DEFAULTS["sigma 3"], guard=dict(window=10)),
    lambda: GranularGas(0.5),
])
def test_bad_options_raise_input_error(make):
    with pytest.raises(InputError):
        make()


def test_describe_is_plain_scalars_and_provenance_names_the_engine():
    described = GranularGas(DEFAULTS["sigma 3"], elastic_tolerance=1e-3, engine=JaxEngine(2)).describe()
    assert described["elastic_tolerance"] == 1e-3 and described["engine"] == "jax"
    assert described["events_per_turn"] == 2 and described["guard_patience"] == 10_000
    assert GranularGas(DEFAULTS["sigma 3"]).describe()["elastic_tolerance"] == -1.0
    assert GranularGas(DEFAULTS["sigma 3"]).describe()["elastic_velocity"] == 0.0
    assert GranularGas(DEFAULTS["sigma 3"], elastic_velocity=1e-6).describe()["elastic_velocity"] == 1e-6
    assert GranularGas(DEFAULTS["sigma 3"]).describe()["tc_time"] == 0.0
    assert GranularGas(DEFAULTS["sigma 3"], tc_time=1e-4).describe()["tc_time"] == 1e-4
    assert all(isinstance(value, (int, float, str)) for value in described.values())
    assert GranularGas(DEFAULTS["sigma 3"], engine=JaxEngine(2)).provenance() == dict(
        engine_used="jax", events_per_turn=2, portable_math=1)


def test_every_status_has_a_label_and_a_message():
    for status in Status:
        assert status.message.startswith(status.label) and status.label == status.name.lower().replace("_", " ")


@pytest.mark.parametrize("engine", ENGINES)
def test_bad_arguments_raise_input_error_and_change_nothing(engine):
    state = initial_state(seed=1, n=20, length=20.0)
    before = np.array(state.position)
    for t in (-1.0, math.nan, math.inf, "soon"):
        with pytest.raises(InputError):
            advance(state, t, DEFAULTS["sigma 3"], engine=engine)
    np.testing.assert_array_equal(state.position, before)


@pytest.mark.parametrize("engine", ENGINES)
def test_elastic_tolerance_turns_nearly_elastic_collisions_elastic(engine):
    model = velocity_dependent(r0=0.5, delta=1.0, sigma=3.0)
    state = state_from_arrays([1.0, 2.0], [0.05, -0.05], length=100.0)
    exact, _ = advance(state, 10.0, model, engine=engine)
    assert float(exact.velocity[0, 0]) > -0.1 * (1 - 0.0011)
    approximate, _ = advance(state, 10.0, model, engine=engine, elastic_tolerance=1e-2)
    np.testing.assert_array_equal(approximate.velocity, [[-0.05, 0.05]])


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("speed, elastic", [(0.05, True), (0.0500001, False)])
def test_elastic_velocity_makes_slow_collisions_elastic(engine, speed, elastic):
    """v_e = 0.1: a head-on pair at |v_rel| = 2 speed just below v_e exchanges
    velocities; just above it, it collides with r(v_rel)."""
    model = constant(0.5)
    state = state_from_arrays([1.0, 2.0], [speed, -speed], length=100.0)
    after, collisions = advance(state, 20.0, model, engine=engine, elastic_velocity=0.1000001)
    assert int(collisions[0]) == 1
    if elastic:
        np.testing.assert_array_equal(after.velocity, [[-speed, speed]])
    else:
        np.testing.assert_allclose(after.velocity, [[-speed / 2, speed / 2]], rtol=1e-15)


@pytest.mark.parametrize("engine", ENGINES + ["reference"])
@pytest.mark.parametrize("option, value, speed, after", [
    ("elastic_velocity", 0.25, 0.125, -0.0625),    # |v_rel| = v_e: not below it, r0 = 0.5
    ("elastic_velocity", 0.25, 0.0625, -0.0625),   # below: elastic, the pair swaps
    ("elastic_tolerance", 0.25, 0.125, -0.09375),  # 1 - r = eps with r = 0.75: not below it
    ("elastic_tolerance", 0.25 + 2**-20, 0.125, -0.125),
])
def test_each_threshold_is_strict_at_equality(engine, option, value, speed, after):
    """A head-on pair at +-speed with r = 0.5 (v_e) or 0.75 (tolerance), dyadic
    numbers: a collision exactly at a threshold is not made elastic."""
    law = constant(0.5 if option == "elastic_velocity" else 0.75)
    if engine == "reference":
        _, v, count = reference.evolve(np.array([1.0, 2.0]), np.array([speed, -speed]), 100.0, 20.0,
                                       CollisionLaw.of(law, **{option: value}))
    else:
        state = state_from_arrays([1.0, 2.0], [speed, -speed], length=100.0)
        end, collisions = advance(state, 20.0, law, engine=engine, **{option: value})
        v, count = np.asarray(end.velocity[0]), int(collisions[0])
    assert count == 1
    np.testing.assert_array_equal(v, [after, -after])


TC_EQUALITY = dict(x=[0.0, 1.0, 3.25, 50.0], v=[1.0, 0.0, -1.25, 0.0], length=100.0)
"""a hits b at t = 1 (r = 0.5: a moves on at 1/4, b at 3/4); b hits c (at -5/4)
at t = 3/2 exactly, 1/2 after b's first collision; all dyadic."""


@pytest.mark.parametrize("engine", ENGINES + ["reference"])
@pytest.mark.parametrize("tc_time, elastic", [(0.5, False), (0.5 + 2**-20, True)])
def test_the_tc_model_is_strict_at_equality(engine, tc_time, elastic):
    """A collision exactly t_c after the last one of a particle is inelastic,
    one a little sooner elastic."""
    expected = [0.25, -1.25, 0.75, 0.0] if elastic else [0.25, -0.75, 0.25, 0.0]
    if engine == "reference":
        _, v, count = reference.evolve(TC_EQUALITY["x"], TC_EQUALITY["v"], 100.0, 1.625,
                                       CollisionLaw.of(constant(0.5), tc_time=tc_time))
    else:
        end, collisions = advance(state_from_arrays(**TC_EQUALITY), 1.625, constant(0.5), engine=engine,
                                  tc_time=tc_time)
        v, count = np.asarray(end.velocity[0]), int(collisions[0])
    assert count == 2
    np.testing.assert_array_equal(v, expected)


def test_reference_elastic_velocity_conserves_energy_below_the_floor():
    """v_e above every |v_rel|: the reference gas is elastic, r = 1 exchanges velocities."""
    state = initial_state(seed=3, n=50, length=50.0)
    x0, v0 = numpy_state(state)
    _, v, count = reference.evolve(x0[0], v0[0], 50.0, 5.0, CollisionLaw.of(constant(0.1), elastic_velocity=1e3))
    assert count > 25
    np.testing.assert_array_equal(np.sort(v), np.sort(v0[0]))


TC_CHAIN = dict(x=[0.0, 1.0, 3.0, 50.0], v=[1.0, 0.0, 0.0, 0.0], length=100.0)
"""a hits b at t = 1 (r = 0.5: a moves on at 1/4, b at 3/4); b hits c at t = 1 + 2 / (3/4)
= 11/3, 8/3 after b's first collision; d never collides."""


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("tc_time, elastic", [(3.0, True), (2.5, False)])
@pytest.mark.parametrize("stops", [(5.0,), (2.0, 5.0)])
def test_tc_model_makes_a_collision_soon_after_the_last_elastic(engine, tc_time, elastic, stops):
    """The TC model on a hand-computed chain, in one call and in two (the
    memory travels in ``State.last_collision``)."""
    state = state_from_arrays(**TC_CHAIN)
    for stop in stops:
        state, _ = advance(state, stop, constant(0.5), engine=engine, tc_time=tc_time)
    expected = [0.25, 0.0, 0.75, 0.0] if elastic else [0.25, 0.75 / 4, 0.75 * 3 / 4, 0.0]
    np.testing.assert_allclose(state.velocity, [expected], rtol=1e-14, atol=0)
    np.testing.assert_allclose(state.last_collision, [[1.0, 11 / 3, 11 / 3, -math.inf]], rtol=1e-14)
    x_ref, v_ref, count = reference.evolve(TC_CHAIN["x"], TC_CHAIN["v"], 100.0, 5.0,
                                           CollisionLaw.of(constant(0.5), tc_time=tc_time))
    assert count == 2
    np.testing.assert_allclose(state.velocity[0], v_ref, rtol=1e-14)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("model, regularization", [
    (velocity_dependent(r0=0.5, delta=0.001, sigma=0.2), dict(elastic_velocity=0.3)),
    (velocity_dependent(r0=0.1, delta=0.01, sigma=3.0), dict(elastic_velocity=0.5)),
    (velocity_dependent(r0=0.5, delta=0.004, sigma=math.inf), dict(elastic_velocity=0.2)),
    (velocity_dependent(r0=0.5, delta=0.001, sigma=0.2), dict(tc_time=0.05)),
    (velocity_dependent(r0=0.1, delta=0.01, sigma=3.0), dict(tc_time=0.2)),
    (velocity_dependent(r0=0.5, delta=0.004, sigma=math.inf), dict(tc_time=0.1)),
    (velocity_dependent(r0=0.5, delta=0.5, sigma=3.0), dict(elastic_tolerance=0.2)),
])
def test_regularized_gas_matches_the_reference_engine(engine, model, regularization):
    """Both engines against the reference with v_e near the typical |v_rel|, t_c
    near the mean free time or an elastic tolerance that reaches r(v_rel) at
    typical |v_rel| (many collisions made elastic), in one call and split
    in two (the TC memory crosses the split), and the invariants: momentum,
    energy never increasing."""
    n, t = 200, 2.0
    state = initial_state(seed=11, n=n, length=float(n), realizations=2)
    whole = run(state, t, model, engine=engine, **regularization)
    half = run(state, t / 2, model, engine=engine, **regularization)
    split = run(half.state, t, model, engine=engine, **regularization)
    exact = run(state, t, model, engine=engine)
    for result in (whole, split):
        np.testing.assert_array_equal(result.status, Status.OK)
        x, v = numpy_state(result.state)
        for r in range(2):
            x_ref, v_ref, count = reference.evolve(*(a[r] for a in numpy_state(state)), n, t,
                                                   CollisionLaw.of(model, **regularization))
            assert int(whole.collisions[r]) == count and int(half.collisions[r] + split.collisions[r]) == count
            np.testing.assert_allclose(x[r], x_ref, rtol=0, atol=1e-9)
            np.testing.assert_allclose(v[r], v_ref, rtol=0, atol=1e-9)
    assert not np.array_equal(numpy_state(whole.state)[1], numpy_state(exact.state)[1])
    assert (whole.state.last_collision is None) == ("tc_time" not in regularization)
    assert exact.state.last_collision is None
    np.testing.assert_allclose(momentum(whole.state), momentum(state), atol=1e-12)
    assert np.all(kinetic_energy(whole.state) <= kinetic_energy(state))


@pytest.mark.parametrize("engine", ENGINES)
def test_tc_realizations_at_different_times_split_into_rows(engine):
    """Realizations of the TC model at times 1, 1.5 and 2 (each with its own
    memory) advanced to t = 4 together, row by row, and through simulate in
    chunks of one: the same bits, and each row the reference's collisions."""
    law = dict(tc_time=0.3)
    model = velocity_dependent(0.5, 0.1, 3.0)
    start = initial_state(seed=5, n=40, length=40.0, realizations=3)
    advanced = [advance(State(start.position[r:r + 1], start.velocity[r:r + 1], start.time[r:r + 1], 40.0),
                        1.0 + 0.5 * r, model, engine=engine, **law) for r in range(3)]
    rows = [row for row, _ in advanced]
    stack = lambda name: jnp.concatenate([getattr(row, name) for row in rows])
    state = State(stack("position"), stack("velocity"), stack("time"), 40.0, stack("last_collision"))
    together = run(state, 4.0, model, engine=engine, **law)
    x0, v0 = numpy_state(start)
    for r, row in enumerate(rows):
        alone = run(row, 4.0, model, engine=engine, **law)
        np.testing.assert_array_equal(together.state.position[r], alone.state.position[0])
        np.testing.assert_array_equal(together.state.velocity[r], alone.state.velocity[0])
        np.testing.assert_array_equal(together.state.last_collision[r], alone.state.last_collision[0])
        assert int(together.collisions[r]) == int(alone.collisions[0])
        _, v_ref, count = reference.evolve(x0[r], v0[r], 40.0, 4.0, CollisionLaw.of(model, **law))
        assert count == int(advanced[r][1][0]) + int(together.collisions[r])
        np.testing.assert_allclose(np.asarray(together.state.velocity[r]), v_ref, rtol=0, atol=1e-9)
    saveat = granjax.SaveAt((3.0, 4.0), "rho2", boxes=4, state=True)
    gas_tc = gas(model, engine=engine, **law)
    whole = granjax.simulate(gas_tc, state, saveat)
    split = granjax.simulate(gas_tc, state, saveat, realization_chunk=1)
    for name in whole.data_vars:
        np.testing.assert_array_equal(whole[name].values, split[name].values, err_msg=name)
    np.testing.assert_array_equal(whole["velocity"].values[:, -1], np.asarray(together.state.velocity))


def test_status_codes_agree_with_the_c_header():
    header = (Path(granular.__file__).parent / "native" / "granular_core.h").read_text()
    codes = dict(re.findall(r"GJ_([A-Z_]+) = (\d+)", header))
    assert {name: int(code) for name, code in codes.items()} == {status.name: int(status) for status in Status}


def test_no_memory_status_raises_a_resource_error():
    state = initial_state(0, 20, 20.0, 1)
    result = granular.EngineResult(state, np.zeros(1, np.int64), np.zeros(1, np.int64),
                                   np.array([Status.NO_MEMORY], np.int32), np.zeros(1), "native", np.zeros(1))
    with pytest.raises(ResourceError, match="out of memory in realization 0.*--realization-chunk"):
        result.raise_for_status()


def test_a_fault_status_raises_an_error_that_names_the_bug_and_the_way_around_it():
    state = initial_state(0, 20, 20.0, 2)
    result = granular.EngineResult(state, np.zeros(2, np.int64), np.zeros(2, np.int64),
                                   np.array([Status.OK, Status.FAULT], np.int32), np.zeros(2), "ghost", np.zeros(2))
    with pytest.raises(GranjaxError, match="ghost engine stopped in realization 1.*a bug in granjax.*engine='native'"):
        result.raise_for_status()

# ------------------------------------------------------------ early-time physics


def test_nearly_elastic_gas_cools_like_haff_before_clustering():
    # 1D Haff law: T(t) = T0 / (1 + t / tau)^2, 1 / tau = (1 - r^2) n sqrt(T0 / pi)
    r, n = 0.99, 1000
    state = initial_state(seed=9, n=n, length=float(n), realizations=2)
    temperature0 = 2 * np.asarray(kinetic_energy(state))
    tau = math.sqrt(math.pi) / ((1 - r**2) * np.sqrt(temperature0))
    current = state
    for t in (10.0, 30.0):
        current, _ = advance(current, t, constant(r))
        haff = temperature0 / (1 + t / tau) ** 2
        np.testing.assert_allclose(2 * np.asarray(kinetic_energy(current)), haff, rtol=0.05)


def density_second_moment(state):
    """<rho^2> with boxes of length 1, averaged over realizations (numpy)."""
    boxes = int(round(state.length))
    index = np.floor(np.mod(np.asarray(state.position), state.length)).astype(int) % boxes
    return np.mean([np.mean(np.bincount(row, minlength=boxes) ** 2.0) for row in index])


def test_density_fluctuations_follow_the_sticky_gas_at_intermediate_times():
    n, t = 1000, 40.0
    state = initial_state(seed=21, n=n, length=float(n), realizations=4)
    granular_end, _ = advance(state, t, velocity_dependent(r0=0.5, delta=0.001, sigma=math.inf))
    sticky_end, _ = sticky.evolve(state, t)
    g, s = density_second_moment(granular_end), density_second_moment(sticky_end)
    assert density_second_moment(state) < 0.5 * s
    assert abs(g / s - 1) < 0.25
