"""Error metrics of an approximate run against the exact one, from the same
initial states: <rho^2>(t), a run-length distribution E(x, t) and the structure
factor S_rhorho(k, t), each against the exact ensemble's error bar and the
paired difference (benchmarks/bench_accuracy.py reports them; docs/accuracy.md
has the measured table).

Arrays are per realization: rho2 (R, T); E, S (R, T, K). "exact" and "mode"
come from the same initial states (row r of both is realization r).
"""

from __future__ import annotations

import math

import numpy as np

from .ensemble import log_bin_index

BINS_PER_DECADE = 10
RESOLVED = 3.0
"""S bins enter the relative error where |<S>_exact| > RESOLVED stderr."""


def output_times(t_max: float) -> list[float]:
    """1, 2, 5, 10, 20, 50, ... below t_max, then t_max."""
    times, decade = [], 1.0
    while True:
        for m in (1.0, 2.0, 5.0):
            if m * decade < t_max * (1 - 1e-12):
                times.append(m * decade)
            else:
                return times + [float(t_max)]
        decade *= 10


def stderr(values: np.ndarray) -> np.ndarray:
    """std (ddof = 1) over axis 0 / sqrt(R); inf for R = 1."""
    r = values.shape[0]
    if r < 2:
        return np.full(values.shape[1:], np.inf)
    return values.std(axis=0, ddof=1) / math.sqrt(r)


def _ratio(num, den):
    num, den = np.asarray(num, float), np.asarray(den, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.where(num == 0, 0.0, np.inf))
    return out


def rho2_errors(exact: np.ndarray, mode: np.ndarray) -> dict:
    """Errors of <rho^2>(t), max over the output times t:

    rel: |<rho2>_mode - <rho2>_exact| / <rho2>_exact;
    over_stderr: |difference| / stderr of <rho2>_exact (the exact ensemble's error bar);
    paired_z: |difference| / stderr of the paired difference (rho2_mode - rho2_exact
        per realization); below ~2 the difference is not resolved by these R;
    r_resolve: R at which the exact ensemble's stderr would fall to |difference|,
        min over t of (std_exact / |difference|)^2 (inf when the difference is 0).
    """
    exact, mode = np.asarray(exact, float), np.asarray(mode, float)
    diff = mode.mean(0) - exact.mean(0)
    se = stderr(exact)
    se_pair = stderr(mode - exact)
    std = se * math.sqrt(exact.shape[0])
    return dict(
        rel=float(np.max(_ratio(np.abs(diff), exact.mean(0)))),
        over_stderr=float(np.max(_ratio(np.abs(diff), se))),
        paired_z=float(np.max(_ratio(np.abs(diff), se_pair))),
        r_resolve=float(np.min(_ratio(std, np.abs(diff)) ** 2)),
    )


def _binned(values: np.ndarray, index: np.ndarray, how: str) -> np.ndarray:
    """Sum ("sum") or mean ("mean") of the last axis over the bins ``index``."""
    onehot = np.zeros((index.size, index.max() + 1))
    onehot[np.arange(index.size), index] = 1.0
    out = values @ onehot
    if how == "mean":
        out /= onehot.sum(axis=0)
    return out


def _rms(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values**2))) if values.size else 0.0


def distribution_errors(exact: np.ndarray, mode: np.ndarray) -> dict:
    """Errors of a run-length distribution E(x, t), x = 1..M (arrays (R, T, M)).

    E is log-binned into bin masses P_b = sum_(x in b) E(x), bins 10 per decade
    (edges 10^(j/10)); per output time, with D_b = <P_b>_mode - <P_b>_exact:
    l1 = sum_b |D_b| (0..2, twice the total-variation distance of the binned
    distributions); over_stderr = rms over bins of |D_b| / stderr(<P_b>_exact);
    paired_z = rms over bins of |D_b| / stderr of the paired difference (~1 for
    pure noise). Bins with a zero error bar (never populated) are left out.
    Each is the max over output times.
    """
    index = log_bin_index(np.arange(1, exact.shape[-1] + 1), BINS_PER_DECADE)
    return _binned_errors(_binned(np.asarray(exact, float), index, "sum"),
                          _binned(np.asarray(mode, float), index, "sum"), relative=False)


def spectrum_errors(exact: np.ndarray, mode: np.ndarray) -> dict:
    """Errors of S_rhorho(k, t), k = 2 pi j / M, j = 0..M/2 (arrays (R, T, M/2 + 1)).

    k = 0 is dropped; S is log-binned in j (bin mean, 10 per decade); per output
    time, with D_b = <S_b>_mode - <S_b>_exact: rel_l2 = sqrt(mean over resolved
    bins of (D_b / <S_b>_exact)^2), a bin being resolved where |<S_b>_exact| >
    3 stderr; over_stderr and paired_z as for E (all bins). Max over output times.
    """
    exact, mode = np.asarray(exact, float)[..., 1:], np.asarray(mode, float)[..., 1:]
    index = log_bin_index(np.arange(1, exact.shape[-1] + 1), BINS_PER_DECADE)
    return _binned_errors(_binned(exact, index, "mean"), _binned(mode, index, "mean"), relative=True)


def _binned_errors(exact: np.ndarray, mode: np.ndarray, relative: bool) -> dict:
    diff = mode.mean(0) - exact.mean(0)  # (T, B)
    se, se_pair, mean = stderr(exact), stderr(mode - exact), exact.mean(0)
    keep = se > 0
    size, over, paired = [], [], []
    for t in range(diff.shape[0]):
        d, k = np.abs(diff[t]), keep[t]
        if relative:
            resolved = np.abs(mean[t]) > RESOLVED * se[t]
            size.append(_rms(d[resolved] / np.abs(mean[t][resolved])) if resolved.any() else 0.0)
        else:
            size.append(float(d.sum()))
        over.append(_rms(_ratio(d[k], se[t][k])))
        paired.append(_rms(_ratio(d[k], se_pair[t][k])))
    name = "rel_l2" if relative else "l1"
    return {name: max(size), "over_stderr": max(over), "paired_z": max(paired)}
