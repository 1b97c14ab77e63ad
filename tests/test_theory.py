"""Scaling forms, the independent interval approximation, t_1 and the collapse measure."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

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


T_SYNTHETIC = np.unique(np.concatenate([np.geomspace(1, 1e4, 41), [30.0]]))


def synthetic_ensemble(slopes):
    """(granular, sticky) rho2 rows with the same sticky curve, so that the mean ratio
    is synthetic_ratio with the mean slope: it crosses h at 30 exp((1 - h) / mean slope)."""
    sticky = T_SYNTHETIC ** (2 / 3) * np.ones((len(slopes), 1))
    return sticky * synthetic_ratio(T_SYNTHETIC, np.asarray(slopes, float)[:, None]), sticky


def test_crossover_time_counts_every_realization():
    slopes = np.array([0.05, 0.1, 0.2, 0.0])  # the last one never leaves the sticky gas: censored
    granular, sticky = synthetic_ensemble(slopes)
    result = theory.crossover_time(T_SYNTHETIC, granular, sticky)
    own = 30 * np.exp(0.1 / slopes[:3])
    np.testing.assert_allclose(result.per_realization[:3], own, rtol=1e-12)
    assert np.isnan(result.per_realization[3]) and result.crossed == 3 and result.realizations == 4
    # the censored realization is in the mean ratio: t_1 is that of the mean of all four slopes
    np.testing.assert_allclose(result.value, 30 * np.exp(0.1 / slopes.mean()), rtol=1e-12)
    assert result.value > 30 * np.exp(0.1 / slopes[:3].mean()) * 1.3
    assert result.joined == 30.0 and np.isnan(result.lower_bound)
    # Kaplan-Meier median with the censored one last: the second of [30e^0.5, 30e, 30e^2, > 1e4]
    np.testing.assert_allclose(result.survival_median, 30 * np.e, rtol=1e-12)
    # delete-one jackknife of the mean-ratio crossing, by hand
    partial = np.array([30 * np.exp(0.1 / np.delete(slopes, i).mean()) for i in range(4)])
    np.testing.assert_allclose(result.stderr, np.sqrt(3 / 4 * np.sum((partial - partial.mean()) ** 2)), rtol=1e-12)


def test_crossover_time_censoring_and_thresholds():
    granular, sticky = synthetic_ensemble([0.0, 0.0, 0.01])
    censored = theory.crossover_time(T_SYNTHETIC, granular, sticky)  # mean slope 1/300: 30 e^30 > 1e4
    assert np.isnan(censored.value) and censored.lower_bound == 1e4 and censored.crossed == 0
    assert np.isnan(censored.survival_median)
    half = theory.crossover_time(T_SYNTHETIC, *synthetic_ensemble([0.05, 0.0]))
    assert half.crossed == 1 and half.survival_median == half.per_realization[0]  # S(t) <= 1/2 from there
    most = theory.crossover_time(T_SYNTHETIC, *synthetic_ensemble([0.05, 0.0, 0.0]))
    assert most.crossed == 1 and np.isnan(most.survival_median)  # more than half censored: no median
    never = theory.crossover_time(T_SYNTHETIC, *synthetic_ensemble([0.1, 0.2]), threshold=1.5)
    assert never.crossed == 0 and np.isnan(never.value) and np.isnan(never.lower_bound)
    assert np.all(np.isnan(never.per_realization))
    # threshold equal to the ratio at an output time: the first time strictly below counts
    one = theory.crossover_time(T_SYNTHETIC, *synthetic_ensemble([0.05]), threshold=0.8)
    np.testing.assert_allclose(one.per_realization, [30 * np.exp(0.2 / 0.05)], rtol=1e-12)
    np.testing.assert_allclose(one.value, one.per_realization[0], rtol=1e-12)
    assert np.isnan(one.stderr) and one.survival_median == one.value


def test_crossover_time_ignores_the_early_dip():
    """Before t_c the granular gas falls behind the sticky one and joins it later: the
    crossing counts after the mean ratio's maximum, not in that early dip."""
    t = np.geomspace(1, 1e4, 61)
    log_t = np.log10(t)
    dip = 1 - 0.4 * np.exp(-((log_t - 0.8) / 0.3) ** 2)  # down to 0.6 at t ~ 6, back to ~1 by t ~ 30
    leave = np.where(log_t > 2.5, 0.25 * (log_t - 2.5), 0.0)  # leaves after t ~ 316
    ratio = dip - leave
    sticky = t ** (2 / 3)
    result = theory.crossover_time(t, ratio * sticky, sticky, threshold=0.8)
    # the mean ratio is largest at the last output time before the gas leaves (log10 t = 37/15 < 2.5)
    assert result.joined == t[37] and 316 < result.value < 1e4
    np.testing.assert_allclose(result.value, 10 ** (2.5 + 0.2 / 0.25), rtol=1e-3)
    forced = theory.crossover_time(t, ratio * sticky, sticky, threshold=0.8, after=1.0)
    assert forced.value < 10 and forced.joined == 1.0  # from t = 1 on, the dip is the first fall
    np.testing.assert_allclose(forced.value, crossing_by_loop(t, ratio, 0.8, 1.0), rtol=1e-12)


def test_crossover_time_joins_after_the_dip_when_it_starts_highest():
    """Coarse boxes: the ratio starts at 1 (same initial states), dips below t_c and
    rejoins lower; the join is the maximum after the dip, not the first time."""
    t = np.geomspace(1, 1e4, 61)
    log_t = np.log10(t)
    ratio = 0.95 - 0.15 * np.exp(-((log_t - 0.8) / 0.3) ** 2) - np.where(log_t > 2.5, 0.25 * (log_t - 2.5), 0.0)
    ratio[0] = 1.0
    sticky = t ** (2 / 3)
    result = theory.crossover_time(t, ratio * sticky, sticky, threshold=0.9)
    # the maximum after the dip: the last output time before the gas leaves (log10 t = 37/15), not t = 1
    assert result.joined == t[37] and result.value > 316
    np.testing.assert_allclose(result.value, 10 ** (2.5 + 0.05 / 0.25), rtol=1e-3)
    noisy = ratio + np.where(np.arange(t.size) % 2, 0.01, 0.0) * (log_t > 1.5)  # wiggles below JOIN_RISE
    assert theory.crossover_time(t, noisy * sticky, sticky, threshold=0.9).joined == t[37]


def test_crossover_time_dip_at_exactly_the_join_rise():
    """A rise of exactly JOIN_RISE after a time makes it the dip (2^-16 and 2^-16 + JOIN_RISE
    differ by JOIN_RISE exactly in float64)."""
    dip = 2.0**-16
    top = dip + theory.JOIN_RISE
    assert top - dip == theory.JOIN_RISE
    t = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    ratio = np.array([0.03, dip, top, 0.019, 0.001])
    result = theory.crossover_time(t, ratio, np.ones_like(t), threshold=0.0195)
    assert result.joined == 4.0
    # linear in log t between (4, top) and (8, 0.019)
    np.testing.assert_allclose(result.value, 4.0 * 2.0 ** ((top - 0.0195) / (top - 0.019)), rtol=1e-12)
    short = ratio.copy()
    short[2] = np.nextafter(top, 0.0)  # just below the rise: no dip, the join is the first time
    assert theory.crossover_time(t, short, np.ones_like(t), threshold=0.0195).joined == 1.0


def test_crossover_time_realization_below_at_the_join():
    """A realization already below the threshold wherever the ensemble has joined left
    earlier: its crossing is the join time (a bound), and it is not censored."""
    granular, sticky = synthetic_ensemble([0.1, 0.1, 0.1])
    granular[2] *= 0.8
    result = theory.crossover_time(T_SYNTHETIC, granular, sticky)
    assert result.per_realization[2] == result.joined == 30.0 and result.crossed == 3


def crossing_by_loop(t, ratio, threshold, joined):
    """One realization's t_1 as crossover_time defines it, by a plain loop."""
    was_above = False
    for j in range(len(t)):
        if t[j] < joined:
            continue
        if ratio[j] >= threshold:
            was_above = True
        elif was_above and t[j] > joined:
            fraction = (ratio[j - 1] - threshold) / (ratio[j - 1] - ratio[j])
            return math.exp(math.log(t[j - 1]) + fraction * (math.log(t[j]) - math.log(t[j - 1])))
    return math.nan if was_above or all(r >= threshold for r, u in zip(ratio, t) if u >= joined) else joined


@given(st.lists(st.lists(st.sampled_from([0.5, 0.7, 0.8, 0.85, 0.9, 1.0]), min_size=6, max_size=6),
                min_size=1, max_size=4),
       st.sampled_from([0.7, 0.8, 0.9]), st.sampled_from([None, 1.0, 3.0, 4.0]))
def test_crossover_time_matches_a_loop(rows, threshold, after):
    """Ratios on a coarse grid that holds every threshold, so that equality, the join
    and realizations below the threshold at the join all occur."""
    t = np.array([1.0, 2.0, 3.0, 4.0, 6.0, 8.0])
    ratio = np.array(rows)
    sticky = np.outer(np.arange(1, ratio.shape[0] + 1), t ** (2 / 3))
    result = theory.crossover_time(t, ratio * sticky, sticky, threshold, after=after)
    mean_ratio = (ratio * sticky).mean(axis=0) / sticky.mean(axis=0)
    dip = next((j for j in range(len(t)) if max(mean_ratio[j:]) - mean_ratio[j] >= theory.JOIN_RISE), 0)
    joined = t[dip + int(np.argmax(mean_ratio[dip:]))] if after is None else after
    assert result.joined == joined
    if not np.any(mean_ratio[t >= joined] >= threshold):
        assert result.crossed == 0 and np.all(np.isnan(result.per_realization))
        return
    want = np.array([crossing_by_loop(t, row, threshold, joined) for row in ratio])
    np.testing.assert_allclose(result.per_realization, want, rtol=1e-12)
    np.testing.assert_allclose(result.value, crossing_by_loop(t, mean_ratio, threshold, joined), rtol=1e-12)
    assert result.crossed == np.isfinite(want).sum()


def test_rho2_delta_collapse_and_collapse_quality():
    def f(u):
        return u ** (2 / 3) / (1 + u) ** 0.5

    t = np.geomspace(1, 1e5, 200)
    curves = [theory.rho2_delta_collapse(t, f(t * d) / d ** (2 / 3), d) for d in (0.001, 0.002, 0.004)]
    assert theory.collapse_quality(curves) < 1e-8
    raw = [(t, f(t * d) / d ** (2 / 3)) for d in (0.001, 0.002, 0.004)]
    # by hand: the mean over the pairs and 64 log-spaced t of (ln y_i - ln y_j)^2, from the closed form
    grid = np.geomspace(1, 1e5, 64)
    logs = [np.log(f(grid * d) / d ** (2 / 3)) for d in (0.001, 0.002, 0.004)]
    want = np.mean([(logs[i] - logs[j]) ** 2 for i, j in ((0, 1), (0, 2), (1, 2))])
    np.testing.assert_allclose(theory.collapse_quality(raw), want, rtol=1e-3)
    assert want > 0.01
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
    # the paper's fit 3.0 exp(-1.25 z) (sec. V D): amplitude at z = 0, decay rate from z = 0.8 (e^-1) and 2
    np.testing.assert_allclose(theory.granular_velocity_correlation([0.0, 0.8, 2.0]),
                               [3.0, 3.0 / np.e, 3.0 * np.exp(-2.5)], rtol=1e-14)
    np.testing.assert_allclose(theory.power_law(8.0, theory.STICKY_RHO2_EXPONENT, 2.0), 8.0)


def test_sticky_exponents_follow_from_the_cluster_mass_scaling():
    """Carnevale et al. (1990): cluster masses grow as m ~ t^(2/3). At density 1 the clusters
    are m apart (L ~ m); a cluster moves with the mean of m independent velocities, v ~ m^(-1/2),
    so the energy per particle m v^2 / (2 m) ~ 1/m; one cluster of mass m per L boxes gives
    <rho^2> = m^2 / L ~ m; Frachebourg (1999): P(m) ~ m^(-1/2) for small m."""
    growth = 2 / 3
    assert theory.STICKY_LENGTH_EXPONENT == pytest.approx(growth, rel=1e-15)
    assert theory.STICKY_RHO2_EXPONENT == pytest.approx(2 * growth - growth, rel=1e-15)
    assert theory.STICKY_ENERGY_EXPONENT == pytest.approx(2 * (-growth / 2), rel=1e-15)
    assert theory.STICKY_SMALL_MASS_EXPONENT == -0.5 and theory.POROD_EXPONENT == -2
    # P(rho, t) = t^(-4/3) f1(rho / t^(2/3)) at any t falls on f1
    rho = np.arange(0.0, 300.0)
    for t in (10.0, 100.0, 1000.0):
        z, scaled = theory.density_distribution_collapse(rho, t ** (-4 / 3) * np.exp(-rho / t ** (2 / 3)), t)
        np.testing.assert_allclose(scaled, np.exp(-z), rtol=1e-12)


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
