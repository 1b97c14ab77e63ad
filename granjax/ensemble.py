"""Ensemble statistics over realizations, and the log-log tools used on them.

``ensemble_mean`` turns a dataset with a ``realization`` dimension into means and
standard errors, ``jackknife_stderr`` leave-one-out estimates into an error;
``log_bin``, ``local_slope`` and ``power_law_fit`` work on 1D numpy arrays (a
distribution or a time series of ensemble means).
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np
import xarray as xr

from .errors import InputError

REALIZATION = "realization"


def ensemble_mean(ds: xr.Dataset, dim: str = REALIZATION) -> xr.Dataset:
    """Mean over ``dim`` of every variable that has it, as ``<name>``, and its standard
    error std(ddof=1) / sqrt(R) as ``<name>_stderr``; attrs are kept. Variables without
    ``dim`` are copied unchanged. With a single realization the standard error is
    unknown and is set to +inf (never NaN), so weights 1 / stderr^2 are 0.

    The distributions (``P_rho``, ``O``, ``E``) are averaged as stored, i.e. the mean
    of per-realization normalized distributions.
    """
    if dim not in ds.dims:
        raise InputError(f"dataset has no {dim!r} dimension; dims are {tuple(ds.dims)}")
    realizations = ds.sizes[dim]
    out = {}
    for name, variable in ds.data_vars.items():
        if dim not in variable.dims:
            out[name] = variable
            continue
        mean = variable.mean(dim)
        mean.attrs = dict(variable.attrs)
        if realizations > 1:
            stderr = variable.std(dim, ddof=1) / np.sqrt(realizations)
        else:
            stderr = xr.full_like(mean, np.inf, dtype=np.float64)
        stderr.attrs = dict(
            long_name=f"standard error of the ensemble mean of {variable.attrs.get('long_name', name)}",
            units=variable.attrs.get("units", ""),
            definition=f"std over {realizations} realization(s), ddof = 1, divided by sqrt(R); inf for R = 1",
        )
        out[name] = mean
        out[f"{name}_stderr"] = stderr
    result = xr.Dataset(out, attrs=dict(ds.attrs))
    result.attrs["realizations"] = realizations
    return result


class LogBinned(NamedTuple):
    """Log-binned data: geometric-mean abscissa, mean ordinate, its standard error
    (NaN where none was given), and the number of points per bin."""

    x: np.ndarray
    y: np.ndarray
    stderr: np.ndarray
    count: np.ndarray


def jackknife_stderr(leave_one_out, axis: int = 0):
    """The delete-one jackknife standard error of an estimate from its n leave-one-out
    values e_i along ``axis``: sqrt((n - 1) / n sum_i (e_i - <e>)^2), the spread
    between realizations (not a fit's residuals); NaN for n < 2."""
    values = np.asarray(leave_one_out, dtype=np.float64)
    count = values.shape[axis]
    if count < 2:
        return np.full(np.delete(values.shape, axis), np.nan)[()]
    return np.sqrt((count - 1) / count * np.sum((values - values.mean(axis=axis, keepdims=True)) ** 2, axis=axis))


def log_bin(x, y, bins_per_decade: int = 10, stderr=None) -> LogBinned:
    """Average ``y(x)`` over logarithmic bins of ``x``: bin edges 10^(j / bins_per_decade).

    Meant for distributions sampled at every integer (P(rho), E(x)): the bin value is
    the arithmetic mean of the y in the bin (so a density stays a density), the bin
    abscissa the geometric mean of its x. Points with x <= 0 are dropped; empty bins are
    left out. ``stderr`` of y, if given, is propagated as sqrt(sum stderr^2) / count.
    """
    x, y = _one_dimensional(x, y)
    if isinstance(bins_per_decade, bool) or not isinstance(bins_per_decade, (int, np.integer)) or bins_per_decade < 1:
        raise InputError(f"bins_per_decade must be a positive integer; got {bins_per_decade!r}")
    se = np.full_like(y, np.nan) if stderr is None else _one_dimensional(x, stderr)[1]
    keep = x > 0
    x, y, se = x[keep], y[keep], se[keep]
    if x.size == 0:
        raise InputError("log_bin needs at least one point with x > 0")
    inverse = log_bin_index(x, bins_per_decade)
    count = np.bincount(inverse)
    mean_log_x = np.bincount(inverse, np.log(x)) / count
    mean_y = np.bincount(inverse, y) / count
    binned_se = np.sqrt(np.bincount(inverse, se**2)) / count
    return LogBinned(np.exp(mean_log_x), mean_y, binned_se, count)


def log_bin_index(x, bins_per_decade: int = 10) -> np.ndarray:
    """Logarithmic bin of each x > 0: floor(bins_per_decade log10 x) (edges
    10^(j / bins_per_decade)), renumbered 0, 1, ... over the bins that occur."""
    index = np.floor(np.log10(np.asarray(x, np.float64)) * bins_per_decade + 1e-9).astype(np.int64)
    return np.unique(index, return_inverse=True)[1].reshape(-1)


def local_slope(x, y) -> tuple[np.ndarray, np.ndarray]:
    """Local exponent d log y / d log x between consecutive points: returns the
    geometric midpoints sqrt(x_i x_(i+1)) and the slopes. Pairs with a non-positive x or
    y give NaN."""
    x, y = _one_dimensional(x, y)
    if x.size < 2:
        raise InputError("local_slope needs at least two points")
    with np.errstate(divide="ignore", invalid="ignore"):
        log_x = np.where(x > 0, np.log(np.where(x > 0, x, 1.0)), np.nan)
        log_y = np.where(y > 0, np.log(np.where(y > 0, y, 1.0)), np.nan)
        slope = np.diff(log_y) / np.diff(log_x)
    return np.exp((log_x[1:] + log_x[:-1]) / 2), slope


class PowerLawFit(NamedTuple):
    """y = amplitude * x^exponent, with standard errors; ``points`` used, and the
    chi^2 per degree of freedom of the log-log residuals (weighted fits only, else NaN)."""

    exponent: float
    exponent_stderr: float
    amplitude: float
    amplitude_stderr: float
    points: int
    reduced_chi2: float


def power_law_fit(x, y, stderr=None, x_range: Optional[tuple[float, float]] = None) -> PowerLawFit:
    """Least-squares fit of log y = log A + exponent log x.

    Unweighted: errors from the residual scatter (n - 2 degrees of freedom, n >= 3).
    Weighted by ``stderr`` of y: log-space errors stderr / y, weights their inverse
    squares, and parameter errors taken as absolute, (X^T W X)^-1 (n >= 2). Points at
    different x from the same realizations are correlated, which this ignores: treat
    the error bar as a lower bound. ``x_range`` = (lo, hi) keeps lo <= x <= hi.
    Non-positive x or y, and non-finite stderr or stderr <= 0, are dropped.
    """
    x, y = _one_dimensional(x, y)
    se = None if stderr is None else _one_dimensional(x, stderr)[1]
    keep = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if se is not None:
        keep &= np.isfinite(se) & (se > 0)
    if x_range is not None:
        lo, hi = x_range
        keep &= (x >= lo) & (x <= hi)
    x, y = x[keep], y[keep]
    needed = 3 if se is None else 2
    if x.size < needed:
        raise InputError(f"power_law_fit needs at least {needed} usable points; got {x.size}")
    design = np.stack([np.ones_like(x), np.log(x)], axis=1)
    log_y = np.log(y)
    weights = np.ones_like(x) if se is None else (y / se[keep]) ** 2
    normal = design.T @ (design * weights[:, None])
    coefficients = np.linalg.solve(normal, design.T @ (weights * log_y))
    residual = log_y - design @ coefficients
    covariance = np.linalg.inv(normal)
    if se is None:
        covariance *= residual @ residual / (x.size - 2)
        reduced_chi2 = np.nan
    else:
        reduced_chi2 = float(weights @ residual**2 / (x.size - 2)) if x.size > 2 else np.nan
    amplitude = float(np.exp(coefficients[0]))
    return PowerLawFit(
        exponent=float(coefficients[1]),
        exponent_stderr=float(np.sqrt(covariance[1, 1])),
        amplitude=amplitude,
        amplitude_stderr=float(amplitude * np.sqrt(covariance[0, 0])),
        points=int(x.size),
        reduced_chi2=reduced_chi2,
    )


def _one_dimensional(x, y) -> tuple[np.ndarray, np.ndarray]:
    try:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("expected numeric arrays") from None
    if x.ndim != 1 or x.shape != y.shape:
        raise InputError(f"expected two 1D arrays of the same length; got shapes {x.shape} and {y.shape}")
    return x, y
