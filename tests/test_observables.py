"""Box observables against brute-force numpy written straight from the definitions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from granjax import observables
from granjax.errors import InputError
from granjax.state import State, initial_state, state_from_arrays

L = 24.0


def reference(x, v, length, boxes, rho_max, velocity_max=5.0, velocity_bins=200):
    """One realization, loops over boxes, particles, runs and separations."""
    n = len(x)
    rho = np.zeros(boxes, int)
    v_sum = np.zeros(boxes)
    for xi, vi in zip(x, v):
        i = min(int(np.floor((xi % length) / (length / boxes))), boxes - 1)
        rho[i] += 1
        v_sum[i] += vi
    v_box = np.array([v_sum[i] / rho[i] if rho[i] else 0.0 for i in range(boxes)])
    occupied = rho > 0
    runs = {True: [], False: []}
    if occupied.all() or not occupied.any():
        runs[bool(occupied[0])].append(boxes)
    else:
        start = next(i for i in range(boxes) if occupied[i] != occupied[i - 1])
        i = start
        while True:
            kind, length_run = occupied[i], 0
            while occupied[i] == kind and (length_run == 0 or i != start):
                length_run += 1
                i = (i + 1) % boxes
            runs[bool(kind)].append(length_run)
            if i == start:
                break

    def distribution(lengths):
        d = np.zeros(boxes)
        for length_run in lengths:
            d[length_run - 1] += 1
        return d / max(len(lengths), 1)

    def correlation(f):
        return np.array([sum(f[i] * f[(i + d) % boxes] for i in range(boxes)) / boxes for d in range(boxes)])

    def transform(g):
        k = 2 * np.pi * np.arange(boxes // 2 + 1) / boxes
        return np.array([sum(g[d] * np.cos(kk * d) for d in range(boxes)) for kk in k])

    c = correlation(rho.astype(float))
    mean2 = (n / boxes) ** 2
    c_replaced = c.copy()
    c_replaced[0] = 2 * c[1] - c[2]
    p = np.array([np.mean(rho == r) for r in range(rho_max + 1)])
    width = 2 * velocity_max / velocity_bins
    hist = np.zeros(velocity_bins)
    outside = 0
    for vi in v:
        b = int(np.floor((vi + velocity_max) / width))
        if 0 <= b < velocity_bins:
            hist[b] += 1
        else:
            outside += 1
    return dict(
        rho2=np.sum(rho**2) / boxes,
        kinetic_energy=np.mean(np.asarray(v) ** 2 / 2),
        coarsening_length=boxes / max(len(runs[True]), 1),
        coarsening_length_empty=np.sum(~occupied) / max(len(runs[False]), 1),
        coarsening_length_mass=np.sum(rho**2) / boxes / mean2,
        P_rho=p,
        P_rho_overflow=np.mean(rho > rho_max),
        O=distribution(runs[True]),
        E=distribution(runs[False]),
        O_runs=len(runs[True]),
        E_runs=len(runs[False]),
        C_rhorho=c,
        C_vv=correlation(v_box),
        C_nn=correlation(occupied.astype(float)),
        S_rhorho=transform(mean2 - c_replaced),
        S_rhorho_raw=transform(mean2 - c),
        S_vv=transform(correlation(v_box)),
        velocity_histogram=hist / (n * width),
        velocity_histogram_overflow=outside / n,
    )


def hand_made(boxes=12):
    """Rows: empty boxes and clusters; one cluster across the wrap; all in one box;
    every box occupied; a single cluster."""
    rng = np.random.default_rng(1)
    n = 2 * boxes
    w = L / boxes
    rows = [
        np.sort(rng.uniform(0, L, n)),
        np.sort(np.concatenate([rng.uniform(0, w, n // 2), rng.uniform(L - 2 * w, L, n - n // 2)])),
        np.full(n, 3.5 * w),
        np.sort(np.concatenate([(np.arange(boxes) + 0.5) * w, rng.uniform(0, L, n - boxes)])),
        np.sort(rng.uniform(5 * w, 8 * w, n)),
        np.sort(np.concatenate([np.full(n - 3, 2 * w), [0.0, 7.25 * w, L * (1 - 1e-15)]])),
    ]
    x = np.array(rows)
    v = rng.normal(size=x.shape) * 2.0
    v[:, 0] = 6.0  # beyond the default velocity grid
    return x, v


@pytest.mark.parametrize("boxes,rho_max", [(12, 5), (7, 30), (12, None)])
def test_matches_reference(boxes, rho_max):
    x, v = hand_made()
    state = state_from_arrays(x, v, L)
    got = observables.measure(state, "all", boxes=boxes, rho_max=rho_max)
    rho_max = x.shape[1] if rho_max is None else rho_max
    specs = observables.schema("all", x.shape[1], L, boxes=boxes, rho_max=rho_max)
    assert set(got) == set(observables.ALL)
    for r in range(x.shape[0]):
        want = reference(x[r], v[r], L, boxes, rho_max)
        assert set(want) == set(observables.ALL)  # every observable is checked against the definitions
        for name, value in want.items():
            assert got[name].shape == (x.shape[0],) + tuple(len(specs[name].coords[d]) for d in specs[name].dims)
            np.testing.assert_allclose(got[name][r], value, rtol=1e-12, atol=1e-12, err_msg=f"{name}, row {r}")


def test_unwrapped_positions_are_folded_onto_the_ring():
    # Engines keep positions unwrapped: rows may start anywhere and run past L.
    x, v = hand_made()
    shift = np.array([[5.3], [-30.0], [48.0], [0.0], [-2.1], [13.0]])
    unwrapped = State(jnp.asarray(x + shift), jnp.asarray(v), jnp.zeros(len(x)), L)
    got = observables.measure(unwrapped, "all", boxes=12)
    for r in range(x.shape[0]):
        want = reference(x[r] + shift[r, 0], v[r], L, 12, x.shape[1])
        for name, value in want.items():
            np.testing.assert_allclose(got[name][r], value, rtol=1e-12, atol=1e-12, err_msg=f"{name}, row {r}")


def test_hand_made_cases_are_what_they_claim():
    x, v = hand_made()
    got = observables.measure(state_from_arrays(x, v, L), "O_runs,E_runs,O,E,P_rho", boxes=12)
    got = {name: np.asarray(value) for name, value in got.items()}
    assert list(got["E_runs"][[2, 3]]) == [1, 0]  # one box, all occupied
    assert got["O"][3, 11] == 1.0 and np.all(got["E"][3] == 0)  # the ring is one run of length M
    assert got["O_runs"][1] == 1  # the cluster across the wrap counts once
    assert got["P_rho"][2, x.shape[1]] == 1 / 12


def test_uniform_rings_are_one_run():
    # States always occupy some box; the run counter also takes an all-empty ring.
    uniform = jnp.array([[True] * 5, [False] * 5])
    counts = np.asarray(observables._run_length_counts(uniform))
    assert counts[0, 1, 5] == 1 and counts[0].sum() == 1
    assert counts[1, 0, 5] == 1 and counts[1].sum() == 1


def test_random_states_and_identities():
    n, boxes = 200, 50
    state = initial_state(3, n, 200.0, realizations=4)
    got = observables.measure(state, "all", boxes=boxes)
    x, v = np.asarray(state.position), np.asarray(state.velocity)
    for r in range(2):
        want = reference(x[r], v[r], 200.0, boxes, n)
        for name, value in want.items():
            np.testing.assert_allclose(got[name][r], value, rtol=1e-11, atol=1e-11, err_msg=name)
    rho, _ = observables.box_fields(state, boxes)
    assert np.all(np.asarray(rho).sum(1) == n)
    p = np.asarray(got["P_rho"])
    np.testing.assert_allclose(p.sum(1) + got["P_rho_overflow"], 1.0, rtol=1e-14)
    np.testing.assert_allclose(p @ np.arange(p.shape[1]), n / boxes, rtol=1e-14)  # mean rho = N/M
    np.testing.assert_allclose(got["C_rhorho"][:, 0], got["rho2"], rtol=1e-12)
    np.testing.assert_allclose((got["O"] * got["O_runs"][:, None]) @ np.arange(1, boxes + 1)
                               + (got["E"] * got["E_runs"][:, None]) @ np.arange(1, boxes + 1), boxes)


def full_spectrum_mean(half, boxes):
    """(1/M) sum over all M wavenumbers of a real symmetric spectrum given on j = 0..M//2."""
    weights = np.full(half.shape[-1], 2.0)
    weights[0] = 1.0
    if boxes % 2 == 0:
        weights[-1] = 1.0
    return half @ weights / boxes


@pytest.mark.parametrize("boxes", [40, 41])
def test_parseval(boxes):
    state = initial_state(4, 80, 80.0, realizations=3)
    got = {k: np.asarray(a) for k, a in observables.measure(state, "all", boxes=boxes).items()}
    mean2 = (80 / boxes) ** 2
    np.testing.assert_allclose(full_spectrum_mean(got["S_vv"], boxes), got["C_vv"][:, 0], rtol=1e-12)
    np.testing.assert_allclose(full_spectrum_mean(got["S_rhorho_raw"], boxes), mean2 - got["C_rhorho"][:, 0],
                               rtol=1e-12)
    c = got["C_rhorho"]
    np.testing.assert_allclose(full_spectrum_mean(got["S_rhorho"], boxes), mean2 - (2 * c[:, 1] - c[:, 2]),
                               rtol=1e-12, atol=1e-12)


def test_uncorrelated_particles_decorrelate():
    # multinomial boxes: E[rho_i rho_j] = N (N - 1) / M^2 for i != j, -> (N/M)^2
    n, boxes, realizations = 400, 100, 64
    state = initial_state(5, n, 100.0, realizations=realizations)
    c = np.asarray(observables.measure(state, "C_rhorho", boxes=boxes)["C_rhorho"])
    tail = c[:, 1:].mean()
    exact = n * (n - 1) / boxes**2
    spread = c[:, 1:].mean(axis=1).std(ddof=1) / np.sqrt(realizations)
    assert abs(tail - exact) < 5 * spread
    assert abs(tail - (n / boxes) ** 2) < 0.01 * (n / boxes) ** 2
    np.testing.assert_allclose(c[:, 0].mean(), (n / boxes) ** 2 + n / boxes * (1 - 1 / boxes), rtol=0.02)


def test_batched_equals_looped_and_jit_equals_eager():
    state = initial_state(6, 60, 30.0, realizations=3)
    batched = observables.measure(state, "all", boxes=20)
    with jax.disable_jit():
        eager = observables.measure(state, "all", boxes=20)
    for r in range(3):
        one = state_from_arrays(state.position[r], state.velocity[r], 30.0)
        looped = observables.measure(one, "all", boxes=20)
        for name in observables.ALL:
            np.testing.assert_allclose(batched[name][r], looped[name][0], rtol=1e-13, atol=1e-13, err_msg=name)
    for name in observables.ALL:
        np.testing.assert_allclose(batched[name], eager[name], rtol=1e-12, atol=1e-12, err_msg=name)


def test_only_requested_names():
    state = initial_state(7, 30, 30.0)
    assert set(observables.measure(state, ["E", "rho2"])) == {"E", "rho2"}
    assert set(observables.schema("S_vv,kinetic_energy", 30, 30.0)) == {"S_vv", "kinetic_energy"}
    assert observables.resolve_names("rho2, O,rho2") == ("rho2", "O")
    assert observables.resolve_names("all") == observables.ALL


def test_unrequested_work_is_not_traced():
    state = initial_state(7, 30, 30.0)

    def program(names):
        return str(jax.make_jaxpr(lambda s: observables.measure(s, names))(state))

    assert "fft" not in program("rho2,O,P_rho,kinetic_energy")
    assert "cummin" not in program("rho2,C_rhorho,S_vv")
    assert "fft" in program("S_vv") and "cummin" in program("E")


def test_schema_coordinates_and_attrs():
    specs = observables.schema("all", 100, 50.0, boxes=10, rho_max=7)
    assert specs["P_rho"].dims == ("rho",) and list(specs["P_rho"].coords["rho"]) == list(range(8))
    assert list(specs["O"].coords["run_length"]) == list(range(1, 11))
    np.testing.assert_allclose(specs["S_vv"].coords["k"], 2 * np.pi * np.arange(6) / 10)
    assert specs["rho2"].dims == () and specs["rho2"].coords == {}
    for spec in specs.values():
        assert {"long_name", "units", "definition"} <= set(spec.attrs)
    assert observables.schema("P_rho", 100, 50.0)["P_rho"].coords["rho"][-1] == 100


@pytest.mark.parametrize("kwargs,match", [
    (dict(boxes=0), "boxes"), (dict(boxes=2.5), "boxes"), (dict(boxes=True), "boxes"),
    (dict(rho_max=-1), "rho_max"), (dict(velocity_max=0.0), "velocity_max"),
    (dict(velocity_bins=0), "velocity_bins"), (dict(names="rho2,nope"), "nope"),
    (dict(names=[]), "no observable"), (dict(names="S_rhorho", boxes=2), "boxes >= 3"),
])
def test_bad_input(kwargs, match):
    state = initial_state(8, 10, 10.0)
    kwargs = dict(names="rho2") | kwargs
    with pytest.raises(InputError, match=match):
        observables.measure(state, **kwargs)
    with pytest.raises(InputError, match="boxes"):
        observables.box_fields(state, 0)
