"""The exact event-driven granular gas (granjax.granular, on the JAX engine)
against hand-computed collisions, the numpy reference engine, conservation laws
and early-time physics."""

import math
import re
from pathlib import Path

import jax
import numpy as np
import pytest

from granjax import (CollapseGuard, GranularGas, InelasticCollapseError, InputError, JaxEngine, ResourceError,
                     Status, initial_state, state_from_arrays, sticky)
from granjax import granular
from granjax.reference import granular as reference
from granjax.restitution import (constant, elastic, elementary_exp, elementary_log, portable_coefficient,
                                 velocity_dependent)
from granjax.state import State, kinetic_energy, momentum, ring_order_preserved

# two events a turn compile faster; the default unrolling is checked against the reference
JAX = JaxEngine(events_per_turn=2)
DEFAULTS = {
    "sigma 3": velocity_dependent(r0=0.5, delta=0.001, sigma=3.0),
    "sigma inf": velocity_dependent(r0=0.5, delta=0.004, sigma=math.inf),
}


def gas(restitution, events_per_turn=2, elastic_tolerance=None, **guard):
    """The granular gas on the JAX engine, with guard fields overridden by ``guard``."""
    return GranularGas(restitution, elastic_tolerance, JaxEngine(events_per_turn), CollapseGuard(**guard))


def advance(state, t, restitution, **options):
    """``GranularGas.evolve``: raises on collapse."""
    return gas(restitution, **options).evolve(state, t)


def run(state, t, restitution, **options):
    """``granjax.granular.advance``: the status per realization."""
    return granular.advance(gas(restitution, **options), state, t)


def numpy_state(state):
    return np.asarray(state.position), np.asarray(state.velocity)


# ------------------------------------------------------------ hand-computed


def test_two_particles_collide_then_meet_again_across_the_wrap():
    state = state_from_arrays([1.0, 3.0], [1.0, -1.0], length=10.0)
    # t = 1: meet at x = 2; r = 0.5 gives u = (-0.5, 0.5). Apart by 10 around the
    # ring at closing speed 1: the wrap pair meets at t = 11 (x = -3 and 7).
    mid, collisions = advance(state, 5.0, constant(0.5))
    np.testing.assert_allclose(mid.position, [[0.0, 4.0]], atol=1e-14)
    np.testing.assert_allclose(mid.velocity, [[-0.5, 0.5]], atol=1e-15)
    assert int(collisions[0]) == 1 and float(mid.time[0]) == 5.0
    end, collisions = advance(mid, 12.0, constant(0.5))
    np.testing.assert_allclose(end.position, [[-2.75, 6.75]], atol=1e-13)
    np.testing.assert_allclose(end.velocity, [[0.25, -0.25]], atol=1e-15)
    assert int(collisions[0]) == 1


def test_three_particles_inelastic_chain():
    # r = 0.5: 0 hits 1 at t = 1 (u = 1/4, 3/4); 1 hits 2 at t = 11/3 (3/16, 9/16);
    # next meetings at t = 18.6 (wrap) and 25, after t = 5.
    state = state_from_arrays([1.0, 2.0, 4.0], [1.0, 0.0, 0.0], length=6.0)
    end, collisions = advance(state, 5.0, constant(0.5))
    np.testing.assert_allclose(end.position, [[3.0, 4.25, 4.75]], atol=1e-13)
    np.testing.assert_allclose(end.velocity, [[0.25, 0.1875, 0.5625]], atol=1e-15)
    assert int(collisions[0]) == 2


def test_three_particles_elastic_exchanges():
    # r = 1 swaps velocities: collisions at t = 1 (x = 2), 1.5 (x = 2.5), 2 (x = 2).
    state = state_from_arrays([1.0, 2.0, 4.0], [1.0, 0.0, -1.0], length=6.0)
    end, collisions = advance(state, 2.5, elastic())
    np.testing.assert_allclose(end.position, [[1.5, 2.0, 3.5]], atol=1e-14)
    np.testing.assert_array_equal(end.velocity, [[-1.0, 0.0, 1.0]])
    assert int(collisions[0]) == 3


@pytest.mark.parametrize("half_speed, elastic_collision", [
    (np.nextafter(0.25, 0.0), True),   # v_rel just below delta = 0.5: r = 1
    (0.25, False),                     # v_rel = delta: r = r0 = 0.2
])
def test_step_restitution_at_delta(half_speed, elastic_collision):
    model = velocity_dependent(r0=0.2, delta=0.5, sigma=math.inf)
    state = state_from_arrays([1.0, 2.0], [half_speed, -half_speed], length=100.0)
    end, collisions = advance(state, 10.0, model)
    r = 1.0 if elastic_collision else 0.2
    assert int(collisions[0]) == 1
    np.testing.assert_allclose(end.velocity, [[-r * half_speed, r * half_speed]], rtol=1e-15)


def test_wrap_pair_collision_and_unwrapped_order():
    # particle 1 near L moves right, particle 0 near 0 moves left: they meet across the wrap
    state = state_from_arrays([0.5, 9.0], [-1.0, 1.0], length=10.0)
    end, collisions = advance(state, 2.0, constant(0.0))
    # meet at t = 0.75 at x = 9.75 (0 at -0.25), stick together with u = 0
    np.testing.assert_allclose(end.position, [[-0.25, 9.75]], atol=1e-14)
    np.testing.assert_array_equal(end.velocity, [[0.0, 0.0]])
    assert int(collisions[0]) == 1
    assert bool(ring_order_preserved(end)[0])


# ------------------------------------------------------------ against the reference


@pytest.mark.parametrize("n, t, model, unroll", [
    (50, 3.0, velocity_dependent(r0=0.5, delta=0.001, sigma=3.0), 2),
    (120, 3.0, velocity_dependent(r0=0.5, delta=0.3, sigma=math.inf), 2),
    (200, 2.0, velocity_dependent(r0=0.1, delta=0.2, sigma=3.0), 2),
    (500, 1.5, velocity_dependent(r0=0.8, delta=0.004, sigma=math.inf), 8),
    (333, 2.0, velocity_dependent(r0=0.3, delta=0.5, sigma=1.5), 2),
    (97, 4.0, constant(0.7), 2),  # N = 1 mod 32: the wrap pair alone in its block
    (2100, 1.5, velocity_dependent(r0=0.5, delta=0.004, sigma=math.inf), 2),  # two tree levels
])
def test_matches_the_reference_engine(n, t, model, unroll):
    state = initial_state(seed=n, n=n, length=float(n), realizations=2)
    end, collisions = advance(state, t, model, events_per_turn=unroll)
    x, v = numpy_state(end)
    for r in range(2):
        x_ref, v_ref, count = reference.evolve(*(a[r] for a in numpy_state(state)), n, t, model)
        assert int(collisions[r]) == count and count >= n / 2
        np.testing.assert_allclose(x[r], x_ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(v[r], v_ref, rtol=0, atol=1e-9)


def test_reference_agrees_with_hand_computed_chain():
    x, v, count = reference.evolve([1.0, 2.0, 4.0], [1.0, 0.0, 0.0], 6.0, 5.0, constant(0.5))
    np.testing.assert_allclose(x, [3.0, 4.25, 4.75], atol=1e-13)
    assert count == 2


# ------------------------------------------------------------ invariants


def test_elastic_gas_is_free_streaming_of_the_set_of_particles():
    n, length, t = 200, 200.0, 7.0
    state = initial_state(seed=3, n=n, length=length, realizations=2)
    end, collisions = advance(state, t, elastic())
    assert np.all(np.asarray(collisions) > 3 * n)
    np.testing.assert_allclose(kinetic_energy(end), kinetic_energy(state), rtol=1e-13)
    x0, v0 = numpy_state(state)
    x, v = numpy_state(end)
    for r in range(2):
        free = np.mod(x0[r] + v0[r] * t, length)
        by_v0, by_v = np.argsort(v0[r]), np.argsort(v[r])
        np.testing.assert_array_equal(v0[r][by_v0], v[r][by_v])
        offset = np.mod(x[r][by_v] - free[by_v0] + length / 2, length) - length / 2
        np.testing.assert_allclose(offset, 0.0, atol=1e-9)


@pytest.mark.parametrize("name", list(DEFAULTS))
def test_conservation_energy_and_order(name):
    state = initial_state(seed=5, n=300, length=300.0, realizations=3)
    energy, current = np.asarray(kinetic_energy(state)), state
    for t in (2.0, 5.0, 12.0):
        current, collisions = advance(current, t, DEFAULTS[name])
        assert np.all(np.asarray(collisions) > 0)
        np.testing.assert_allclose(momentum(current), 0.0, atol=1e-11)
        assert np.all(np.asarray(kinetic_energy(current)) <= energy)
        assert np.all(np.asarray(ring_order_preserved(current)))
        np.testing.assert_array_equal(current.time, t)
        energy = np.asarray(kinetic_energy(current))


def test_batched_equals_looped_and_same_seed_same_bits():
    model = DEFAULTS["sigma 3"]
    state = initial_state(seed=11, n=150, length=150.0, realizations=4)
    end, collisions = advance(state, 6.0, model)
    again, collisions_again = advance(state, 6.0, model)
    np.testing.assert_array_equal(end.position, again.position)
    np.testing.assert_array_equal(end.velocity, again.velocity)
    np.testing.assert_array_equal(collisions, collisions_again)
    for r in range(4):
        one = jax.tree.map(lambda a: a[r:r + 1], state)
        alone, count = advance(one, 6.0, model)
        assert int(count[0]) == int(collisions[r])
        np.testing.assert_allclose(alone.position[0], end.position[r], rtol=0, atol=1e-12)
        np.testing.assert_allclose(alone.velocity[0], end.velocity[r], rtol=0, atol=1e-12)


def test_batched_equals_looped_bit_for_bit_through_chaos():
    # long enough for chaos to turn any last-bit difference into different counts
    model = DEFAULTS["sigma 3"]
    state = initial_state(seed=12, n=400, length=400.0, realizations=5)
    end, collisions = advance(state, 30.0, model)
    assert np.all(np.asarray(collisions) > 100 * 400)
    for r in (0, 3):
        alone, count = advance(jax.tree.map(lambda a: a[r:r + 1], state), 30.0, model)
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


def test_stop_and_continue_is_bit_identical_through_a_checkpoint():
    model = DEFAULTS["sigma inf"]
    state = initial_state(seed=2, n=200, length=200.0, realizations=2)
    stops = (1.0, 2.5, 4.0)
    direct = state
    for t in stops:
        direct, _ = advance(direct, t, model)
    resumed, _ = advance(state, stops[0], model)
    for t in stops[1:]:
        x, v, time = (np.array(a) for a in (resumed.position, resumed.velocity, resumed.time))
        resumed, _ = advance(State(jax.numpy.asarray(x), jax.numpy.asarray(v),
                                   jax.numpy.asarray(time), resumed.length), t, model)
    np.testing.assert_array_equal(direct.position, resumed.position)
    np.testing.assert_array_equal(direct.velocity, resumed.velocity)
    # stopping changes only rounding: within a non-chaotic horizon, one go agrees
    once, _ = advance(state, stops[-1], model)
    np.testing.assert_allclose(once.position, direct.position, rtol=0, atol=1e-9)


def test_realizations_may_start_at_different_times():
    model = DEFAULTS["sigma 3"]
    state = initial_state(seed=4, n=100, length=100.0, realizations=2)
    first, _ = advance(jax.tree.map(lambda a: a[:1], state), 1.0, model)
    mixed = State(jax.numpy.concatenate([first.position, state.position[1:]]),
                  jax.numpy.concatenate([first.velocity, state.velocity[1:]]),
                  jax.numpy.asarray([1.0, 0.0]), state.length)
    end, _ = advance(mixed, 3.0, model)
    np.testing.assert_array_equal(end.time, [3.0, 3.0])
    alone, _ = advance(first, 3.0, model)
    np.testing.assert_allclose(end.position[0], alone.position[0], rtol=0, atol=1e-12)


def test_run_reports_counts_and_status():
    state = initial_state(seed=1, n=100, length=100.0, realizations=2)
    result = run(state, 3.0, DEFAULTS["sigma 3"])
    assert result.ok
    np.testing.assert_array_equal(result.status, Status.OK)
    np.testing.assert_array_equal(result.time_reached, 3.0)
    assert result.collisions.dtype == np.int64 and np.all(np.asarray(result.contact_predictions) >= 0)


# ------------------------------------------------------------ collapse guard


def test_collapse_guard_fires_on_strongly_inelastic_gas():
    state = initial_state(seed=1, n=50, length=50.0, realizations=2)
    with pytest.raises(InelasticCollapseError) as caught:
        advance(state, 10.0, constant(0.05))
    error = caught.value
    assert error.realization in (0, 1) and 0 < error.time < 10.0 and error.collisions > 0
    assert f"realization {error.realization}" in str(error)
    result = run(state, 10.0, constant(0.05))
    assert np.all(np.asarray(result.status) != Status.OK)
    assert np.all(np.asarray(result.time_reached) < 10.0)
    assert np.all(np.asarray(ring_order_preserved(result.state)))
    assert np.all(np.isfinite(np.asarray(result.state.position)))


def test_rate_cap_alone_also_stops_collapse():
    state = initial_state(seed=1, n=50, length=50.0, realizations=1)
    result = run(state, 10.0, constant(0.05), max_contact_share=math.inf)
    np.testing.assert_array_equal(result.status, Status.RATE_COLLAPSE)


def test_contact_signal_alone_stops_collapse_after_its_patience():
    state = initial_state(seed=1, n=50, length=50.0, realizations=1)
    result = run(state, 10.0, constant(0.05), max_collision_rate=math.inf, window=10_000, patience=20)
    np.testing.assert_array_equal(result.status, Status.CONTACT_COLLAPSE)
    assert int(result.collisions[0]) >= 20 * 10_000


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


def test_contact_signal_ignores_a_slow_burst_of_contacts():
    # a healthy burst with 1-2 contact predictions per collision in one window of
    # 1e5 collisions (r0 0.5, sigma 3, delta 0.001, N = 5000, t = 35.46)
    start = jax.tree.map(lambda a: a[1:2], initial_state(seed=0, n=5000, length=5000.0,
                                                           realizations=2))
    result = run(start, 36.0, DEFAULTS["sigma 3"])
    np.testing.assert_array_equal(result.status, Status.OK)
    # either the rate floor or the patience alone lets it through
    np.testing.assert_array_equal(run(start, 36.0, DEFAULTS["sigma 3"], contact_rate_floor=0.0).status, Status.OK)
    np.testing.assert_array_equal(run(start, 36.0, DEFAULTS["sigma 3"], contact_rate_floor=0.0, patience=1).status,
                                  Status.CONTACT_COLLAPSE)


# ------------------------------------------------------------ validation


@pytest.mark.parametrize("make", [
    lambda: JaxEngine(events_per_turn=0), lambda: JaxEngine(events_per_turn=True),
    lambda: JaxEngine(portable_math="yes"), lambda: granular.NativeEngine(threads=0),
    lambda: CollapseGuard(window=1.5), lambda: CollapseGuard(max_contact_share=0),
    lambda: CollapseGuard(max_collision_rate=-1.0), lambda: CollapseGuard(contact_rate_floor=-1.0),
    lambda: CollapseGuard(contact_rate_floor=math.inf), lambda: CollapseGuard(patience=0),
    lambda: CollapseGuard(patience=2.5),
    lambda: GranularGas(DEFAULTS["sigma 3"], elastic_tolerance=0.0),
    lambda: GranularGas(DEFAULTS["sigma 3"], elastic_tolerance=2.0),
    lambda: GranularGas(DEFAULTS["sigma 3"], engine="gpu"),
    lambda: GranularGas(DEFAULTS["sigma 3"], guard=dict(window=10)),
    lambda: GranularGas(0.5),
])
def test_bad_options_raise_input_error(make):
    with pytest.raises(InputError):
        make()


def test_describe_is_plain_scalars_and_provenance_names_the_engine():
    described = GranularGas(DEFAULTS["sigma 3"], elastic_tolerance=1e-3, engine=JAX).describe()
    assert described["elastic_tolerance"] == 1e-3 and described["engine"] == "jax"
    assert described["events_per_turn"] == 2 and described["guard_patience"] == 100
    assert GranularGas(DEFAULTS["sigma 3"]).describe()["elastic_tolerance"] == -1.0
    assert all(isinstance(value, (int, float, str)) for value in described.values())
    assert GranularGas(DEFAULTS["sigma 3"], engine=JAX).provenance() == dict(
        engine_used="jax", events_per_turn=2, portable_math=1)


def test_every_status_has_a_label_and_a_message():
    for status in Status:
        assert status.message.startswith(status.label) and status.label == status.name.lower().replace("_", " ")


def test_bad_arguments_raise_input_error_and_change_nothing():
    state = initial_state(seed=1, n=20, length=20.0)
    before = np.array(state.position)
    for t in (-1.0, math.nan, math.inf, "soon"):
        with pytest.raises(InputError):
            advance(state, t, DEFAULTS["sigma 3"])
    np.testing.assert_array_equal(state.position, before)


def test_elastic_tolerance_turns_nearly_elastic_collisions_elastic():
    model = velocity_dependent(r0=0.5, delta=1.0, sigma=3.0)
    state = state_from_arrays([1.0, 2.0], [0.05, -0.05], length=100.0)
    exact, _ = advance(state, 10.0, model)
    assert float(exact.velocity[0, 0]) > -0.1 * (1 - 0.0011)
    approximate, _ = advance(state, 10.0, model, elastic_tolerance=1e-2)
    np.testing.assert_array_equal(approximate.velocity, [[-0.05, 0.05]])


def test_status_codes_agree_with_the_c_header():
    header = (Path(granular.__file__).parent / "native" / "granular_core.h").read_text()
    codes = dict(re.findall(r"GJ_([A-Z_]+) = (\d+)", header))
    assert {name: int(code) for name, code in codes.items()} == {status.name: int(status) for status in Status}


def test_no_memory_status_raises_a_resource_error():
    state = initial_state(0, 20, 20.0, 1)
    result = granular.EngineResult(state, np.zeros(1, np.int64), np.zeros(1, np.int64),
                                   np.array([Status.NO_MEMORY], np.int32), np.zeros(1), "native")
    with pytest.raises(ResourceError, match="out of memory"):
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
    granular, _ = advance(state, t, velocity_dependent(r0=0.5, delta=0.001, sigma=math.inf))
    sticky_end, _ = sticky.aggregate(state, t)
    g, s = density_second_moment(granular), density_second_moment(sticky_end)
    assert density_second_moment(state) < 0.5 * s
    assert abs(g / s - 1) < 0.25
