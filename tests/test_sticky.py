"""The exact sticky-gas engine against the event-driven reference, and its invariants."""

import jax.numpy as jnp
import numpy as np
import pytest

from granjax import sticky
from granjax.errors import InputError
from granjax.reference import sticky as reference
from granjax.state import (
    State,
    initial_state,
    kinetic_energy,
    momentum,
    ring_order_preserved,
    state_from_arrays,
)

TIMES = [0.01, 0.3, 3.0, 30.0, 300.0, 1e4]


def ring_distance(a, b, length):
    d = np.mod(np.asarray(a) - np.asarray(b), length)
    return np.minimum(d, length - d)


def reference_bonds(cluster):
    """Same-cluster-as-next flags; a single cluster is stored off the wrap."""
    bonds = cluster == np.roll(cluster, -1)
    if bonds.all():
        bonds[-1] = False
    return bonds


def assert_matches_reference(state, t, atol=1e-9):
    """Every realization of ``sticky.evolve(state, t)`` equals the reference
    (positions to ``atol``)."""
    new, merges = sticky.evolve(state, t)
    bonds = np.asarray(sticky.same_cluster_as_next(new))
    for row in range(state.realizations):
        x, v, cluster, expected_merges = reference.evolve(
            np.asarray(state.position[row]),
            np.asarray(state.velocity[row]),
            state.length,
            t - float(state.time[row]),
        )
        np.testing.assert_array_less(ring_distance(new.position[row], x, state.length), atol)
        np.testing.assert_allclose(new.velocity[row], v, rtol=0,
                                   atol=1e-12 * max(1.0, float(np.abs(np.asarray(state.velocity[row])).max())))
        np.testing.assert_array_equal(bonds[row], reference_bonds(cluster))
        assert int(merges[row]) == expected_merges
    assert np.all(np.asarray(ring_order_preserved(new)))
    np.testing.assert_array_equal(new.time, np.full(state.realizations, t))
    return new, merges


@pytest.mark.parametrize("n", [3, 40, 700, 3000])
def test_matches_reference_from_the_initial_condition(n):
    state = initial_state(seed=n, n=n, length=float(n), realizations=4)
    for t in TIMES:
        assert_matches_reference(state, t)


def test_matches_reference_at_other_densities_and_from_clustered_states():
    state = initial_state(seed=7, n=300, length=37.5, realizations=3)
    clustered, _ = sticky.evolve(state, 2.0)
    assert np.all(np.asarray(sticky.same_cluster_as_next(clustered))[:, -1])  # across the wrap
    for t in [2.5, 10.0, 200.0]:
        assert_matches_reference(clustered, t)


def test_capacity_cuts_are_exact(monkeypatch):
    # Production sizes cut the block arrays several times; force that at small N
    # (a shape no other test uses, so the patched limit is the one compiled).
    monkeypatch.setattr(sticky, "_MIN_BLOCKS", 40)
    state = initial_state(seed=13, n=1531, length=1531.0, realizations=3)
    for t in [0.01, 1.0, 30.0, 1e4]:
        assert_matches_reference(state, t)


def test_all_particles_end_in_one_cluster():
    state = initial_state(seed=3, n=12, length=12.0, realizations=8)
    new, merges = assert_matches_reference(state, 1e4)
    np.testing.assert_array_equal(sticky.cluster_count(new), np.ones(8))
    np.testing.assert_array_equal(merges, np.full(8, 11))
    x = np.asarray(new.position)
    assert np.all(x == x[:, :1]) and np.all((x >= 0) & (x < 12.0))
    np.testing.assert_allclose(new.velocity, 0.0, atol=1e-15)


def test_two_particles_meet_inside_and_across_the_wrap():
    inside = state_from_arrays([1.0, 3.0], [1.0, -1.0], 10.0)
    new, merges = sticky.evolve(inside, 2.0)
    np.testing.assert_array_equal(new.position, [[2.0, 2.0]])
    np.testing.assert_array_equal(new.velocity, [[0.0, 0.0]])
    assert int(merges[0]) == 1

    # Gap across the wrap 1 + 10 - 3 = 8 closes at speed 2: they meet at t = 4, x = 7.
    across = state_from_arrays([1.0, 3.0], [-1.0, 1.0], 10.0)
    before, merges = sticky.evolve(across, 3.9)
    assert int(merges[0]) == 0 and int(sticky.cluster_count(before)[0]) == 2
    new, merges = sticky.evolve(across, 5.0)
    np.testing.assert_array_equal(new.position, [[7.0, 7.0]])
    np.testing.assert_array_equal(new.velocity, [[0.0, 0.0]])
    assert int(merges[0]) == 1


@pytest.mark.parametrize("x, v, meeting", [
    ([1.0, 3.0], [1.0, -1.0], 2.0),         # inside the ring
    ([1.0, 9.0], [-1.0, 1.0], 0.0),         # across the wrap: 9 + 1 = 10 = 0
])
def test_particles_meeting_exactly_at_the_output_time_have_merged(x, v, meeting):
    # every number is exact in binary: the gap closes exactly at t = 1
    state = state_from_arrays(x, v, 10.0)
    before, merges = sticky.evolve(state, 1.0 - 2**-20)
    assert int(merges[0]) == 0 and int(sticky.cluster_count(before)[0]) == 2
    new, merges = assert_matches_reference(state, 1.0)
    assert int(merges[0]) == 1 and int(sticky.cluster_count(new)[0]) == 1
    np.testing.assert_array_equal(np.mod(new.position, 10.0), [[meeting, meeting]])
    np.testing.assert_array_equal(new.velocity, [[0.0, 0.0]])


@pytest.mark.parametrize("x, v, length, meeting", [
    ([0.0, 1.0, 2.0], [1.0, 0.0, -1.0], 10.0, 1.0),             # three at one point at t = 1
    ([0.0, 0.0, 1.0, 3.0], [1.0, 1.0, 0.0, -2.0], 10.0, 1.0),   # a pair, a single and a fast one
    ([0.5, 8.5, 9.0], [-1.5, 0.5, 0.0], 10.0, 9.0),             # across the wrap: 0.5 - 1.5 = -1 = 9
])
def test_three_bodies_meeting_at_one_instant_form_one_cluster(x, v, length, meeting):
    state = state_from_arrays(x, v, length)
    _, merges = sticky.evolve(state, 1.0 - 2**-20)
    assert int(merges[0]) == 0
    for t in (1.0, 2.0):
        new, merges = assert_matches_reference(state, t)
        np.testing.assert_array_equal(sticky.cluster_count(new), [1])
        assert int(merges[0]) == int(sticky.cluster_count(state)[0]) - 1
        u = np.sum(v) / len(v)
        np.testing.assert_allclose(new.velocity, np.full((1, len(x)), u), rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.mod(new.position - u * (t - 1.0), length), meeting, rtol=0, atol=1e-14)


def test_ties_in_one_row_do_not_touch_the_others():
    tie = ([1.0, 3.0, 6.0], [1.0, -1.0, 0.0])
    miss = ([1.0, 3.0 + 2**-40, 6.0], [1.0, -1.0, 0.0])
    state = state_from_arrays([tie[0], miss[0]], [tie[1], miss[1]], 10.0)
    new, merges = sticky.evolve(state, 1.0)
    np.testing.assert_array_equal(merges, [1, 0])
    for row, (x, v) in enumerate((tie, miss)):
        alone, alone_merges = sticky.evolve(state_from_arrays(x, v, 10.0), 1.0)
        np.testing.assert_array_equal(alone.position[0], new.position[row])
        assert int(alone_merges[0]) == int(merges[row])


def test_three_particles_merge_in_sequence():
    # 0 hits 1 at t = 0.5 (x = 1, v = 1); the pair hits 2 at t = 1.25 (x = 1.75, v = 1/3).
    state = state_from_arrays([0.0, 1.0, 3.0], [2.0, 0.0, -1.0], 10.0)
    new, merges = sticky.evolve(state, 1.0)
    np.testing.assert_allclose(new.position, [[1.5, 1.5, 2.0]], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(new.velocity, [[1.0, 1.0, -1.0]])
    assert int(merges[0]) == 1
    new, merges = sticky.evolve(state, 2.0)
    np.testing.assert_allclose(new.position, np.full((1, 3), 2.0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(new.velocity, np.full((1, 3), 1 / 3), rtol=0, atol=1e-16)
    assert int(merges[0]) == 2


def test_cluster_across_the_wrap_keeps_its_identity():
    # Particles 0 and 2 meet at the wrap point at t = 0.1 and stop there.
    state = state_from_arrays([0.1, 5.0, 9.9], [-1.0, 0.5, 1.0], 10.0)
    new, merges = sticky.evolve(state, 0.2)
    x, v = np.asarray(new.position[0]), np.asarray(new.velocity[0])
    assert int(merges[0]) == 1
    assert x[2] == x[0] + 10.0 and v[2] == v[0] == 0.0
    assert ring_distance(x[0], 0.0, 10.0) < 1e-15
    np.testing.assert_array_equal(sticky.same_cluster_as_next(new), [[False, False, True]])
    later, merges = sticky.evolve(new, 7.0)
    assert int(merges[0]) == 0
    np.testing.assert_array_equal(sticky.same_cluster_as_next(later), [[False, False, True]])
    assert_matches_reference(new, 20.0)


def test_conservation_order_and_cooling():
    state = initial_state(seed=11, n=2000, length=2000.0, realizations=3)
    p0 = np.asarray(momentum(state))
    energy = np.asarray(kinetic_energy(state))
    clusters = np.asarray(sticky.cluster_count(state))
    current = state
    for t in TIMES:
        current, merges = sticky.evolve(current, t)
        assert np.all(np.asarray(ring_order_preserved(current)))
        np.testing.assert_allclose(momentum(current), p0, rtol=0, atol=1e-10)
        new_energy = np.asarray(kinetic_energy(current))
        assert np.all(new_energy <= energy * (1 + 1e-14))
        assert np.all(new_energy < energy) or t == TIMES[0]
        energy = new_energy
        clusters = clusters - np.asarray(merges)
        np.testing.assert_array_equal(sticky.cluster_count(current), clusters)
        x = np.asarray(current.position)
        assert np.all((x[:, 0] >= 0) & (x[:, 0] < current.length))


def test_result_does_not_depend_on_how_time_is_split():
    state = initial_state(seed=5, n=1000, length=1000.0, realizations=2)
    direct, direct_merges = sticky.evolve(state, 500.0)
    stepped, total = state, 0
    for dt in [0.2, 1.0, 7.3, 40.0, 100.0, 351.5]:
        stepped, merges = sticky.evolve_by(stepped, dt)
        total = total + np.asarray(merges)
    np.testing.assert_allclose(stepped.time, direct.time, rtol=1e-15)
    np.testing.assert_array_less(ring_distance(stepped.position, direct.position, 1000.0), 1e-9)
    np.testing.assert_allclose(stepped.velocity, direct.velocity, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(
        sticky.same_cluster_as_next(stepped), sticky.same_cluster_as_next(direct)
    )
    np.testing.assert_array_equal(total, direct_merges)


def test_batched_equals_looped():
    state = initial_state(seed=2, n=500, length=500.0, realizations=5)
    batched, merges = sticky.evolve(state, 50.0)
    for row in range(5):
        one = state_from_arrays(state.position[row], state.velocity[row], 500.0)
        looped, looped_merges = sticky.evolve(one, 50.0)
        np.testing.assert_array_equal(looped.position[0], batched.position[row])
        np.testing.assert_array_equal(looped.velocity[0], batched.velocity[row])
        assert int(looped_merges[0]) == int(merges[row])


def test_drifting_system_and_rows_at_different_times():
    base = initial_state(seed=9, n=400, length=400.0, realizations=2)
    drifting = state_from_arrays(base.position, np.asarray(base.velocity) + 3.0, 400.0)
    new, _ = assert_matches_reference(drifting, 1e3)
    np.testing.assert_allclose(momentum(new), 3.0 * 400, rtol=1e-12)
    # Galilean invariance: the drifting gas is the resting one shifted by 3 t.
    resting, _ = sticky.evolve(base, 1e3)
    np.testing.assert_array_less(
        ring_distance(new.position, np.asarray(resting.position) + 3e3, 400.0), 1e-8
    )
    staggered = state_from_arrays(base.position, base.velocity, 400.0, time=[0.0, 5.0])
    assert_matches_reference(staggered, 50.0)


def test_zero_time_step_changes_nothing():
    state = initial_state(seed=4, n=100, length=100.0, realizations=2)
    clustered, _ = sticky.evolve(state, 30.0)
    same, merges = sticky.evolve(clustered, 30.0)
    np.testing.assert_array_equal(same.position, clustered.position)
    np.testing.assert_array_equal(same.velocity, clustered.velocity)
    np.testing.assert_array_equal(merges, [0, 0])
    # One row already at t: it stays bitwise, the other moves on.
    mixed = State(clustered.position, clustered.velocity, jnp.asarray([30.0, 10.0]), 100.0)
    new, merges = sticky.evolve(mixed, 30.0)
    np.testing.assert_array_equal(new.position[0], clustered.position[0])
    np.testing.assert_array_equal(new.velocity[0], clustered.velocity[0])
    assert int(merges[0]) == 0 and int(merges[1]) > 0
    np.testing.assert_array_equal(new.time, [30.0, 30.0])
    # the other row moved on by exactly 20, as the reference does it (merges counted too)
    assert_matches_reference(mixed, 30.0)


def test_bad_times_are_rejected():
    state = state_from_arrays([0.0, 1.0], [0.0, 0.0], 2.0, time=1.0)
    for t in [0.5, float("nan"), float("inf"), "soon"]:
        with pytest.raises(InputError):
            sticky.evolve(state, t)
    for dt in [-1.0, float("nan"), [1.0, 2.0]]:
        with pytest.raises(InputError):
            sticky.evolve_by(state, dt)
    np.testing.assert_array_equal(state.time, [1.0])
    assert jnp.all(state.position == jnp.asarray([[0.0, 1.0]]))
