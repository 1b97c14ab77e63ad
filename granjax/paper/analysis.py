"""Fits and estimators the experiments apply to ensembles: power laws,
exponentials, the Porod exponent theta from a structure factor's tail and from
a correlation's small-x form, crossover times, jackknife error bars over
realizations, and the formatting of a fitted number with its error."""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np
import xarray as xr

from ..ensemble import jackknife_stderr, local_slope, log_bin, log_bin_index, power_law_fit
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


def half_spread(values) -> float:
    """Half the spread (max - min) / 2 of the finite ``values``, NaN if none: the
    systematic error of a value measured with several windows or estimators."""
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    return float((values.max() - values.min()) / 2) if values.size else math.nan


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
    return full, float(jackknife_stderr(partial[np.isfinite(partial)]))


GROWTH_FIT_STARTS = (10.0, 30.0, 100.0)
"""Starts of the other windows of :func:`growth_exponent` (the paper's t_c < t: after t_c
~ 1 / delta at delta 0.001 ... 0.01)."""


def growth_exponent(times, per_realization, lo: float, ends, starts=GROWTH_FIT_STARTS
                    ) -> tuple[float, float, float, float]:
    """(exponent, fit error, jackknife error, systematic) of <rho^2> ~ t^a fitted to the
    ensemble mean of ``per_realization`` (R, T) on lo <= t <= ends[0]; the systematic
    error is half the spread of the exponent over the windows ``starts`` x ``ends``."""
    mean = per_realization.mean(axis=0)
    exponent, fit_error, _ = fit_power_law(times, mean, lo, ends[0])
    _, jackknife_error = jackknife(lambda r: fit_power_law(times, r, lo, ends[0])[0], per_realization)
    return exponent, fit_error, jackknife_error, half_spread(
        [exponent] + [fit_power_law(times, mean, start, end)[0] for start in starts for end in ends])


def growth_exponents(stacked, t1: dict, sticky_from: float, granular_from: float) -> dict:
    """{case: :func:`growth_exponent`} of a run stacked by case with t_1 at every threshold
    (:func:`with_crossover_times`; ``t1``: :func:`crossover_times`): the sticky gas on
    sticky_from <= t <= the last time, each granular case on granular_from <= t <= its t_1
    (the last time where it is not reached), with the ends at every threshold where t_1 is
    reached among the windows of its systematic error."""
    times = stacked["time"].values
    per_realization = stacked["rho2_per_realization"].transpose("case", "realization", "time")
    exponents = {"sticky": growth_exponent(times, per_realization.sel(case="sticky").values, sticky_from,
                                           [times[-1]])}
    for case, crossing in t1.items():
        reached = stacked["t1"].sel(case=case).values
        ends = [crossing.value if np.isfinite(crossing.value) else times[-1]] + list(reached[np.isfinite(reached)])
        exponents[case] = growth_exponent(times, per_realization.sel(case=case).values, granular_from, ends)
    return exponents


GROWTH_EXPONENT_ATTRS = ("rho2_exponent", "rho2_exponent_stderr", "rho2_exponent_jackknife_stderr",
                         "rho2_exponent_systematic")
"""The dataset attributes of :func:`growth_exponent_attrs`, one per field of :func:`growth_exponent`."""


def growth_exponent_attrs(exponents: dict) -> dict:
    """``fit_cases`` and the :data:`GROWTH_EXPONENT_ATTRS` arrays of :func:`growth_exponents`, in its case order."""
    cases = list(exponents)
    return dict(fit_cases=", ".join(cases), **{name: np.array([exponents[case][field] for case in cases])
                                               for field, name in enumerate(GROWTH_EXPONENT_ATTRS)})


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


def half_decay_length(occupation_correlation) -> float:
    """The clusters' width from the occupation correlation C_nn(x) (x = 0..M-1 boxes):
    the first x where g(x) = (C_nn(x) - phi^2) / (phi - phi^2) falls to 1/2
    (phi = C_nn(0), the occupied fraction; g(0) = 1, g -> 0 far apart), linearly
    interpolated; NaN if it does not on the half ring."""
    c = np.asarray(occupation_correlation, float)
    phi = c[0]
    if not 0 < phi < 1:
        return math.nan
    return _first_fall(((c - phi**2) / (phi - phi**2))[: c.size // 2 + 1], 0.5)


def first_zero_length(density_correlation, background: float = 1.0) -> float:
    """The first x where C_rhorho(x) - ``background`` (rho_mean^2) reaches 0, linearly
    interpolated: the distance over which a box's excess density stays correlated
    (the clusters' width); NaN if it does not on the half ring."""
    c = np.asarray(density_correlation, float)
    return _first_fall((c - background)[: c.size // 2 + 1], 0.0)


def gap_weighted_length(empty_runs, run_length) -> float:
    """The mean empty run length weighted by length, sum l^2 E(l) / sum l E(l): the
    gap a randomly chosen empty box lies in, which the large gaps between clusters
    dominate (the plain mean M / runs is dominated by the many short gaps inside
    spread clusters). NaN without empty boxes."""
    e, l = np.asarray(empty_runs, float), np.asarray(run_length, float)
    weight = np.sum(l * e)
    return float(np.sum(l * l * e) / weight) if weight > 0 else math.nan


def _first_fall(values: np.ndarray, level: float) -> float:
    """First x (index, linearly interpolated) where ``values`` falls to ``level``."""
    below = np.nonzero(values <= level)[0]
    if below.size == 0 or below[0] == 0:
        return math.nan if below.size == 0 else 0.0
    j = below[0]
    return float(j - 1 + (values[j - 1] - level) / (values[j - 1] - values[j]))


class FlatFit(NamedTuple):
    """A power law fitted where its local slope is flat: the exponent, its fit error
    (a lower bound), the window [lo, hi] it used (NaNs if there is no flat range) and
    the local slopes (midpoints, slopes) of the points it was given."""

    exponent: float
    stderr: float
    lo: float
    hi: float
    slope_x: np.ndarray
    slope: np.ndarray


FLAT_TOLERANCE = 0.15
"""A local slope is flat where it stays within this of the median over the range."""
FLAT_MINIMUM_POINTS = 4
FLAT_MINIMUM_SPAN = 3.0
"""A flat range holds at least 4 points and spans at least a factor 3 in x."""


FLAT_PICKS = ("widest", "lowest", "highest")


def flat_fit(x, y, lo: float, hi: float, tolerance: float = FLAT_TOLERANCE, pick: str = "widest") -> FlatFit:
    """The exponent of y ~ x^a fitted on the widest range inside [lo, hi] (``pick``
    "lowest" / "highest": the widest of those that start at the smallest x / end at
    the largest x, the asymptotic tail of a structure factor) where the local slope
    d log y / d log x between consecutive points is flat: every local slope in it within
    ``tolerance`` of their median, at least :data:`FLAT_MINIMUM_POINTS` points spanning
    a factor :data:`FLAT_MINIMUM_SPAN`. ``x`` increasing, ``y`` already smooth
    (log-binned or cumulative). NaNs when there is no such range: the curve is not a
    power law there, and no exponent is reported."""
    x, y = np.ravel(np.asarray(x, float)), np.ravel(np.asarray(y, float))
    keep = (x > 0) & (y > 0) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size < 2:
        return FlatFit(math.nan, math.nan, math.nan, math.nan, np.empty(0), np.empty(0))
    if pick not in FLAT_PICKS:
        raise InputError(f"pick must be one of {', '.join(FLAT_PICKS)}; got {pick!r}")
    mid, slope = local_slope(x, y)
    inside = np.nonzero((x >= lo) & (x <= hi))[0]
    flat = []
    for first in range(inside.size):
        for last in range(inside.size - 1, first, -1):
            i, j = inside[first], inside[last]
            if j - i + 1 < FLAT_MINIMUM_POINTS or x[j] / x[i] < FLAT_MINIMUM_SPAN:
                break
            slopes = slope[i:j]
            if np.all(np.abs(slopes - np.median(slopes)) <= tolerance):
                flat.append((i, j))
                break
    best = None
    if flat:
        if pick == "lowest":
            flat = [r for r in flat if r[0] == min(i for i, _ in flat)]
        elif pick == "highest":
            flat = [r for r in flat if r[1] == max(j for _, j in flat)]
        best = max(flat, key=lambda r: x[r[1]] / x[r[0]])
    if best is None:
        return FlatFit(math.nan, math.nan, math.nan, math.nan, mid, slope)
    i, j = best
    exponent, error, _ = fit_power_law(x[i:j + 1], y[i:j + 1], x[i], x[j])
    return FlatFit(exponent, error, float(x[i]), float(x[j]), mid, slope)


def log_binned_rows(x, rows, bins_per_decade: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """(centres, binned) of ``rows`` (..., X) sampled at ``x`` averaged over the
    logarithmic bins of :func:`granjax.ensemble.log_bin` (x <= 0 dropped): the same
    bins and means, for every row at once."""
    x, rows = np.asarray(x, float), np.asarray(rows, float)
    positive = x > 0
    index = log_bin_index(x[positive], bins_per_decade)
    count = np.bincount(index)
    average = np.zeros((positive.sum(), count.size))
    average[np.arange(index.size), index] = 1.0 / count[index]
    return np.exp(np.bincount(index, np.log(x[positive])) / count), rows[..., positive] @ average


COLLAPSE_CHI2 = 3.0
"""Curves collapse when chi^2 per point of their difference is at most this."""


def collapse_chi2(reference, curve) -> float:
    """chi^2 per point of log ``curve`` against log ``reference``, each (x, y, relative
    error of y), the reference interpolated linearly in log x - log y at the curve's x
    inside its range, the two errors added in quadrature: about 1 when two scaled curves
    agree within their statistics. NaN with no common point."""
    rx, ry, re = (np.asarray(a, float) for a in reference)
    cx, cy, ce = (np.asarray(a, float) for a in curve)
    keep = (rx > 0) & (ry > 0)
    rx, ry, re = rx[keep], ry[keep], re[keep]
    inside = (cx >= rx.min()) & (cx <= rx.max()) & (cy > 0) if rx.size else np.zeros(cx.shape, bool)
    if not inside.any():
        return math.nan
    at = np.log(cx[inside])
    difference = np.log(cy[inside]) - np.interp(at, np.log(rx), np.log(ry))
    variance = ce[inside] ** 2 + np.interp(at, np.log(rx), re) ** 2
    return float(np.mean(difference**2 / variance))


def cumulative_tail(distribution, points_per_decade: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """(l, F(l)) of F(l) = sum_(l' >= l) D(l') for a distribution D at l = 1, 2, ...,
    at about ``points_per_decade`` log-spaced integers: smooth where D is noisy, and
    D ~ l^a gives F ~ l^(a + 1)."""
    d = np.asarray(distribution, float)
    tail = np.cumsum(d[::-1])[::-1]
    count = max(2, int(points_per_decade * math.log10(max(d.size, 10))) + 1)
    at = np.unique(np.round(np.geomspace(1, d.size, count)).astype(int))
    return at.astype(float), tail[at - 1]


def tail_exponent(distribution, lo: float, hi: float) -> FlatFit:
    """The exponent a of a run-length distribution D(l) ~ l^a from its cumulative tail
    (:func:`cumulative_tail`) on its flat range inside [lo, hi] (:func:`flat_fit`); the
    local slopes are those of F minus 1, i.e. local values of a."""
    l, tail = cumulative_tail(distribution)
    found = flat_fit(l, tail, lo, hi)
    return found._replace(exponent=found.exponent - 1, slope=found.slope - 1)


def binned_exponent(x, y, lo: float, hi: float, bins_per_decade: int = 5) -> FlatFit:
    """The exponent of y ~ x^a from y averaged over logarithmic bins
    (:func:`granjax.ensemble.log_bin`; positive bins only) on its flat range inside
    [lo, hi] (:func:`flat_fit`)."""
    x, y = np.ravel(np.asarray(x, float)), np.ravel(np.asarray(y, float))
    keep = (x > 0) & np.isfinite(y)
    if keep.sum() < 2:
        return flat_fit([], [], lo, hi)
    binned = log_bin(x[keep], y[keep], bins_per_decade)
    return flat_fit(binned.x, binned.y, lo, hi)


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
