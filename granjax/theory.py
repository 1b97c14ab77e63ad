"""Scaling forms, exact sticky-gas exponents, the independent interval approximation
(IIA) and the crossover time t_1, for collapses and overlays of measured data.

Units as in :mod:`granjax.observables`: lengths and run lengths in boxes (box
length 1 and density 1 in the paper), times in the simulation's units.

Exact results for the sticky gas (ballistic aggregation from uniformly spread
particles with independent velocities): the number of clusters per unit length
and the kinetic energy per particle decay as t^(-2/3), the typical cluster mass
and spacing grow as t^(2/3), and the mass distribution behaves as m^(-1/2) for
masses much below the typical one. Scaling: G. F. Carnevale, Y. Pomeau and
W. R. Young, Phys. Rev. Lett. 64, 2913 (1990); exact solution: L. Frachebourg,
Phys. Rev. Lett. 82, 1502 (1999). With one cluster per box and density 1 these
give <rho^2> ~ t^(2/3) and P(rho, t) = t^(-4/3) f1(rho / t^(2/3)), f1(z) ~ z^(-1/2)
for z << 1 (Shinde, Das & Rajesh, eqs. (0pms), (0epgn)).
"""

from __future__ import annotations

from typing import NamedTuple, Optional, Sequence

import numpy as np

from .ensemble import jackknife_stderr
from .errors import InputError
from . import validate

STICKY_RHO2_EXPONENT = 2 / 3
"""<rho^2>(t) ~ t^(2/3) (sticky gas; granular for t_c < t < t_1)."""
STICKY_ENERGY_EXPONENT = -2 / 3
"""Kinetic energy per particle ~ t^(-2/3) (Carnevale et al. 1990, Frachebourg 1999)."""
STICKY_LENGTH_EXPONENT = 2 / 3
"""Coarsening length (cluster spacing, typical mass) ~ t^(2/3)."""
STICKY_SMALL_MASS_EXPONENT = -1 / 2
"""Mass (density) distribution ~ m^(-1/2) for m << t^(2/3) (Frachebourg 1999)."""
POROD_EXPONENT = -2
"""S(k) / L ~ (k L)^(-2) for k L >> 1 in one dimension (Porod law, clean ordering)."""
GRANULAR_CVV_AMPLITUDE = 3.0
GRANULAR_CVV_DECAY = 1.25
"""The paper's fit of the granular t^2 C_vv: 3.0 exp(-1.25 x / L) (sec. V D)."""


def power_law(t, exponent: float, amplitude: float = 1.0) -> np.ndarray:
    """amplitude * t^exponent, for overlays (e.g. ``power_law(t, STICKY_RHO2_EXPONENT)``)."""
    return amplitude * np.asarray(t, dtype=np.float64) ** exponent


def rho2_delta_collapse(t, rho2, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """(t delta, delta^(2/3) <rho^2>): curves for different delta fall on one f(t delta)
    (the paper's eq. (sdeltas), from which t_1 ~ 1/delta)."""
    delta = validate.positive_number("delta", delta)
    return np.asarray(t) * delta, delta ** (2 / 3) * np.asarray(rho2)


def density_distribution_collapse(rho, p, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(rho / t^(2/3), t^(4/3) P): P(rho, t) = t^(-4/3) f1(rho / t^(2/3)), f1(z) ~ z^(-1/2)."""
    t = validate.positive_number("t", t)
    return np.asarray(rho) / t ** (2 / 3), t ** (4 / 3) * np.asarray(p)


def empty_interval_collapse(x, e, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(x / t^(2/3), t^(2/3) E): E(x, t) = t^(-2/3) f2(x / t^(2/3)), f2(0) finite."""
    t = validate.positive_number("t", t)
    return np.asarray(x) / t ** (2 / 3), t ** (2 / 3) * np.asarray(e)


def density_correlation_collapse(x, c, length: float) -> tuple[np.ndarray, np.ndarray]:
    """(x / L, C_rhorho): C_rhorho(x, t) = f3(x / L(t)), linear at small x / L (Porod)."""
    length = validate.positive_number("length", length)
    return np.asarray(x) / length, np.asarray(c)


def structure_factor_collapse(k, s, length: float) -> tuple[np.ndarray, np.ndarray]:
    """(k L, S / L): S_rhorho(k, t) = L g3(k L), g3(z) ~ z^(-2) for z >> 1 (Porod)."""
    length = validate.positive_number("length", length)
    return np.asarray(k) * length, np.asarray(s) / length


def velocity_correlation_collapse(x, c_vv, t: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """(x / L, t^2 C_vv): C_vv(x, t) = t^(-2) f4(x / L) (the paper's eq. (e0cvb_inset))."""
    t = validate.positive_number("t", t)
    length = validate.positive_number("length", length)
    return np.asarray(x) / length, t**2 * np.asarray(c_vv)


def granular_velocity_correlation(z) -> np.ndarray:
    """The paper's fit of the granular f4: 3.0 exp(-1.25 z), z = x / L."""
    return GRANULAR_CVV_AMPLITUDE * np.exp(-GRANULAR_CVV_DECAY * np.asarray(z, dtype=np.float64))


def laplace_transform(f, s, x=None) -> np.ndarray:
    """Discrete Laplace transform sum_x f(x) e^(-s x) of samples f at integer x
    (default x = 0, 1, ...); ``s`` scalar or 1D, result has the shape of ``s``."""
    f = validate.vector("f", f)
    x = np.arange(f.size, dtype=np.float64) if x is None else validate.vector("x", x)
    if x.shape != f.shape:
        raise InputError(f"f and x must have the same length; got {f.size} and {x.size}")
    s = np.asarray(s, dtype=np.float64)
    return np.exp(-np.multiply.outer(s, x)) @ f


def iia_correlation_laplace(s, occupied_runs, empty_runs) -> np.ndarray:
    """The IIA prediction of the Laplace transform C~(s) = sum_(x >= 0) C(x) e^(-s x) of
    C(x) = P(box x occupied | box 0 occupied), from run-length distributions O(l), E(l)
    given at l = 1, 2, ... boxes (normalized here to sum 1).

    Discrete form of the paper's eq. (iia11), exact for a lattice of independent
    alternating runs: with q = e^(-s),
    C~ = 1 / (1 - q) - q [1 - O~][1 - E~] / (<l>_o (1 - q)^2 [1 - O~ E~]),
    O~ = sum_l O(l) q^l, <l>_o = sum_l l O(l). For s -> 0 (1 - q ~ s, q ~ 1) it is
    the paper's continuous formula. The paper sets the density to 1: C here is the
    occupation correlation, compare it with ``measured_correlation_laplace(C_nn)``.

    Porod limit: for exponential O (mean a) the continuum formula is exactly
    C~ = a / (1 + a s - E~(s)); with a step E of width L, as s -> 0 at fixed z = s L,
    C~ / a -> 1 / (1 - E~(z)) = 1 + 1/z + 1/z^2 + O(z^-3): the cluster itself (1),
    the plateau (1/z) and the Porod term 1/z^2, i.e. C(x) ~ (a / L)(1 + x / L) for
    a << x << L. The paper's "C~ / L ~ 1 / (s L)^2" is this last term alone.
    """
    o = _distribution(occupied_runs, "occupied_runs")
    e = _distribution(empty_runs, "empty_runs")
    s = np.asarray(s, dtype=np.float64)
    if np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise InputError("s must be positive and finite")
    one_minus_q = -np.expm1(-s)
    one_minus_o = -np.expm1(-np.multiply.outer(s, np.arange(1, o.size + 1))) @ o
    one_minus_e = -np.expm1(-np.multiply.outer(s, np.arange(1, e.size + 1))) @ e
    mean_occupied = np.arange(1, o.size + 1) @ o
    one_minus_oe = one_minus_o + one_minus_e - one_minus_o * one_minus_e
    return 1 / one_minus_q - np.exp(-s) * one_minus_o * one_minus_e / (
        mean_occupied * one_minus_q**2 * one_minus_oe)


def measured_correlation_laplace(c_nn, s) -> np.ndarray:
    """Laplace transform of a measured occupation correlation ``C_nn`` (x = 0..M-1 boxes),
    normalized as the IIA's C: C(x) = C_nn(x) / C_nn(0) = P(occupied at x | occupied at 0).

    The ring is periodic, so the sum runs over the half ring x = 0..M//2 and the rest
    of the line is filled with the plateau C(M//2): + C(M//2) q^(M//2+1) / (1 - q).
    """
    c = validate.vector("c_nn", c_nn)
    if c[0] <= 0:
        raise InputError("c_nn(0) must be positive (some box occupied)")
    half = c[: c.size // 2 + 1] / c[0]
    s = np.asarray(s, dtype=np.float64)
    if np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise InputError("s must be positive and finite")
    tail = half[-1] * np.exp(-s * half.size) / -np.expm1(-s)
    return laplace_transform(half, s) + tail


JOIN_RISE = 0.02
"""How far the mean ratio must rise after a time for that time to be in the early dip
(t < t_c): a few times the statistical error of the ratio (0.5-1% at N = 20000 with 10
realizations)."""


class CrossoverTime(NamedTuple):
    """t_1 of an ensemble, from every realization (none is left out for not crossing).

    ``value`` is the downward crossing of the threshold by the ratio of the ensemble
    means <rho^2>_granular / <rho^2>_sticky and ``stderr`` its delete-one jackknife
    error over realizations (inf when a leave-one-out ensemble does not cross).
    ``value`` is NaN when the mean ratio has not fallen below the threshold by the
    last time (``lower_bound`` is then that time) or never rose to it (``lower_bound``
    NaN). ``per_realization`` holds each realization's own crossing (NaN: censored,
    not crossed by the last time), ``crossed`` counts them, and ``survival_median``
    is their median with the censored ones counted as later than the last time
    (the Kaplan-Meier median, the first time where at most half have not crossed,
    for one common censoring time; NaN when more than half are censored). ``joined``
    is the time after which crossings count."""

    value: float
    stderr: float
    crossed: int
    realizations: int
    survival_median: float
    lower_bound: float
    joined: float
    per_realization: np.ndarray


def crossover_time(t, rho2_granular, rho2_sticky, threshold: float = 0.9,
                   after: Optional[float] = None) -> CrossoverTime:
    """The time t_1 where the granular gas leaves the sticky gas, as a
    :class:`CrossoverTime`.

    Rows of the (R, T) arrays (or one (T,) curve) are realizations, granular and
    sticky started from the same initial state. The granular gas first falls behind
    the sticky one (t < t_c, before clusters form), joins it, and leaves it at t_1:
    crossings count after ``joined``, which is ``after`` if given, else the output
    time where the mean ratio is largest after that early dip (from the first time from
    which the mean ratio later rises by :data:`JOIN_RISE`; after the first time if it
    never does). A crossing is the first output time t_j
    after ``joined`` with ratio(t_j) < ``threshold`` following one at or above it,
    interpolated linearly in log t between t_(j-1) and t_j. A realization below the
    threshold at every time from ``joined`` on left before the join: its crossing is
    ``joined`` (an upper bound). Where the mean ratio never reaches the threshold
    from ``joined`` on, nothing crosses (every field NaN but the counts).
    """
    t = validate.vector("t", t)
    if t.size < 2 or np.any(t <= 0) or np.any(np.diff(t) <= 0):
        raise InputError("t must hold at least two positive, increasing times")
    granular = np.atleast_2d(np.asarray(rho2_granular, dtype=np.float64))
    sticky = np.atleast_2d(np.asarray(rho2_sticky, dtype=np.float64))
    if granular.shape != sticky.shape or granular.shape[1] != t.size or granular.ndim != 2:
        raise InputError(f"rho2 arrays must both have shape (R, {t.size}); got {granular.shape} and {sticky.shape}")
    if np.any(~(sticky > 0)):
        raise InputError("rho2_sticky must be positive")
    threshold = validate.positive_number("threshold", threshold)
    mean_ratio = granular.mean(axis=0) / sticky.mean(axis=0)
    if after is None:
        later_max = np.maximum.accumulate(mean_ratio[::-1])[::-1]
        rises = np.nonzero(later_max - mean_ratio >= JOIN_RISE)[0]
        dip = int(rises[0]) if rises.size else 0
        joined = float(t[dip + int(np.argmax(mean_ratio[dip:]))])
    else:
        joined = validate.positive_number("after", after)
    count = granular.shape[0]
    if not np.any(mean_ratio[t >= joined] >= threshold):
        return CrossoverTime(np.nan, np.nan, 0, count, np.nan, np.nan, joined, np.full(count, np.nan))
    per_realization = _first_crossing(t, granular / sticky, threshold, joined)
    value = float(_first_crossing(t, mean_ratio[None], threshold, joined)[0])
    stderr = np.nan
    if count > 1 and np.isfinite(value):
        totals_g, totals_s = granular.sum(axis=0), sticky.sum(axis=0)
        partial = _first_crossing(t, (totals_g - granular) / (totals_s - sticky), threshold, joined)
        stderr = float(jackknife_stderr(partial)) if np.all(np.isfinite(partial)) else np.inf
    lower_bound = float(t[-1]) if np.isnan(value) else np.nan
    ordered = np.sort(np.where(np.isnan(per_realization), np.inf, per_realization))
    median = float(ordered[(count + 1) // 2 - 1])
    return CrossoverTime(value, stderr, int(np.isfinite(per_realization).sum()), count,
                         median if np.isfinite(median) else np.nan, lower_bound, joined, per_realization)


def _first_crossing(t, ratio, threshold: float, joined: float) -> np.ndarray:
    """Per row of ``ratio`` (R, T): the first fall below ``threshold`` at t_j > ``joined``
    after a time at or above it (see :func:`crossover_time`); ``joined`` for a row below
    the threshold at every time from ``joined`` on; NaN where the row has not fallen
    below by the last time."""
    after = t >= joined
    above = np.cumsum((ratio >= threshold) & after, axis=1) > 0
    fallen = (ratio < threshold) & after & np.concatenate([np.zeros_like(above[:, :1]), above[:, :-1]], axis=1)
    j = np.argmax(fallen, axis=1)
    rows = np.arange(ratio.shape[0])
    r_before, r_after = ratio[rows, j - 1], ratio[rows, j]
    log_t = np.log(t)
    fraction = (r_before - threshold) / np.where(fallen.any(axis=1), r_before - r_after, 1.0)
    crossing = np.exp(log_t[j - 1] + fraction * (log_t[j] - log_t[j - 1]))
    left_before = ~above[:, -1] & np.any((ratio < threshold) & after, axis=1)
    return np.where(fallen.any(axis=1), crossing, np.where(left_before, joined, np.nan))


def collapse_quality(curves: Sequence[tuple], points: int = 64) -> float:
    """How well curves (x_i, y_i) collapse: the mean over pairs i < j and over
    ``points`` log-spaced x on the range common to all curves of (ln y_i - ln y_j)^2,
    with ln y interpolated linearly in ln x. 0 is a perfect collapse; for curves that
    differ by constant factors it is the mean squared log factor. Points with x <= 0 or
    y <= 0 are ignored."""
    if len(curves) < 2:
        raise InputError("collapse_quality needs at least two curves")
    prepared = []
    for x, y in curves:
        x, y = validate.vector("x", x), validate.vector("y", y)
        if x.shape != y.shape:
            raise InputError("each curve needs x and y of the same length")
        keep = (x > 0) & (y > 0)
        order = np.argsort(x[keep])
        prepared.append((np.log(x[keep][order]), np.log(y[keep][order])))
    if any(lx.size < 2 for lx, _ in prepared):
        raise InputError("each curve needs at least two points with x > 0 and y > 0")
    lo = max(lx[0] for lx, _ in prepared)
    hi = min(lx[-1] for lx, _ in prepared)
    if not lo < hi:
        raise InputError("the curves have no common x range")
    grid = np.linspace(lo, hi, points)
    logs = np.array([np.interp(grid, lx, ly) for lx, ly in prepared])
    i, j = np.triu_indices(len(logs), k=1)
    return float(np.mean((logs[i] - logs[j]) ** 2))


def _distribution(values, what: str) -> np.ndarray:
    values = validate.vector(what, values)
    if np.any(values < 0) or values.sum() <= 0:
        raise InputError(f"{what} must be non-negative with a positive sum")
    return values / values.sum()
