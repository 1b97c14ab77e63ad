"""Fits and estimators of granjax.paper.analysis on synthetic data with known answers."""

import math

import numpy as np
import pytest

from granjax.errors import InputError
from granjax.paper import analysis

X = np.arange(1.0, 200.0)


def test_power_law_and_exponential_fits_recover_known_laws():
    exponent, error, amplitude = analysis.fit_power_law(X, 3.0 * X**-0.5, 2.0, 100.0)
    assert exponent == pytest.approx(-0.5) and amplitude == pytest.approx(3.0) and error < 1e-8
    assert all(math.isnan(v) for v in analysis.fit_power_law(X, X, 500.0, 600.0))
    a, _, b, _ = analysis.fit_exponential(X / 10, 3.0 * np.exp(-1.25 * X / 10), 0.1, 2.0)
    assert (a, b) == pytest.approx((3.0, 1.25))


def test_cusp_exponent_keeps_its_convention():
    assert analysis.cusp_exponent(X, 0.3 + 0.01 * X**0.8, 1.0, 100.0) == pytest.approx(0.8)
    assert math.isnan(analysis.cusp_exponent(X, 1.0 / X, 1.0, 100.0))  # no cusp: best theta at the grid's end


@pytest.mark.parametrize("power, theta", [(1.0, 2.0), (0.5, 1.5), (-0.2, 0.8), (-0.5, 0.5)])
def test_correlation_theta_is_the_papers_theta(power, theta):
    # C = a + b x^(theta - 1): a linear cusp is Porod (theta = 2), a divergence x^-0.2 is theta = 0.8
    assert analysis.correlation_theta(X, 2.0 + 0.5 * X**power, 1.0, 100.0) == pytest.approx(theta)


def test_correlation_theta_without_a_power_form_is_nan():
    assert math.isnan(analysis.correlation_theta(X, np.exp(-X), 1.0, 100.0))
    assert math.isnan(analysis.correlation_theta(X[:3], X[:3], 1.0, 100.0))


def test_structure_factor_theta_from_the_scaled_tail():
    length = 40.0
    k = np.linspace(0.005, np.pi, 600)
    s = length * 7.0 * (k * length) ** -0.8  # S / L = 7 (k L)^-0.8
    theta, error = analysis.structure_factor_theta(k, s, length, (2.0, 50.0))
    assert theta == pytest.approx(0.8) and error < 1e-8
    negative = -s
    assert all(math.isnan(v) for v in analysis.structure_factor_theta(k, negative, length, (2.0, 50.0)))


def test_jackknife_of_a_mean_is_its_standard_error():
    rng = np.random.default_rng(0)
    samples = rng.normal(3.0, 1.0, size=(20, 4))
    value, error = analysis.jackknife(lambda mean: mean[1], samples)
    assert value == pytest.approx(samples[:, 1].mean())
    assert error == pytest.approx(samples[:, 1].std(ddof=1) / math.sqrt(20))
    assert math.isnan(analysis.jackknife(lambda mean: mean[0], samples[:1])[1])


def test_jackknife_of_a_fitted_exponent_follows_the_spread_between_realizations():
    rng = np.random.default_rng(1)
    exponents = rng.normal(-2.2, 0.3, size=30)
    samples = np.array([X**e for e in exponents])
    value, error = analysis.jackknife(lambda mean: analysis.fit_power_law(X, mean, 2.0, 50.0)[0], samples)
    # by hand: least-squares slopes in log-log on 2 <= x <= 50 of the full and the leave-one-out means
    window = (X >= 2.0) & (X <= 50.0)

    def slope(mean):
        return np.polyfit(np.log(X[window]), np.log(mean[window]), 1)[0]

    partial = np.array([slope(np.delete(samples, i, axis=0).mean(axis=0)) for i in range(30)])
    assert value == pytest.approx(slope(samples.mean(axis=0)), rel=1e-10)
    assert error == pytest.approx(math.sqrt(29 / 30 * np.sum((partial - partial.mean()) ** 2)), rel=1e-8)
    assert -2.6 < value < -1.8 and 0.02 < error < 0.3


def test_format_and_spread():
    assert analysis.format_fit(0.6667, 0.0123) == "0.67 ± 0.01"
    assert analysis.format_fit(1234.0, 56.0) == "1234 ± 56"
    assert analysis.format_fit(math.nan, 1.0) == "n/a"
    assert analysis.mean_and_spread([1.0, math.nan, 3.0]) == (2.0, 1.0)


def test_scaled_tail_theta_pools_the_output_times():
    k = np.linspace(0.001, np.pi, 2000)
    lengths = np.array([20.0, 40.0, 80.0])
    s = lengths[:, None] * 5.0 * (k[None, :] * lengths[:, None]) ** -2.0  # one g3(z) = 5 z^-2 for every t
    assert analysis.scaled_tail_theta(k, s, lengths, (2.0, 100.0)) == pytest.approx(2.0, rel=1e-4)  # bin means
    assert math.isnan(analysis.scaled_tail_theta(k, -s, lengths, (2.0, 100.0)))


def test_jackknife_takes_several_fields():
    rng = np.random.default_rng(2)
    a, b = rng.normal(2.0, 0.1, size=(10, 3)), rng.normal(4.0, 0.1, size=10)
    value, error = analysis.jackknife(lambda mean_a, mean_b: mean_a[0] / mean_b, a, b)
    assert value == pytest.approx(a[:, 0].mean() / b.mean())
    # both fields leave out the same realization
    partial = np.array([np.delete(a[:, 0], i).mean() / np.delete(b, i).mean() for i in range(10)])
    assert error == pytest.approx(math.sqrt(9 / 10 * np.sum((partial - partial.mean()) ** 2)), rel=1e-10)


def test_structure_factor_of_a_correlation():
    m = 64
    x = np.minimum(np.arange(m), m - np.arange(m))
    c = 1.0 + 0.5 * np.exp(-x / 3.0)
    raw = analysis.structure_factor(c, background=1.0, replace_origin=False)
    direct = np.array([np.sum((c - 1.0) * np.cos(2 * np.pi * j * np.arange(m) / m)) for j in range(m // 2 + 1)])
    np.testing.assert_allclose(raw, direct, atol=1e-12)
    peaked = c.copy()
    peaked[0] += 10.0  # a self term at x = 0 only: the replacement removes it
    np.testing.assert_allclose(analysis.structure_factor(peaked, 1.0), analysis.structure_factor(c, 1.0), atol=1e-12)


def test_cluster_lengths_of_known_correlations():
    # C_nn of an occupied fraction phi with g(x) = exp(-x / 4): half decay at 4 ln 2
    x = np.arange(400, dtype=float)
    phi = 0.2
    c_nn = phi**2 + (phi - phi**2) * np.exp(-x / 4)
    assert analysis.half_decay_length(c_nn) == pytest.approx(4 * np.log(2), abs=0.03)  # linear between integers
    c_nn_exact = c_nn.copy()
    c_nn_exact[3] = phi**2 + (phi - phi**2) * 0.5  # equality at an integer: that x exactly
    assert analysis.half_decay_length(np.minimum.accumulate(c_nn_exact)) == 3.0
    assert np.isnan(analysis.half_decay_length(np.full(400, phi)))  # never decays on the half ring
    # C_rhorho - 1 = cos(pi x / 10) e^(-x/50): first zero at x = 5
    c_rr = 1 + np.cos(np.pi * x / 10) * np.exp(-x / 50)
    assert analysis.first_zero_length(c_rr) == pytest.approx(5.0, abs=0.05)
    assert analysis.first_zero_length(np.r_[1.5, 1.0, 0.5], background=1.0) == 1.0
    # gap-weighted length: runs of 1 (count 90) and 100 (count 10): (90 + 1e5) / (90 + 1000)
    lengths = np.arange(1, 101, dtype=float)
    e = np.zeros(100)
    e[0], e[99] = 90, 10
    assert analysis.gap_weighted_length(e, lengths) == pytest.approx((90 + 10 * 100**2) / (90 + 10 * 100))
    assert analysis.gap_weighted_length(e / e.sum(), lengths) == pytest.approx(analysis.gap_weighted_length(e, lengths))
    assert np.isnan(analysis.gap_weighted_length(np.zeros(100), lengths))


def test_flat_fit_finds_the_power_law_range_and_nothing_where_there_is_none():
    x = np.geomspace(1, 1e4, 41)
    # slope -1 up to x = 100, then -3: the flat ranges are below and above the bend
    y = np.where(x <= 100, x**-1.0, 1e-2 * (x / 100) ** -3.0)
    widest = analysis.flat_fit(x, y, 1, 1e4)
    assert widest.hi / widest.lo == pytest.approx(100, rel=1e-9)
    lowest = analysis.flat_fit(x, y, 1, 1e4, pick="lowest")
    assert lowest.exponent == pytest.approx(-1.0) and lowest.lo == 1.0 and lowest.hi == pytest.approx(100)
    highest = analysis.flat_fit(x, y, 1, 1e4, pick="highest")
    assert highest.exponent == pytest.approx(-3.0) and highest.lo == pytest.approx(100)
    assert highest.hi == pytest.approx(1e4)
    # the two flat ranges are equally wide: the widest is one of them, whole, with its own exponent
    assert (widest.exponent, widest.lo, widest.hi) in [
        pytest.approx((lowest.exponent, lowest.lo, lowest.hi)), pytest.approx((highest.exponent, highest.lo, highest.hi))]
    inside = analysis.flat_fit(x, y, 2, 50)  # the window bounds the range: every grid point 2 <= x <= 50
    assert inside.exponent == pytest.approx(-1.0)
    assert inside.lo == pytest.approx(10**0.4) and inside.hi == pytest.approx(10**1.6)  # x = 10^(j/10), j = 4..16
    curved = analysis.flat_fit(x, np.exp(-np.log(x) ** 2), 1, 1e4)  # local slope -2 ln x: never flat
    assert np.isnan(curved.exponent) and curved.slope.size == x.size - 1
    short = analysis.flat_fit(x, x**-1.0, 1, 2.5)  # fewer than 4 points, span below 3
    assert np.isnan(short.exponent)
    with pytest.raises(InputError, match="pick"):
        analysis.flat_fit(x, y, 1, 10, pick="best")


def test_tail_exponent_of_a_discrete_power_law():
    l = np.arange(1, 20001, dtype=float)
    d = l ** -2.2
    found = analysis.tail_exponent(d / d.sum(), 10, 1000)
    assert found.exponent == pytest.approx(-2.2, abs=0.02)
    assert np.all(np.abs(found.slope[(found.slope_x > 10) & (found.slope_x < 1000)] + 2.2) < 0.06)
    at, tail = analysis.cumulative_tail(np.array([0.5, 0.25, 0.25]))
    np.testing.assert_array_equal(at, [1.0, 2.0, 3.0])  # every l of a short distribution
    np.testing.assert_allclose(tail, [1.0, 0.5, 0.25])
    binned = analysis.binned_exponent(l, d, 10, 1000)
    assert binned.exponent == pytest.approx(-2.2, abs=0.02)


def test_log_binned_rows_are_log_bin_of_each_row():
    from granjax.ensemble import log_bin

    rng = np.random.default_rng(3)
    x = np.arange(0, 300, dtype=float)  # x = 0 is dropped, as by log_bin
    rows = rng.random((2, 3, x.size))
    centres, binned = analysis.log_binned_rows(x, rows, 7)
    for index in np.ndindex(2, 3):
        one = log_bin(x, rows[index], 7)
        np.testing.assert_allclose(centres, one.x, rtol=1e-14)
        np.testing.assert_allclose(binned[index], one.y, rtol=1e-13)


def test_collapse_chi2_measures_the_offset_in_units_of_the_errors():
    x = np.geomspace(1, 100, 9)
    reference = (x, 3.0 * x**-0.5, np.full(x.size, 0.01))
    between = np.sqrt(x[1:] * x[:-1])  # a power law interpolates exactly in log-log
    same = (between, 3.0 * between**-0.5, np.full(between.size, 0.01))
    assert analysis.collapse_chi2(reference, same) == pytest.approx(0.0, abs=1e-20)
    shifted = (between, 3.0 * 1.05 * between**-0.5, np.full(between.size, 0.02))
    assert analysis.collapse_chi2(reference, shifted) == pytest.approx(math.log(1.05) ** 2 / (0.01**2 + 0.02**2))
    outside = (np.array([0.5, 200.0]), np.ones(2), np.full(2, 0.1))  # no point inside the reference's range
    assert math.isnan(analysis.collapse_chi2(reference, outside))
    partly = (np.array([0.5, 10.0]), np.array([1.0, 3.0 * 1.05 * 10**-0.5]), np.full(2, 0.02))
    assert analysis.collapse_chi2(reference, partly) == pytest.approx(math.log(1.05) ** 2 / (0.01**2 + 0.02**2))


def test_half_spread_is_the_systematic_error_of_the_finite_values():
    assert analysis.half_spread([0.6, 0.7, math.nan, 0.65]) == pytest.approx(0.05)
    assert analysis.half_spread([0.7]) == 0.0
    assert math.isnan(analysis.half_spread([math.nan, math.inf]))
