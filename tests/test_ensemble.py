"""Ensemble means, log binning, local slopes and power-law fits."""

import math

import numpy as np
import pytest
import xarray as xr

from granjax import ensemble, observables
from granjax.errors import InputError
from granjax.state import initial_state


def measured_dataset(realizations=5, times=(1.0, 2.0)):
    """A dataset laid out as the writer does: realization, time, then the schema dims."""
    names = "rho2,P_rho,O,C_vv"
    specs = observables.schema(names, 40, 40.0, boxes=10, rho_max=8)
    state = initial_state(9, 40, 40.0, realizations=realizations)
    per_time = [observables.measure(state, names, boxes=10, rho_max=8) for _ in times]
    data = {}
    for name, spec in specs.items():
        values = np.stack([np.asarray(m[name]) for m in per_time], axis=1)
        data[name] = xr.Variable(("realization", "time") + spec.dims, values, spec.attrs)
    coords = {dim: c for spec in specs.values() for dim, c in spec.coords.items()}
    ds = xr.Dataset(data, coords=dict(coords, time=list(times)), attrs=dict(model="sticky"))
    ds["length"] = xr.DataArray(40.0, attrs=dict(units="1"))
    return ds


def test_ensemble_mean_and_stderr():
    ds = measured_dataset()
    out = ensemble.ensemble_mean(ds)
    for name in ("rho2", "P_rho", "O", "C_vv"):
        values = ds[name].values
        np.testing.assert_allclose(out[name].values, values.mean(0), rtol=1e-13)
        np.testing.assert_allclose(out[f"{name}_stderr"].values, values.std(0, ddof=1) / np.sqrt(5), rtol=1e-12)
        assert out[name].dims == ds[name].dims[1:]
        assert out[name].attrs == ds[name].attrs
        assert out[f"{name}_stderr"].attrs["units"] == ds[name].attrs["units"]
    assert float(out["length"]) == 40.0 and "length_stderr" not in out
    assert out.attrs["model"] == "sticky" and out.attrs["realizations"] == 5
    np.testing.assert_allclose(out["P_rho"].sum("rho"), 1.0)  # P_rho_overflow is 0 here


def test_single_realization_has_infinite_not_nan_stderr():
    out = ensemble.ensemble_mean(measured_dataset(realizations=1))
    for name in ("rho2", "P_rho"):
        assert np.all(np.isinf(out[f"{name}_stderr"].values))


def test_ensemble_mean_needs_the_dimension():
    with pytest.raises(InputError, match="realization"):
        ensemble.ensemble_mean(xr.Dataset({"a": ("time", [1.0, 2.0])}))


def test_log_bin_against_loops():
    x = np.arange(0, 1001, dtype=float)
    y = 1 / np.sqrt(np.maximum(x, 1)) + 0.01 * np.sin(x)
    se = 0.1 + 0.001 * x
    got = ensemble.log_bin(x, y, bins_per_decade=4, stderr=se)
    edges = 10 ** (np.arange(0, 14) / 4)
    want_x, want_y, want_se, want_n = [], [], [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        members = [i for i in range(1, 1001) if lo * (1 - 1e-12) <= x[i] < hi * (1 - 1e-12)]
        if members:
            want_x.append(np.exp(np.mean(np.log(x[members]))))
            want_y.append(np.mean(y[members]))
            want_se.append(np.sqrt(np.sum(se[members] ** 2)) / len(members))
            want_n.append(len(members))
    np.testing.assert_allclose(got.x, want_x, rtol=1e-12)
    np.testing.assert_allclose(got.y, want_y, rtol=1e-12)
    np.testing.assert_allclose(got.stderr, want_se, rtol=1e-12)
    assert list(got.count) == want_n and sum(want_n) == 1000


def test_local_slope_of_power_law_and_broken_power_law():
    x = np.geomspace(1, 100, 9)
    mid, slope = ensemble.local_slope(x, 3 * x**-0.5)
    np.testing.assert_allclose(mid, np.sqrt(x[1:] * x[:-1]))
    np.testing.assert_allclose(slope, -0.5)
    _, slope = ensemble.local_slope(x, np.where(x < 10, x, 100 / x))
    np.testing.assert_allclose(slope, [1.0] * 4 + [-1.0] * 4)
    _, slope = ensemble.local_slope([1.0, 2.0, 3.0], [1.0, 0.0, 1.0])
    assert np.all(np.isnan(slope))


def test_power_law_fit_recovers_exponent():
    x = np.geomspace(1, 1e3, 30)
    exact = ensemble.power_law_fit(x, 2.5 * x ** (2 / 3))
    np.testing.assert_allclose([exact.exponent, exact.amplitude], [2 / 3, 2.5], rtol=1e-12)
    assert exact.exponent_stderr < 1e-10
    rng = np.random.default_rng(3)
    sigma = 0.05
    exponents, errors = [], []
    for _ in range(200):
        y = 2.5 * x ** (2 / 3) * np.exp(sigma * rng.normal(size=x.size))
        fit = ensemble.power_law_fit(x, y)
        exponents.append(fit.exponent)
        errors.append(fit.exponent_stderr)
    exponents = np.array(exponents)
    expected_error = sigma / np.sqrt(np.sum((np.log(x) - np.log(x).mean()) ** 2))
    np.testing.assert_allclose(exponents.std(), expected_error, rtol=0.15)
    np.testing.assert_allclose(np.mean(errors), expected_error, rtol=0.1)
    assert abs(exponents.mean() - 2 / 3) < 4 * expected_error / np.sqrt(200)


def test_weighted_power_law_fit_uses_stderr_and_range():
    x = np.geomspace(1, 1e3, 30)
    rng = np.random.default_rng(4)
    relative = np.where(x < 30, 0.01, 0.3)
    y = x**-1.5 * np.exp(relative * rng.normal(size=x.size))
    y[-1] = 1e3  # a wild point whose stderr says it is worthless
    se = relative * y
    se[-1] = 1e6
    fit = ensemble.power_law_fit(x, y, stderr=se)
    assert abs(fit.exponent + 1.5) < 4 * fit.exponent_stderr and fit.exponent_stderr < 0.01
    assert fit.reduced_chi2 < 3
    # by hand: weighted least squares in log-log, log-space errors se / y (numpy's polyfit, w = 1 / sigma)
    sigma_log = se / y
    (slope, intercept), covariance = np.polyfit(np.log(x), np.log(y), 1, w=1 / sigma_log, cov="unscaled")
    residual = np.log(y) - (intercept + slope * np.log(x))
    np.testing.assert_allclose([fit.exponent, fit.amplitude], [slope, np.exp(intercept)], rtol=1e-10)
    np.testing.assert_allclose([fit.exponent_stderr, fit.amplitude_stderr],
                               [np.sqrt(covariance[0, 0]), np.exp(intercept) * np.sqrt(covariance[1, 1])], rtol=1e-8)
    np.testing.assert_allclose(fit.reduced_chi2, np.sum((residual / sigma_log) ** 2) / (x.size - 2), rtol=1e-8)
    assert fit.points == x.size
    ranged = ensemble.power_law_fit(x, y, x_range=(1, 30))
    assert ranged.points == int(np.sum(x <= 30)) and abs(ranged.exponent + 1.5) < 0.02
    np.testing.assert_allclose(ranged.exponent, np.polyfit(np.log(x[x <= 30]), np.log(y[x <= 30]), 1)[0], rtol=1e-10)
    assert np.isnan(ranged.reduced_chi2)  # unweighted
    assert abs(ensemble.power_law_fit(x, y).exponent + 1.5) > 0.05  # unweighted: spoiled by the wild point


@pytest.mark.parametrize("call,match", [
    (lambda: ensemble.power_law_fit([1.0, 2.0], [1.0, 2.0]), "at least 3"),
    (lambda: ensemble.power_law_fit([1.0, 2.0, 3.0], [1.0, 2.0]), "same length"),
    (lambda: ensemble.log_bin([1.0, 2.0], [1.0, 2.0], bins_per_decade=0), "bins_per_decade"),
    (lambda: ensemble.log_bin([0.0, -1.0], [1.0, 2.0]), "x > 0"),
    (lambda: ensemble.local_slope([1.0], [1.0]), "two points"),
    (lambda: ensemble.local_slope(["a"], [1.0]), "numeric"),
])
def test_bad_input(call, match):
    with pytest.raises(InputError, match=match):
        call()


def test_jackknife_stderr_is_the_leave_one_out_spread():
    # e = 1, 2, 3, 4: <e> = 2.5, sum of squares 5, error sqrt(3/4 5)
    assert ensemble.jackknife_stderr([1.0, 2.0, 3.0, 4.0]) == pytest.approx(math.sqrt(3.75), rel=1e-15)
    per_column = ensemble.jackknife_stderr(np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 8.0]]))
    np.testing.assert_allclose(per_column, [math.sqrt(3.75), math.sqrt(3 / 4 * 48)], rtol=1e-15)
    np.testing.assert_allclose(ensemble.jackknife_stderr(np.ones((3, 2)) * [[1.0], [2.0], [3.0]], axis=1), 0.0)
    assert math.isnan(ensemble.jackknife_stderr([2.0]))
