"""Scaling forms, the independent interval approximation, t_1 and the collapse measure."""

import numpy as np
import pytest

from granjax import observables, theory
from granjax.errors import InputError
from granjax.state import state_from_arrays


def geometric(p, size=400):
    """Run lengths l = 1, 2, ... with P(l) = (1 - p) p^(l-1): mean 1 / (1 - p)."""
    lengths = np.arange(1, size + 1)
    return (1 - p) * p ** (lengths - 1)


def test_laplace_transform_of_geometric_series():
    s = np.array([0.1, 1.0, 3.0])
    q = 0.3
    f = q ** np.arange(200)
    np.testing.assert_allclose(theory.laplace_transform(f, s), 1 / (1 - q * np.exp(-s)), rtol=1e-13)
    np.testing.assert_allclose(theory.laplace_transform([2.0, 5.0], 0.5, x=[1.0, 3.0]),
                               2 * np.exp(-0.5) + 5 * np.exp(-1.5))


def test_iia_closed_form_for_geometric_occupied_runs():
    # For O(l) = (1-p) p^(l-1) the discrete IIA collapses to C~ = 1 / (1 - p q - (1 - p) q E~(q)).
    rng = np.random.default_rng(0)
    p = 0.4
    empty = rng.uniform(size=30)
    empty /= empty.sum()
    s = np.array([0.01, 0.2, 1.0, 4.0])
    q = np.exp(-s)
    e_tilde = np.exp(-np.outer(s, np.arange(1, 31))) @ empty
    np.testing.assert_allclose(theory.iia_correlation_laplace(s, geometric(p), empty),
                               1 / (1 - p * q - (1 - p) * q * e_tilde), rtol=1e-11)


def test_iia_small_s_gives_occupied_fraction():
    o, e = geometric(0.5), geometric(0.8)
    fraction = 2.0 / (2.0 + 5.0)
    s = 1e-7
    np.testing.assert_allclose(s * theory.iia_correlation_laplace(s, o, e), fraction, rtol=1e-5)


def test_iia_porod_limit_for_exponential_occupied_and_step_empty_runs():
    # O exponential (mean a = 2 boxes), E a step of width L: in the scaling limit
    # s -> 0, L -> infinity at fixed z = s L the IIA gives C~(s) / a = 1 / (1 - E~(z)),
    # E~(z) = (1 - e^-z) / z, = 1 + 1/z + 1/z^2 + O(z^-3) for z >> 1. The 1/z^2 term is
    # the Porod term (C(x) linear in x / L near the origin); the paper's "C~/L ~ 1/(sL)^2"
    # is this term with the cluster (1) and plateau (1/z) terms dropped.
    a, length = 2.0, 1_000_000
    z = np.array([5.0, 10.0, 20.0])
    scaled = theory.iia_correlation_laplace(z / length, geometric(0.5), np.ones(length)) / a
    np.testing.assert_allclose(scaled, 1 / (1 - (1 - np.exp(-z)) / z), rtol=1e-4)
    porod = z[1:] ** 2 * (scaled[1:] - 1 - 1 / z[1:])
    assert np.all(np.abs(porod - 1) < 1.5 / z[1:])


def independent_runs_ring(rng, boxes, occupied_p, empty_p):
    """Occupancy of a ring of about ``boxes`` boxes built from independent alternating
    runs with geometric lengths; it starts occupied and ends empty, so the wrap joins
    no runs."""
    cells = []
    while sum(len(c) for c in cells) < boxes:
        cells.append(np.ones(rng.geometric(1 - occupied_p), bool))
        cells.append(np.zeros(rng.geometric(1 - empty_p), bool))
    return np.concatenate(cells)


def occupancy_state(ring):
    """One particle at the centre of every occupied box, ring length = number of boxes."""
    centres = np.nonzero(ring)[0] + 0.5
    return state_from_arrays(centres, np.zeros_like(centres), float(len(ring)))


def test_iia_exact_for_independent_runs_measured_through_observables():
    ring = independent_runs_ring(np.random.default_rng(2), 30_000, 0.5, 0.8)
    got = observables.measure(occupancy_state(ring), "C_nn,O,E", boxes=len(ring))
    s = np.array([0.05, 0.2, 1.0])
    predicted = theory.iia_correlation_laplace(s, got["O"][0], got["E"][0])
    measured = theory.measured_correlation_laplace(got["C_nn"][0], s)
    np.testing.assert_allclose(measured, predicted, rtol=0.01)
    swapped = theory.iia_correlation_laplace(s, got["E"][0], got["O"][0])
    assert np.all(np.abs(measured / swapped - 1) > 0.1)


def test_measured_correlation_laplace_of_a_hand_made_ring():
    ring = np.zeros(40, bool)
    ring[[0, 1, 10, 11, 12, 25]] = True
    c_nn = np.asarray(observables.measure(occupancy_state(ring), "C_nn", boxes=40)["C_nn"][0])
    s = 0.3
    c = c_nn / c_nn[0]
    want = sum(c[x] * np.exp(-s * x) for x in range(21)) + sum(c[20] * np.exp(-s * x) for x in range(21, 2000))
    np.testing.assert_allclose(theory.measured_correlation_laplace(c_nn, s), want, rtol=1e-12)


def synthetic_ratio(t, slope):
    """0.5 at t = 1 rising linearly in log t to 1 at t = 30, then 1 - slope log(t / 30):
    crosses 0.9 downward at t_1 = 30 exp(0.1 / slope)."""
    log_t = np.log(t)
    rising = 0.5 + 0.5 * log_t / np.log(30)
    return np.where(t <= 30, rising, 1 - slope * (log_t - np.log(30)))


def test_crossover_time_on_synthetic_curves():
    t = np.unique(np.concatenate([np.geomspace(1, 1e4, 41), [30.0]]))
    slopes = np.array([0.05, 0.1, 0.2])
    sticky = t ** (2 / 3) * np.ones((4, 1))
    granular = sticky[:3] * synthetic_ratio(t, slopes[:, None])
    granular = np.vstack([granular, sticky[3] * synthetic_ratio(t, 0.0)])  # never leaves
    result = theory.crossover_time(t, granular, sticky)
    exact = 30 * np.exp(0.1 / slopes)
    np.testing.assert_allclose(result.per_realization[:3], exact, rtol=1e-12)
    assert np.isnan(result.per_realization[3]) and result.crossed == 3
    np.testing.assert_allclose(result.mean, exact.mean())
    np.testing.assert_allclose(result.stderr, exact.std(ddof=1) / np.sqrt(3))
    late = theory.crossover_time(t, granular[:3], sticky[:3], after=100.0)
    assert np.all(np.isnan(late.per_realization[1:])) and late.crossed == 1  # 30 e, 30 e^0.5 < 100
    one = theory.crossover_time(t, granular[0], sticky[0], threshold=0.8)
    np.testing.assert_allclose(one.per_realization, [30 * np.exp(0.2 / 0.05)], rtol=1e-12)
    assert one.stderr == np.inf


def test_rho2_delta_collapse_and_collapse_quality():
    def f(u):
        return u ** (2 / 3) / (1 + u) ** 0.5

    t = np.geomspace(1, 1e5, 200)
    curves = [theory.rho2_delta_collapse(t, f(t * d) / d ** (2 / 3), d) for d in (0.001, 0.002, 0.004)]
    assert theory.collapse_quality(curves) < 1e-8
    raw = [(t, f(t * d) / d ** (2 / 3)) for d in (0.001, 0.002, 0.004)]
    assert theory.collapse_quality(raw) > 0.01
    x = np.linspace(1, 10, 5)
    shifted = [(x, np.exp(c) * x**2) for c in (0.0, 1.0, 2.0)]  # pair log factors 1, 2, 1
    np.testing.assert_allclose(theory.collapse_quality(shifted), (1 + 4 + 1) / 3)


def test_scaling_forms():
    rho = np.array([1.0, 8.0])
    z, scaled = theory.density_distribution_collapse(rho, np.array([0.5, 0.25]), 8.0)
    np.testing.assert_allclose(z, [0.25, 2.0])
    np.testing.assert_allclose(scaled, [8.0, 4.0])
    z, scaled = theory.empty_interval_collapse(np.array([4.0]), np.array([0.5]), 8.0)
    np.testing.assert_allclose([z[0], scaled[0]], [1.0, 2.0])
    z, scaled = theory.structure_factor_collapse(np.array([0.1]), np.array([30.0]), 10.0)
    np.testing.assert_allclose([z[0], scaled[0]], [1.0, 3.0])
    z, scaled = theory.velocity_correlation_collapse(np.array([5.0]), np.array([0.01]), 10.0, 10.0)
    np.testing.assert_allclose([z[0], scaled[0]], [0.5, 1.0])
    np.testing.assert_allclose(theory.granular_velocity_correlation(0.0), 3.0)
    np.testing.assert_allclose(theory.power_law(8.0, theory.STICKY_RHO2_EXPONENT, 2.0), 8.0)


@pytest.mark.parametrize("call,match", [
    (lambda: theory.iia_correlation_laplace(0.0, [1.0], [1.0]), "s must"),
    (lambda: theory.iia_correlation_laplace(1.0, [0.0], [1.0]), "occupied_runs"),
    (lambda: theory.crossover_time([1.0, 1.0], [1.0, 1.0], [1.0, 1.0]), "increasing"),
    (lambda: theory.crossover_time([1.0, 2.0], [1.0, 1.0], [1.0]), "shape"),
    (lambda: theory.collapse_quality([([1.0, 2.0], [1.0, 2.0]), ([3.0, 4.0], [1.0, 2.0])]), "common"),
    (lambda: theory.rho2_delta_collapse([1.0], [1.0], 0.0), "delta"),
    (lambda: theory.measured_correlation_laplace([0.0, 1.0], 1.0), "c_nn"),
])
def test_bad_input(call, match):
    with pytest.raises(InputError, match=match):
        call()
