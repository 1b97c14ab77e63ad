"""Fits and estimators the experiments apply to ensemble means: power laws,
exponentials, the cusp exponent of a correlation, crossover times, and the
formatting of a fitted number with its error."""

from __future__ import annotations

import math

import numpy as np

from .ensemble import power_law_fit
from .errors import InputError
from .theory import crossover_time


def fit_power_law(x, y, lo: float, hi: float) -> tuple[float, float, float]:
    """(exponent, its standard error, amplitude) of y = A x^exponent over
    lo <= x <= hi (:func:`granjax.ensemble.power_law_fit`); NaNs when fewer
    than three usable points are left."""
    x, y = np.ravel(np.asarray(x, float)), np.ravel(np.asarray(y, float))
    try:
        fit = power_law_fit(x, y, x_range=(lo, hi))
    except InputError:
        return math.nan, math.nan, math.nan
    return fit.exponent, fit.exponent_stderr, fit.amplitude


def cusp_exponent(x, correlation, lo: float, hi: float) -> float:
    """theta of C(x) = a + b x^theta fitted on lo <= x <= hi (theta on a grid
    0.2..2 by 0.01, a and b by linear least squares): the Porod law is theta = 1,
    the late-time granular gas theta ~ 0.8 (their 2007 PRL). NaN when the best
    theta is an end of the grid: the data show no cusp of that form."""
    x, correlation = np.ravel(np.asarray(x, float)), np.ravel(np.asarray(correlation, float))
    keep = (x >= lo) & (x <= hi) & np.isfinite(correlation)
    if keep.sum() < 4:
        return math.nan
    x, correlation = x[keep], correlation[keep]
    thetas = np.arange(0.2, 2.0001, 0.01)
    residuals = [np.linalg.lstsq(np.stack([np.ones_like(x), x**theta], 1), correlation, rcond=None)[1]
                 for theta in thetas]
    residuals = [float(r[0]) if len(r) else math.inf for r in residuals]
    best = int(np.argmin(residuals))
    return float(thetas[best]) if 0 < best < len(thetas) - 1 else math.nan


def fit_exponential(x, y, lo: float, hi: float) -> tuple[float, float, float, float]:
    """(a, a_error, b, b_error) of y = a exp(-b x) fitted as a line in log y over
    lo <= x <= hi; two points give the line through them (errors NaN)."""
    x, y = np.ravel(np.asarray(x, float)), np.ravel(np.asarray(y, float))
    keep = (x >= lo) & (x <= hi) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if keep.sum() < 2:
        return (math.nan,) * 4
    if keep.sum() == 2:
        (slope, intercept), slope_error, intercept_error = np.polyfit(x[keep], np.log(y[keep]), 1), math.nan, math.nan
    else:
        (slope, intercept), covariance = np.polyfit(x[keep], np.log(y[keep]), 1, cov=True)
        slope_error, intercept_error = np.sqrt(np.diag(covariance))
    a = math.exp(intercept)
    return a, a * float(intercept_error), -float(slope), float(slope_error)


def mean_and_spread(values) -> tuple[float, float]:
    """Mean and standard deviation of the finite ``values`` (NaN, NaN if none)."""
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    return (float(values.mean()), float(values.std())) if values.size else (math.nan, math.nan)


def format_fit(value: float, error: float = math.nan) -> str:
    """'0.66 ± 0.01', '310 ± 20' (or 'n/a' for a fit that had too few points)."""
    if not np.isfinite(value):
        return "n/a"
    digits = 0 if abs(value) >= 100 else 2
    return f"{value:.{digits}f} ± {error:.{digits}f}" if np.isfinite(error) else f"{value:.{digits}f}"


CROSSOVER_THRESHOLD = 0.9
"""t_1: where granular <rho^2> falls below this fraction of the sticky one."""


def crossover_times(stacked, threshold: float = CROSSOVER_THRESHOLD) -> dict:
    """{case: :class:`granjax.theory.CrossoverTime`} of each granular case of
    :func:`granjax.study.run_cases`: where its <rho^2> falls below ``threshold`` times the
    sticky one, realization by realization (mean NaN if it never does)."""
    times = stacked["time"].values
    rho2 = stacked["rho2_per_realization"]
    sticky = rho2.sel(case="sticky").values
    return {case: crossover_time(times, rho2.sel(case=case).values, sticky, threshold)
            for case in stacked["case"].values if case != "sticky"}
