"""Property-based tests (hypothesis): random small systems through every engine
and the reference engines, invariants that hold for any state, and every
observable against a brute-force computation on random states.

Families: N = 2-64; positions uniform, coincident, on a dyadic grid (ties in
collision times, every number exact), a run of gaps of one ulp, at 0 and just
below L; velocities normal, equal, zero, tiny and huge (1e-8 and 1e8 spacings
per unit time); L from 1e-3 to 1e6; restitution: elastic, constant r0 (r0 = 0
included), the paper's r(v_rel) with finite sigma, sigma = 1e12 and the step.
The compiled kernels are specialised to N and L, so both come from short lists.

The hypothesis profiles are in conftest.py.
"""

from __future__ import annotations

import math
from fractions import Fraction

import jax
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from granjax import CollapseGuard, GranularGas, JaxEngine, NativeEngine, Status, granular, observables, sticky
from granjax.granular import native
from granjax.reference import granular as reference
from granjax.restitution import CollisionLaw, constant, elastic, velocity_dependent
from granjax.state import kinetic_energy, momentum, state_from_arrays
from test_granular import assert_ordered_by_the_engine
from test_observables import reference as brute_force_observables
from test_sticky import assert_matches_reference

SIZES = (2, 3, 33, 64)
LENGTHS = (1e-3, 1.0, 1e6)
ENGINES = ["jax", pytest.param("native", marks=pytest.mark.skipif(
    not native.available(), reason=f"native engine unavailable: {native.unavailable_reason()}"))]
EPS = np.finfo(np.float64).eps
COLLISIONS_PER_PARTICLE = 8
"""Beyond this many collisions per particle in a short horizon a run is a
contact cascade (inelastic collapse, ended by rounding): no stable horizon."""


def engine_named(name):
    return NativeEngine(threads=1) if name == "native" else JaxEngine(events_per_turn=2)


# ------------------------------------------------------------ random systems


@st.composite
def restitutions(draw):
    """Every restitution model."""
    kind = draw(st.sampled_from(["elastic", "constant", "paper", "huge sigma", "step"]))
    r0 = draw(st.sampled_from([0.0, 1.0]) | st.floats(0.05, 0.95))
    if kind == "elastic":
        return elastic()
    if kind == "constant":
        return constant(r0)
    delta = draw(st.sampled_from([0.0]) | st.floats(0.01, 3.0))
    sigma = {"paper": draw(st.floats(0.2, 6.0)), "huge sigma": 1e12, "step": math.inf}[kind]
    return velocity_dependent(r0, delta, sigma)


def positions(family, n, length, rng):
    """Sorted positions in [0, L) of one family."""
    spacing = length / n
    if family == "uniform":
        return np.sort(rng.uniform(0.0, length, n))
    if family == "coincident":
        x = np.sort(rng.uniform(0.0, length, n))
        groups = rng.integers(0, max(n // 2, 1), n)
        return np.sort(x[np.sort(groups)])
    if family == "grid":  # multiples of L / 64 (exact for L = 1), several at one point
        return np.sort(rng.integers(0, 64, n)) * (length / 64)
    if family == "ulp gaps":  # a run of neighbours one ulp apart
        x = np.sort(rng.uniform(0.0, length, n))
        k = int(rng.integers(0, n))
        for i in range(k + 1, min(n, k + 1 + int(rng.integers(1, n + 1)))):
            x[i] = np.nextafter(x[i - 1], np.inf)
        return np.sort(np.minimum(x, np.nextafter(length, 0.0)))
    if family == "edges":  # at 0, and just below L
        x = np.sort(rng.uniform(0.0, length, n))
        x[0] = 0.0
        x[-1] = np.nextafter(length, 0.0)
        if n > 3:
            x[1] = spacing * 1e-12
            x[-2] = np.nextafter(x[-1], 0.0)
        return np.sort(x)
    raise AssertionError(family)


def velocities(family, n, scale, rng):
    if family == "normal":
        v = rng.standard_normal(n)
    elif family == "equal":
        v = np.full(n, rng.standard_normal())
        v[int(rng.integers(0, n))] += 1.0
    elif family == "zero":
        v = np.zeros(n)
        v[int(rng.integers(0, n))] = 1.0
    elif family == "alternating":
        v = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    else:
        raise AssertionError(family)
    return v * scale


@st.composite
def grid_systems(draw, restitution=None):
    """(x, v, L, t, restitution): positions on a dyadic grid with coincident
    particles, velocities in {-1, 0, 1} / 64, L = 1: collision times tie, and
    with r = 1 every number stays exact in every engine."""
    n = draw(st.sampled_from(SIZES))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    x = positions("grid", n, 1.0, rng)
    v = rng.integers(-1, 2, n) / 64.0
    t = draw(st.sampled_from([0.5, 2.0, 8.0, 32.0]))
    return x, v, 1.0, t, restitution if restitution is not None else draw(restitutions())


@st.composite
def systems(draw):
    """(x, v, L, t, restitution) of one realization from any family."""
    n = draw(st.sampled_from(SIZES))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    length = draw(st.sampled_from(LENGTHS))
    spacing = length / n
    scale = spacing * draw(st.sampled_from([1.0, 1e-8, 1e8]))
    x = positions(draw(st.sampled_from(["uniform", "coincident", "grid", "ulp gaps", "edges"])), n, length, rng)
    v = velocities(draw(st.sampled_from(["normal", "equal", "zero", "alternating"])), n, scale, rng)
    horizon = draw(st.sampled_from([0.25, 1.0, 3.0]))  # collisions per particle, roughly
    t = horizon * spacing / scale
    return x, v, length, t, draw(restitutions())


def assert_reached(result, t):
    """The engine reached ``t`` where the reference did: the reference stops at
    COLLISIONS_PER_PARTICLE * N <= 512 collisions, fewer than one guard window,
    so no guard may stop the engine."""
    assert COLLISIONS_PER_PARTICLE * max(SIZES) < CollapseGuard().window
    np.testing.assert_array_equal(result.status, Status.OK)
    np.testing.assert_array_equal(result.time_reached, t)


def advance(engine, x, v, length, t, restitution, **regularization):
    gas = GranularGas(restitution, engine=engine_named(engine), **regularization)
    start = state_from_arrays(x, v, length)
    return start, granular.evolve_result(gas, start, t)


def rotated(x, v, length, shift):
    """The same system with the ring's origin moved by ``shift``: the physics is
    the same, the rounding of absolute coordinates is not."""
    moved = x + shift
    wraps = moved >= length
    return np.roll(np.where(wraps, moved - length, moved), int(wraps.sum())), np.roll(v, int(wraps.sum()))


def reference_on_a_stable_horizon(x, v, length, t, restitution, **regularization):
    """The reference's (x, v, collisions) at t, or the example is skipped where
    rounding decides the collisions: a contact cascade (a collision at a gap
    that is zero only to rounding, after t = 0; a pair colliding twice at one
    instant; more than COLLISIONS_PER_PARTICLE per particle), or a near tie,
    whose count changes when the ring's origin is moved by an inexact fraction
    of L."""
    cap, events = COLLISIONS_PER_PARTICLE * len(x), []
    try:
        law = CollisionLaw.of(restitution, **regularization)
        found = reference.evolve(x, v, length, t, law, max_collisions=cap, events=events)
        moved = reference.evolve(*rotated(x, v, length, 0.3819660112501051 * length), length, t, law,
                                 max_collisions=cap)
    except RuntimeError:
        assume(False)
    cascade = any(contact and when > 0 for when, _, contact in events) or \
        len({(when, pair) for when, pair, _ in events}) < len(events)
    assume(not cascade and moved[2] == found[2])
    return found


# ------------------------------------------------------------ the engines


@pytest.mark.parametrize("engine", ENGINES)
@given(system=grid_systems(restitution=elastic()))
def test_exact_elastic_systems_match_the_reference_bit_for_bit(engine, system):
    """Dyadic grids with ties and coincident particles, r = 1: the same
    collisions and the same bits (positions on the ring and velocities)."""
    x, v, length, t, restitution = system
    x_ref, v_ref, count = reference.evolve(x, v, length, t, restitution)
    start, result = advance(engine, x, v, length, t, restitution)
    np.testing.assert_array_equal(result.status, Status.OK)
    assert int(result.collisions[0]) == count
    np.testing.assert_array_equal(np.mod(np.asarray(result.state.position[0]), length), np.mod(x_ref, length))
    np.testing.assert_array_equal(result.state.velocity[0], v_ref)
    np.testing.assert_array_equal(result.order_correction, 0.0)


@pytest.mark.parametrize("engine", ENGINES)
@given(system=grid_systems())
def test_tied_systems_match_the_reference_on_a_stable_horizon(engine, system):
    """Grids with ties in collision times and coincident particles under every
    restitution: the same collisions and states to rounding wherever rounding
    does not decide them."""
    x, v, length, t, restitution = system
    x_ref, v_ref, count = reference_on_a_stable_horizon(x, v, length, t, restitution)
    start, result = advance(engine, x, v, length, t, restitution)
    assert_reached(result, t)
    assert int(result.collisions[0]) == count
    wrapped = np.mod(np.asarray(result.state.position[0]) - x_ref + length / 2, length) - length / 2
    np.testing.assert_allclose(wrapped, 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(result.state.velocity[0], v_ref, rtol=0, atol=1e-12)
    assert_ordered_by_the_engine(start, result)


@st.composite
def generic_systems(draw):
    """Uniform positions and normal velocities: no ties and no contact, so the
    reference (absolute coordinates) and the engines (local origins) round
    differently but take the same collisions."""
    n = draw(st.sampled_from(SIZES))
    length = draw(st.sampled_from(LENGTHS))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    scale = (length / n) * draw(st.sampled_from([1.0, 1e-8, 1e8]))
    x = positions("uniform", n, length, rng)
    v = velocities("normal", n, scale, rng)
    t = draw(st.sampled_from([0.5, 2.0, 5.0])) * (length / n) / scale
    return x, v, length, t, draw(restitutions())


@st.composite
def regularized_systems(draw):
    """A generic system with one regularization: an elastic velocity (a fraction
    or a multiple of the speed scale) or the TC model (a fraction of the horizon)."""
    x, v, length, t, restitution = draw(generic_systems())
    if draw(st.booleans()):
        return x, v, length, t, restitution, dict(
            elastic_velocity=float(np.abs(v).max()) * draw(st.sampled_from([1e-3, 0.1, 0.5, 2.0])))
    return x, v, length, t, restitution, dict(tc_time=t * draw(st.sampled_from([1e-3, 0.05, 0.3])))


def exact_dyadic(value: float) -> bool:
    """A short dyadic number: every engine and the reference compute it without rounding."""
    return Fraction(value).denominator <= 2**30


def first_second_collision(events, n):
    """(first, second) collision times of the first particle to collide twice
    in the reference's ``events``, or None."""
    first = {}
    for when, pair, _ in events:
        for particle in (pair, (pair + 1) % n):
            if particle in first:
                return first[particle], when
            first[particle] = when
    return None


@st.composite
def regularizations_at_equality(draw):
    """A dyadic grid system at constant r0 = 0 or 1/2 (velocities stay dyadic)
    with an elastic velocity or a TC time at, or one ulp either side of, a value
    the run meets exactly: a relative speed of the grid (multiples of 1/128), or
    the time between a particle's first two collisions in the exact model, the
    run then ending at that second collision (the first second collision of any
    particle: every collision before it is the same with and without the TC
    time; both times short dyadic numbers, which every engine computes exactly)."""
    x, v, length, t, _ = draw(grid_systems(restitution=elastic()))
    restitution = constant(draw(st.sampled_from([0.0, 0.5])))
    if draw(st.booleans()):
        name, value = "elastic_velocity", draw(st.sampled_from([1 / 128, 1 / 64, 3 / 128, 1 / 32]))
    else:
        events = []
        try:
            reference.evolve(x, v, length, t, restitution, max_collisions=COLLISIONS_PER_PARTICLE * len(x),
                             events=events)
        except RuntimeError:
            assume(False)
        times = first_second_collision(events, len(x))
        assume(times is not None and all(exact_dyadic(when) for when in times) and times[1] > times[0])
        name, value, t = "tc_time", times[1] - times[0], times[1]
    value = float(np.nextafter(value, {-1: 0.0, 0: value, 1: np.inf}[draw(st.sampled_from([-1, 0, 1]))]))
    return x, v, length, t, restitution, {name: value}


@pytest.mark.parametrize("engine", ENGINES)
@given(system=regularizations_at_equality())
def test_regularization_thresholds_at_equality_match_the_reference(engine, system):
    """Both thresholds are strict (|v_rel| < v_e, a collision less than t_c
    after the last is elastic) in every engine as in the reference, at equality
    and one ulp either side: the same collisions and velocities."""
    x, v, length, t, restitution, regularization = system
    if "elastic_velocity" in regularization:
        assert_matches_the_reference(engine, x, v, length, t, restitution, **regularization)
        return
    x_ref, v_ref, count = reference.evolve(x, v, length, t, CollisionLaw.of(restitution, **regularization))
    _, result = advance(engine, x, v, length, t, restitution, **regularization)
    assert_reached(result, t)
    assert int(result.collisions[0]) == count
    np.testing.assert_allclose(result.state.velocity[0], v_ref, rtol=0, atol=1e-12 * np.abs(v).max())


@pytest.mark.parametrize("engine", ENGINES)
@given(system=generic_systems())
def test_random_systems_match_the_reference_on_a_short_horizon(engine, system):
    assert_matches_the_reference(engine, *system)


@pytest.mark.parametrize("engine", ENGINES)
@given(system=regularized_systems())
def test_regularized_systems_match_the_reference_on_a_short_horizon(engine, system):
    *system, regularization = system
    assert_matches_the_reference(engine, *system, **regularization)


def assert_matches_the_reference(engine, x, v, length, t, restitution, **regularization):
    """The same collisions, positions and velocities as the reference, where its horizon is stable."""
    x_ref, v_ref, count = reference_on_a_stable_horizon(x, v, length, t, restitution, **regularization)
    start, result = advance(engine, x, v, length, t, restitution, **regularization)
    assert_reached(result, t)
    assert int(result.collisions[0]) == count
    scale = np.abs(v).max()
    tolerance = 1e-9 * (length + scale * t)
    wrapped = np.mod(np.asarray(result.state.position[0]) - x_ref + length / 2, length) - length / 2
    np.testing.assert_allclose(wrapped, 0.0, rtol=0, atol=tolerance)
    np.testing.assert_allclose(result.state.velocity[0], v_ref, rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize("engine", ENGINES)
@given(system=systems())
def test_invariants_of_every_family(engine, system):
    """Any state, any restitution: the run ends at t or is stopped by name;
    the final order clamp moves no particle by more than rounding; momentum
    is kept to rounding; energy never increases; with r = 1 the velocities
    are only exchanged."""
    x, v, length, t, restitution = system
    start, result = advance(engine, x, v, length, t, restitution)
    status = int(result.status[0])
    assert status in (Status.OK, Status.CONTACT_COLLAPSE, Status.RATE_COLLAPSE)
    assert float(result.time_reached[0]) == t if status == Status.OK else float(result.time_reached[0]) <= t
    end = result.state
    assert np.all(np.isfinite(np.asarray(end.position))) and np.all(np.isfinite(np.asarray(end.velocity)))
    assert_ordered_by_the_engine(start, result)
    collisions = int(result.collisions[0])
    speed = np.abs(v).max()
    assert abs(float(momentum(end)[0]) - float(momentum(start)[0])) <= 4 * EPS * speed * (len(v) + 2 * collisions)
    assert float(kinetic_energy(end)[0]) <= float(kinetic_energy(start)[0]) * (1 + 4 * EPS * (collisions + 1))
    if restitution.describe()["r0"] == 1.0:
        np.testing.assert_array_equal(np.sort(np.asarray(end.velocity[0])), np.sort(v))


@pytest.mark.parametrize("engine", ENGINES)
@given(system=generic_systems())
def test_huge_finite_sigma_is_the_step(engine, system):
    x, v, length, t, _ = system
    delta = 1.37 * float(np.median(np.abs(np.diff(v)))) or 1.0  # no v_rel at delta
    _, step = advance(engine, x, v, length, t, velocity_dependent(0.5, delta, math.inf))
    _, steep = advance(engine, x, v, length, t, velocity_dependent(0.5, delta, 1e12))
    assert_reached(step, t)  # r = 1 below delta (to rounding at sigma = 1e12): neither can collapse
    assert_reached(steep, t)
    np.testing.assert_array_equal(steep.collisions, step.collisions)
    np.testing.assert_allclose(steep.state.velocity, step.state.velocity, rtol=0, atol=1e-12 * np.abs(v).max())


# ------------------------------------------------------------ the sticky gas


@st.composite
def sticky_systems(draw):
    """(x, v, L, t): clusters of coincident comoving particles, exact meetings
    on a grid (at the output time too), particles at 0 and just below L."""
    n = draw(st.sampled_from((2, 3, 17, 40)))
    length = draw(st.sampled_from((1.0, 1e6)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    family = draw(st.sampled_from(["uniform", "coincident", "grid", "edges"]))
    x = positions(family, n, length, rng)
    if family == "grid":
        v = rng.integers(-2, 3, n) * (length / 64)
        t = draw(st.sampled_from([0.5, 1.0, 2.0, 40.0]))
    else:
        v = rng.standard_normal(n) * length / n
        t = draw(st.sampled_from([0.1, 1.0, 10.0, 1e3]))
    if family == "coincident":  # coincident particles are one cluster: equal velocities
        first = np.r_[True, np.diff(x) > 0]
        v = v[np.maximum.accumulate(np.where(first, np.arange(n), 0))]
    return x, v, length, t


@given(system=sticky_systems())
def test_sticky_gas_matches_its_reference(system):
    x, v, length, t = system
    state = state_from_arrays(x, v, length)
    new, merges = assert_matches_reference(state, t, atol=1e-12 * (length + np.abs(v).max() * t))
    np.testing.assert_allclose(momentum(new), momentum(state), rtol=0, atol=1e-12 * np.abs(v).sum() + 1e-300)
    assert float(kinetic_energy(new)[0]) <= float(kinetic_energy(state)[0]) * (1 + 1e-14)
    assert int(sticky.cluster_count(new)[0]) == int(sticky.cluster_count(state)[0]) - int(merges[0])


# ------------------------------------------------------------ observables


@st.composite
def measured_states(draw):
    """Two rows (so a particle counted in the wrong row shows) of positions
    from one family: uniform, coincident, at 0 and just below L, and on the
    box edges k L / M and one ulp below them. Box edges only where L / M is a
    power of two: elsewhere x / (L / M) at an edge rounds either way, and XLA
    (which multiplies by the rounded reciprocal) and numpy differ there."""
    n, boxes = draw(st.sampled_from([(6, 9), (24, 7), (24, 24), (5, 12), (24, 6)]))
    length = draw(st.sampled_from((24.0, 1e-3)))
    dyadic = length / boxes in (1.0, 2.0, 4.0, 8.0)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    rows = []
    for _ in range(2):
        family = draw(st.sampled_from(["uniform", "coincident", "edges"] + ["box edges"] * dyadic))
        if family == "box edges":
            edges = np.arange(boxes) * (length / boxes)
            x = np.sort(np.concatenate([edges, np.nextafter(edges[1:], 0.0), [np.nextafter(length, 0.0)]]))
            x = np.sort(rng.choice(x, n))
        else:
            x = positions(family, n, length, rng)
        rows.append(x)
    v = rng.standard_normal((2, n)) * 2.0
    v[:, 0] = draw(st.sampled_from([5.0, -5.0, np.nextafter(5.0, 0.0), 0.0]))  # the velocity grid's edges
    return np.array(rows), v, length, boxes


@given(case=measured_states(), eager=st.booleans())
def test_observables_match_brute_force(case, eager):
    x, v, length, boxes = case
    state = state_from_arrays(x, v, length)
    if eager:
        with jax.disable_jit():
            got = observables.measure(state, "all", boxes=boxes)
    else:
        got = observables.measure(state, "all", boxes=boxes)
    for row in range(2):
        want = brute_force_observables(x[row], v[row], length, boxes, x.shape[1])
        for name, value in want.items():
            np.testing.assert_allclose(got[name][row], value, rtol=1e-12, atol=1e-12, err_msg=f"{name}, row {row}")


@pytest.mark.parametrize("eager", [False, True], ids=["jit", "eager"])
def test_a_particle_just_below_l_is_in_the_last_box(eager):
    # nextafter(24, 0) / (24 / 9) rounds to 9.0: box M, the next row's box 0, without the clip
    x = np.array([[0.0, 5.0, np.nextafter(24.0, 0.0)], [1.0, 2.0, 3.0]])
    state = state_from_arrays(x, np.zeros_like(x), 24.0)
    if eager:
        with jax.disable_jit():
            rho, _ = observables.box_fields(state, 9)
    else:
        rho, _ = observables.box_fields(state, 9)
    np.testing.assert_array_equal(rho, [[1, 1, 0, 0, 0, 0, 0, 0, 1], [2, 1, 0, 0, 0, 0, 0, 0, 0]])
