"""Fits and estimators the experiments apply to ensembles: power laws,
exponentials, the Porod exponent theta from a structure factor's tail and from
a correlation's small-x form, crossover times, jackknife error bars over
realizations, and the formatting of a fitted number with its error."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import xarray as xr

from ..ensemble import log_bin, power_law_fit
from ..errors import InputError
from ..theory import crossover_time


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
    """theta' of C(x) = a + b x^theta' fitted on lo <= x <= hi (theta' on a grid
    0.2..2 by 0.01, a and b by linear least squares): a linear cusp (Porod) is
    theta' = 1. NaN when the best theta' is an end of the grid (no cusp of that
    form). In the paper's convention theta = theta' + 1 (:func:`correlation_theta`
    also admits the power-law divergence theta' < 0)."""
    return _best_power(x, correlation, lo, hi, np.arange(0.2, 2.0001, 0.01))


def correlation_theta(x, correlation, lo: float, hi: float) -> float:
    """The paper's theta (S(k) ~ k^-theta at large k; Porod: theta = 2) from the
    small-x form of a correlation function in one dimension: C(x) = a + b x^(theta - 1)
    fitted on lo <= x <= hi, theta - 1 on a grid -0.95..1.5 by 0.01 without
    |theta - 1| < 0.02 (where x^(theta - 1) is a constant). A linear cusp gives
    theta = 2, a power-law divergence x^-0.2 gives theta = 0.8. NaN when the
    best exponent is an end of the grid."""
    grid = np.arange(-0.95, 1.5001, 0.01)
    exponent = _best_power(x, correlation, lo, hi, grid[np.abs(grid) >= 0.02 - 1e-12])
    return exponent + 1.0


def _best_power(x, correlation, lo, hi, grid) -> float:
    """The exponent on ``grid`` that fits C = a + b x^exponent best (least squares
    in a, b); NaN at the grid's ends or with fewer than four points."""
    x, correlation = np.ravel(np.asarray(x, float)), np.ravel(np.asarray(correlation, float))
    keep = (x >= lo) & (x <= hi) & np.isfinite(correlation) & (x > 0)
    if keep.sum() < 4:
        return math.nan
    x, correlation = x[keep], correlation[keep]
    residuals = [np.linalg.lstsq(np.stack([np.ones_like(x), x**power], 1), correlation, rcond=None)[1]
                 for power in grid]
    residuals = [float(r[0]) if len(r) else math.inf for r in residuals]
    best = int(np.argmin(residuals))
    return float(grid[best]) if 0 < best < len(grid) - 1 else math.nan


def structure_factor_theta(k, structure_factor, length: float, window: tuple[float, float]) -> tuple[float, float]:
    """The paper's theta and its standard error from the tail of a structure
    factor: S(k, t) / L ~ (k L)^-theta fitted on window[0] <= k L <= window[1]
    (points with S <= 0 left out); Porod is theta = 2. NaNs when fewer than three
    usable points are left."""
    k, structure_factor = np.ravel(np.asarray(k, float)), np.ravel(np.asarray(structure_factor, float))
    exponent, error, _ = fit_power_law(k * length, structure_factor / length, *window)
    return -exponent, error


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
CROSSOVER_THRESHOLDS = (0.9, 0.8, 0.7, 0.6)
"""The thresholds at which t_1 is also reported: the paper does not define t_1."""
CROSSOVER_FIELDS = dict(
    t1=("value", "t_1: the ensemble-mean ratio <rho^2>/<rho^2>_sticky falls below the threshold"),
    t1_stderr=("stderr", "delete-one jackknife error of t1 over realizations"),
    t1_crossed=("crossed", "realizations whose own ratio falls below the threshold by the last time"),
    t1_survival_median=("survival_median", "median of the realizations' own t_1, the censored ones counted as "
                                          "later than the last time (NaN: more than half censored)"),
    t1_lower_bound=("lower_bound", "the last time, where the mean ratio has not fallen below the threshold by "
                                   "then (t_1 is later)"),
    t1_joined=("joined", "crossings count after this time: where the mean ratio is largest"),
)
"""Dataset variables (case, threshold) of :func:`with_crossover_times`: the
:class:`granjax.theory.CrossoverTime` field each holds and its long_name."""


def crossover_times(stacked, threshold: float = CROSSOVER_THRESHOLD) -> dict:
    """{case: :class:`granjax.theory.CrossoverTime`} of each granular case of
    :func:`granjax.paper.study.run_cases`: where the ratio of its ensemble-mean <rho^2>
    to the sticky one falls below ``threshold``, from every realization."""
    times = stacked["time"].values
    rho2 = stacked["rho2_per_realization"]
    sticky = rho2.sel(case="sticky").values
    return {case: crossover_time(times, rho2.sel(case=case).values, sticky, threshold)
            for case in stacked["case"].values if case != "sticky"}


CROSSOVER_DEFINITION = (
    "t_1: where the ratio of the ensemble means <rho^2>_granular / <rho^2>_sticky (same initial states) first "
    "falls below the threshold after its maximum, log-interpolated between output times; error: delete-one "
    "jackknife over realizations (inf where a leave-one-out ensemble does not cross); every realization counts")


def crossover_attrs(found: dict, threshold: float = CROSSOVER_THRESHOLD) -> dict:
    """The attributes t1, t1_stderr, t1_crossed, t1_realizations, t1_survival_median,
    t1_lower_bound (one entry per case of ``found``, :func:`crossover_times` at
    ``threshold``), t1_cases, crossover_threshold and t1_definition."""
    cases = list(found)
    attrs = {name: np.array([float(getattr(found[case], field)) for case in cases])
             for name, (field, _) in CROSSOVER_FIELDS.items() if name != "t1_joined"}
    return dict(attrs, t1_realizations=np.array([found[case].realizations for case in cases]),
                t1_cases=", ".join(cases), crossover_threshold=threshold, t1_definition=CROSSOVER_DEFINITION)


def with_crossover_times(stacked, thresholds=CROSSOVER_THRESHOLDS):
    """``stacked`` with the variables of :data:`CROSSOVER_FIELDS` over (case, threshold):
    t_1 of every granular case at every threshold (NaN for the sticky case)."""
    found = {threshold: crossover_times(stacked, threshold) for threshold in thresholds}
    cases = stacked["case"].values
    variables = {}
    for name, (field, long_name) in CROSSOVER_FIELDS.items():
        values = np.array([[float(getattr(found[h][case], field)) if case in found[h] else math.nan
                            for h in thresholds] for case in cases])
        units = "1" if field == "crossed" else "t0"
        variables[name] = (("case", "threshold"), values, dict(long_name=long_name, units=units))
    threshold = xr.Variable("threshold", np.asarray(thresholds, float),
                            dict(long_name="threshold of <rho^2>_granular / <rho^2>_sticky", units="1"))
    return stacked.drop_vars(list(CROSSOVER_FIELDS), errors="ignore").assign_coords(threshold=threshold).assign(
        variables)


def jackknife(estimate: Callable[..., float], *samples) -> tuple[float, float]:
    """An estimate from ensemble means and its delete-one jackknife standard
    error over realizations: each of ``samples`` has the realizations on axis 0,
    and ``estimate(*means)`` maps their means over axis 0 to a number; the error
    is sqrt((R - 1) / R sum_i (e_(-i) - <e_(-i)>)^2), e_(-i) the estimate without
    realization i, so the spread between realizations, not a fit's residuals,
    sets the error bar. Leave-one-out estimates that are NaN are dropped; NaN
    error for R < 2."""
    samples = [np.asarray(sample, float) for sample in samples]
    count = samples[0].shape[0]
    full = float(estimate(*(sample.mean(axis=0) for sample in samples)))
    if count < 2:
        return full, math.nan
    totals = [sample.sum(axis=0) for sample in samples]
    partial = np.array([float(estimate(*((total - sample[i]) / (count - 1) for total, sample in zip(totals, samples))))
                        for i in range(count)])
    partial = partial[np.isfinite(partial)]
    if partial.size < 2:
        return full, math.nan
    return full, float(math.sqrt((partial.size - 1) / partial.size * np.sum((partial - partial.mean()) ** 2)))


def scaled_tail_theta(k, structure_factor, lengths, window: tuple[float, float]) -> float:
    """theta of S(k, t) / L(t) ~ (k L)^-theta with the output times pooled:
    ``structure_factor`` (T, K) at wavenumbers ``k`` (K,), coarsening lengths
    ``lengths`` (T,). Each time's S is averaged over logarithmic bins of k first
    (10 per decade; the noise averages out before any sign is looked at), the
    positive bins are scaled to (k L, S / L), and the pooled points are fitted on
    window[0] <= k L <= window[1]."""
    k, lengths = np.asarray(k, float), np.asarray(lengths, float)
    z, y = [], []
    for row, length in zip(np.asarray(structure_factor, float), lengths):
        binned = log_bin(k, row)
        positive = binned.y > 0
        z.append(binned.x[positive] * length)
        y.append(binned.y[positive] / length)
    z, y = np.concatenate(z), np.concatenate(y)
    if z.size < 3:
        return math.nan
    return -fit_power_law(z, y, *window)[0]


def structure_factor(correlation, background: float = 0.0, replace_origin: bool = True) -> np.ndarray:
    """sum_(x=0..M-1) [C'(x) - background] cos(k x) at k = 2 pi j / M, j = 0..M/2, of
    correlations C (..., M) on the ring; C'(0) = 2 C(1) - C(2) (the linear
    extrapolation, as for ``S_rhorho``) with ``replace_origin``, else C(0). The
    connected density structure factor is ``background = rho_mean^2``, which is
    -S_rhorho; it is linear in C, so it commutes with ensemble means."""
    c = np.array(correlation, dtype=np.float64)
    if replace_origin:
        c[..., 0] = 2 * c[..., 1] - c[..., 2]
    return np.fft.rfft(c - background, axis=-1).real
