"""Late times t >> t_1 (Shinde, Das & Rajesh, PRL 2007): O and E become power laws (exponent ~2.2) and the Porod law fails (theta ~ 0.8)."""

from __future__ import annotations

import math

import numpy as np

from matplotlib.figure import Figure

from granjax import ensemble, plot, theory
from granjax.paper import analysis, study

NAME = "latetime"
ORDER = 12

# The paper's late-time example (Fig. xt (C)): sigma inf, delta 0.004, t ~ 8000 = 32 / delta, t_1 ~ 1500,
# t_2 ~ delta^-3 ~ 1.6e7. ``large``: a 5x longer ring, where more clusters are left at late times;
# ``long``: a 10x longer ring to t delta = 2048, output times a factor sqrt(2) apart.
TINY = dict(length=200, realizations=3, times=(80.0, 160.0), delta=0.2, r0=0.5, sigma=math.inf, seed=3,
            large=None, long=None)
QUICK = dict(length=8000, realizations=4, times=(2000.0, 4000.0, 8000.0), delta=0.004, r0=0.5, sigma=math.inf,
             seed=3, large=None, long=None)
FULL = dict(length=study.PAPER_LENGTH, realizations=20, times=(2000.0, 4000.0, 8000.0, 16000.0, 32000.0),
            delta=0.004, r0=0.5, sigma=math.inf, seed=3,
            large=dict(length=100_000, realizations=4, times=(8000.0, 16000.0, 32000.0), seed=4),
            long=dict(length=200_000, realizations=10, times=tuple(np.geomspace(2000.0, 512000.0, 17)), seed=5))

expected_cost = (
    "sigma inf, delta 0.004: N = 20000 to t = 32000, ~3.3e8 collisions per realization (1.66e8 to t = 8000, "
    "counted with a sequential C heap code; ~t^0.5 after), 20 realizations ~6.6e9; N = 1e5, 4 realizations "
    "~6.6e9: 355 s for both with the ghost engine (auto; 2 cores, 2026-12-18); N = 2e5, 10 realizations to "
    "t = 5.1e5: about an hour of both cores with the ghost engine (one realization of N = 20000 took 8.6 s to "
    "t = 2000 and ~44 s to 1.3e5 on one core)"
)
INTERVAL_FIT_FROM = 2.0  # boxes: the smallest run length in the E and O fits
CORRELATION_WINDOW = (1.0, 0.5)  # x from 1 box to 0.5 of the clusters' width
SHORTEST_WAVELENGTH = 4.0  # boxes: structure-factor tails are fitted at k <= 2 pi / 4
LATE = 2.0  # t delta from which a time counts as t >> t_1 (t_1 delta ~ 1.2 at sigma = inf)
CLUSTER_LENGTHS = dict(
    gap_weighted_length=("E", analysis.gap_weighted_length,
                         "mean empty run length weighted by length, sum l^2 E(l) / sum l E(l)"),
    C_nn_half_length=("C_nn", analysis.half_decay_length,
                      "first x where (C_nn - phi^2) / (phi - phi^2) falls to 1/2, phi = C_nn(0)"),
    C_rhorho_zero_length=("C_rhorho", analysis.first_zero_length, "first zero of C_rhorho - rho_mean^2"),
)
"""Candidate lengths of the clusters (variable, estimator of the ensemble mean, definition);
with coarsening_length (M / occupied runs), which at t >> t_1 decreases while the clusters grow."""
BOUNDS = dict(E="gap_weighted_length", O="C_rhorho_zero_length", theta="gap_weighted_length",
              cusp="C_rhorho_zero_length")
"""The length that bounds each window: the largest gaps for E and for the structure-factor
tails (k l >> 1, wavelengths shorter than the gaps between clusters), the clusters' width
for the occupied runs and the small-x form of C_nn."""


def run(config: dict, output_dir) -> list:
    written = []
    for label, run_config in runs(config):
        model = study.granular_gas(config["r0"], config["delta"], config["sigma"])
        raw = study.ensemble(model, run_config, run_config["times"], output_dir=output_dir)
        written += measure(raw, label, config, run_config, output_dir)
    return written


def runs(config: dict) -> list:
    """("latetime", the main run), and ("latetime_large", ...) and ("latetime_long", ...)
    where ``large`` and ``long`` are given."""
    main = {key: config[key] for key in ("length", "realizations", "times", "seed", "mode")}
    found = [("latetime", main)]
    for extra in ("large", "long"):
        if config.get(extra):
            found.append((f"latetime_{extra}", {**config[extra], "mode": config["mode"]}))
    return found


def measure(raw, label: str, config: dict, run_config: dict, output_dir) -> list:
    """At every output time: the clusters' lengths, the exponents of E and O and theta
    (six estimators), each fitted on the flat range of its local slope inside a window
    bounded by the length that follows the clusters (:data:`BOUNDS`), with a jackknife
    error over realizations and the spread over other windows and estimators as the
    systematic error; the convergence of each with t; the figures."""
    mean = ensemble.ensemble_mean(raw)
    times = mean["time"].values
    boxes = raw.sizes["x"]
    k = 2 * np.pi * np.arange(boxes // 2 + 1) / boxes
    x = np.arange(boxes, dtype=float)
    run_length = raw["run_length"].values.astype(float)
    lengths, results, slopes = {}, {}, []
    for index in range(times.size):
        samples = {name: raw[name].isel(time=index).values for name in ("E", "O", "C_nn", "C_rhorho", "C_vv")}
        for name, (variable, estimate, _) in CLUSTER_LENGTHS.items():
            value, error = analysis.jackknife(
                (lambda d: estimate(d, run_length)) if variable == "E" else estimate, samples[variable])
            lengths.setdefault(name, []).append((value, error))
        bound = {what: lengths[BOUNDS[what]][-1][0] for what in BOUNDS}
        found = {}
        for name, estimator in ESTIMATORS.items():
            value, error, systematic, window, local = estimator.measure(samples, bound, k, x, run_length)
            for suffix, number in (("", value), ("_stderr", error), ("_systematic", systematic),
                                   ("_window_lo", window[0]), ("_window_hi", window[1])):
                results.setdefault(name + suffix, []).append(number)
            found[name] = local
        slopes.append(found)
    mean = mean.assign({name: ("time", np.array([v for v, _ in values]),
                               dict(long_name=CLUSTER_LENGTHS[name][2], units="box"))
                        for name, values in lengths.items()})
    mean = mean.assign({f"{name}_stderr": ("time", np.array([e for _, e in values]),
                                           dict(long_name=f"jackknife error of {name}", units="box"))
                        for name, values in lengths.items()})
    attrs = {f"{name}_per_time": np.asarray(values, float) for name, values in results.items()}
    late = times * config["delta"] >= LATE
    convergence = {name: converge(times[late], attrs[f"{name}_per_time"][late],
                                  np.hypot(attrs[f"{name}_stderr_per_time"][late],
                                           attrs[f"{name}_systematic_per_time"][late]))
                   for name in ESTIMATORS}
    summary = {}
    for name, (verdict, value, error) in convergence.items():
        summary.update({f"{name}_convergence": verdict, f"{name}_limit": value, f"{name}_limit_error": error,
                        f"{name}_window": ESTIMATORS[name].window,
                        f"{name}_late_mean": analysis.mean_and_spread(attrs[f"{name}_per_time"][late])[0]})
    figures = [plot.save(intervals_figure(mean, attrs, config, run_config), output_dir / f"{label}.png"),
               plot.save(theta_figure(mean, attrs, config, run_config, k), output_dir / f"{label}_theta.png"),
               plot.save(lengths_figure(mean, config, run_config), output_dir / f"{label}_lengths.png"),
               plot.save(slopes_figure(mean, {**attrs, **summary}, slopes, config, run_config), output_dir / f"{label}_slopes.png")]
    occupation = mean.assign(g=mean["C_nn"] / mean["C_nn"].sel(x=0))
    correlations, _ = study.time_curves(occupation, "g", "x", maximum=3 * mean["C_rhorho_zero_length"].values,
                                        log_binned=True)
    cusp = np.array([analysis.cusp_exponent(curve.x, curve.y, 1.0, CORRELATION_WINDOW[1] * length)
                     for curve, length in zip(correlations, mean["C_rhorho_zero_length"].values)])
    cusp_mean, cusp_spread = analysis.mean_and_spread(cusp)
    data = study.write(
        mean, output_dir, f"{label}.nc", **attrs, **summary, expected_interval_exponent=-2.2, expected_theta=0.8,
        late_from_t_delta=LATE,
        E_exponent=attrs["E_exponent_per_time"][-1], E_exponent_stderr=attrs["E_exponent_stderr_per_time"][-1],
        O_exponent=attrs["O_exponent_per_time"][-1], O_exponent_stderr=attrs["O_exponent_stderr_per_time"][-1],
        cusp_theta=cusp, cusp_theta_mean=cusp_mean, cusp_theta_spread=cusp_spread, cusp_theta_as_theta=cusp + 1,
        fit_windows="; ".join(f"{name}: {estimator.window}" for name, estimator in ESTIMATORS.items())
                    + f"; cusp_theta: C_nn/C_nn(0) = a + b x^theta' on {CORRELATION_WINDOW[0]:g} <= x <= "
                      f"{CORRELATION_WINDOW[1]:g} C_rhorho_zero_length (grid 0.2..2, NaN at its ends); "
                      f"each fit on the widest range of its window where the local slope stays within "
                      f"{analysis.FLAT_TOLERANCE:g} of its median (>= {analysis.FLAT_MINIMUM_POINTS} points over a "
                      f"factor >= {analysis.FLAT_MINIMUM_SPAN:g}; NaN if none); errors: delete-one jackknife over "
                      "realizations on that range; _systematic: half the spread over the other windows and "
                      "estimators (listed per estimator)",
        systematic_variants="; ".join(f"{name}: {estimator.describe_variants()}"
                                      for name, estimator in ESTIMATORS.items()),
        convergence_rule=CONVERGENCE_RULE,
        theta_definitions="; ".join(f"{name}: {estimator.definition}" for name, estimator in ESTIMATORS.items()
                                    if name.startswith("theta")),
    )
    return [data, *figures]


class Estimator:
    """One exponent measured at one output time: ``estimate(means, ..., **variant) ->
    FlatFit`` on the ensemble means of the samples it reads, at its standard window and
    at the ``variants`` whose spread is the systematic error."""

    def __init__(self, reads: str, estimate, variants: list, window: str, definition: str = ""):
        self.reads, self.estimate, self.variants = reads, estimate, variants
        self.window, self.definition = window, definition

    def describe_variants(self) -> str:
        return ", ".join(", ".join(f"{key} {value}" for key, value in variant.items()) for variant in self.variants)

    def measure(self, samples, bound, k, x, run_length):
        """(value, jackknife error, systematic, (lo, hi), FlatFit of the standard choice);
        the jackknife refits on the standard choice's range."""
        data = samples[self.reads]
        context = dict(bound=bound, k=k, x=x, run_length=run_length)
        standard = self.estimate(data.mean(axis=0), **context)
        if not np.isfinite(standard.exponent):
            return math.nan, math.nan, math.nan, (math.nan, math.nan), standard
        window = (standard.lo, standard.hi)
        _, error = analysis.jackknife(lambda d: self.estimate(d, **context, window=window).exponent, data)
        others = [self.estimate(data.mean(axis=0), **context, **variant).exponent for variant in self.variants]
        return standard.exponent, error, analysis.half_spread([standard.exponent, *others]), window, standard


def interval_exponent(distribution, bound, run_length, k, x, what, scale=1.0, lo=INTERVAL_FIT_FROM,
                      cumulative=True, pick="widest", window=None):
    """Exponent of E or O ~ x^a: from the cumulative tail (or the log-binned distribution) on
    the flat range of lo <= x <= scale * bound[what] (``pick`` of
    :func:`granjax.paper.analysis.flat_fit`), or exactly on ``window``."""
    if cumulative:
        points, shift = analysis.cumulative_tail(distribution), 1.0
    else:
        occupied = distribution > 0
        binned = ensemble.log_bin(run_length[occupied], distribution[occupied], 5) if occupied.any() else None
        points, shift = ((binned.x, binned.y) if binned else (np.empty(0), np.empty(0))), 0.0
    if window is None:
        found = analysis.flat_fit(*points, lo, scale * bound[what], pick=pick)
    else:
        exponent, error, _ = analysis.fit_power_law(*points, *window)
        found = analysis.FlatFit(exponent, error, *window, np.empty(0), np.empty(0))
    return found._replace(exponent=found.exponent - shift, slope=found.slope - shift)


def tail_theta(structure_factor, bound, k, x, scale=1.0, shortest=SHORTEST_WAVELENGTH, bins=5, pick="highest",
               window=None):
    """theta of S(k) ~ k^-theta on the flat range (by default the one that reaches the
    largest k) of the tail of the log-binned positive S: k >= 2 pi / (scale * bound) and
    beyond the first fall of S below half its maximum (the plateau of the clusters is not
    a tail), k <= 2 pi / shortest, and S above the noise floor (twice the mean |S| over
    k >= 2 pi / shortest, the level where S stops falling); or on ``window``."""
    s = np.asarray(structure_factor, float)[1:]
    kk = np.asarray(k, float)[1:]
    top = kk >= 2 * np.pi / shortest
    floor = 2 * float(np.mean(np.abs(s[top]))) if top.any() else 0.0
    positive = s > 0
    if positive.sum() < 2:
        return analysis.flat_fit([], [], 0, 0)
    binned = ensemble.log_bin(kk[positive], s[positive], bins)
    if window is not None:
        exponent, error, _ = analysis.fit_power_law(binned.x, binned.y, *window)
        return analysis.FlatFit(-exponent, error, *window, np.empty(0), np.empty(0))
    peak = int(np.argmax(binned.y))
    fallen = np.nonzero((binned.y < binned.y[peak] / 2) & (np.arange(binned.y.size) > peak))[0]
    lo = max(2 * np.pi / (scale * bound), float(binned.x[fallen[0]]) if fallen.size else np.inf)
    above = binned.y > floor
    hi = 2 * np.pi / shortest
    if not above.all():
        first_below = binned.x[~above & (binned.x > lo)]
        hi = min(hi, float(first_below[0])) if first_below.size else hi
    found = analysis.flat_fit(binned.x, binned.y, lo, hi, pick=pick)
    return found._replace(exponent=-found.exponent, slope=-found.slope)


def _theta_estimator(reads: str, structure, definition: str) -> Estimator:
    def estimate(correlation, bound, k, x, run_length, **options):
        return tail_theta(structure(correlation), bound["theta"], k, x, **options)

    return Estimator(reads, estimate, [dict(scale=0.5), dict(scale=2.0), dict(shortest=8.0), dict(bins=10),
                                       dict(pick="widest")],
                     f"S ~ k^-theta, 2 pi / {BOUNDS['theta']} <= k <= 2 pi / {SHORTEST_WAVELENGTH:g}, beyond S's "
                     "half maximum and above the noise floor", definition)


def _interval_estimator(what: str) -> Estimator:
    def estimate(distribution, bound, k, x, run_length, **options):
        return interval_exponent(distribution, bound, run_length, k, x, what, **options)

    return Estimator(what, estimate, [dict(scale=0.5), dict(scale=2.0), dict(lo=4.0), dict(cumulative=False),
                                      dict(pick="lowest")],
                     f"{INTERVAL_FIT_FROM:g} <= x <= {BOUNDS[what]}, cumulative tail")


def _occupation_correlation(correlation, bound, k, x, run_length, scale=1.0, window=None):
    theta = occupation_correlation_theta(correlation, scale * bound["cusp"], x)
    return analysis.FlatFit(theta, math.nan, CORRELATION_WINDOW[0], CORRELATION_WINDOW[1] * scale * bound["cusp"],
                            np.empty(0), np.empty(0))


ESTIMATORS = dict(
    E_exponent=_interval_estimator("E"),
    O_exponent=_interval_estimator("O"),
    theta_density=_theta_estimator(
        "C_rhorho", lambda c: analysis.structure_factor(c, background=1.0),
        "connected density structure factor (transform of C_rhorho - rho_mean^2, C(0) replaced by 2 C(1) - C(2))"),
    theta_density_raw=_theta_estimator(
        "C_rhorho", lambda c: analysis.structure_factor(c, background=1.0, replace_origin=False),
        "the same without the x = 0 replacement"),
    theta_velocity=_theta_estimator("C_vv", analysis.structure_factor,
                                    "transform of C_vv, C(0) replaced by 2 C(1) - C(2)"),
    theta_velocity_raw=_theta_estimator("C_vv", lambda c: analysis.structure_factor(c, replace_origin=False),
                                        "the same without the x = 0 replacement"),
    theta_occupation=_theta_estimator(
        "C_nn", lambda c: analysis.structure_factor(c, background=c[0] ** 2, replace_origin=False),
        "transform of C_nn - C_nn(0)^2 (n_i = box i occupied)"),
    theta_occupation_correlation=Estimator(
        "C_nn", _occupation_correlation, [dict(scale=0.5), dict(scale=2.0)],
        f"C_nn/C_nn(0) = a + b x^(theta-1) on {CORRELATION_WINDOW[0]:g} <= x <= {CORRELATION_WINDOW[1]:g} "
        f"{BOUNDS['cusp']}", "the small-x power form of C_nn"),
)
"""Every late-time exponent, its standard window and the variants of its systematic error."""

CONVERGENCE_RULE = (
    "over the times with t delta >= 2: converged if the value at the last time and at a quarter of it differ by at "
    "most 2 total errors (statistical and systematic in quadrature); converging if the change over the last "
    "factor of 2 is smaller than over the factor of 2 before, extrapolated by Aitken's delta^2 "
    "(limit = last + d1 q / (1 - q), q = d1 / d2, error: the total error of the last value plus |d1 q / (1 - q)|); "
    "else not converged")


def converge(times, values, errors) -> tuple[str, float, float]:
    """(verdict, limit, its error) of a sequence of exponents against t (:data:`CONVERGENCE_RULE`)."""
    times, values, errors = (np.asarray(a, float) for a in (times, values, errors))
    keep = np.isfinite(values) & np.isfinite(errors)
    times, values, errors = times[keep], values[keep], errors[keep]
    if times.size < 3:
        return "too few times", math.nan, math.nan

    def at(factor):
        j = int(np.argmin(np.abs(np.log(times / (times[-1] / factor)))))
        return values[j], errors[j], abs(math.log(times[j] / (times[-1] / factor))) < 0.2

    last, last_error = values[-1], errors[-1]
    quarter, quarter_error, found = at(4.0)
    if found and abs(last - quarter) <= 2 * math.hypot(last_error, quarter_error):
        return "converged", float(last), float(last_error)
    half, _, has_half = at(2.0)
    if not (found and has_half):
        return "too short a run", math.nan, math.nan
    d1, d2 = last - half, half - quarter
    if d2 != 0 and abs(d1) < abs(d2):
        q = d1 / d2
        step = d1 * q / (1 - q)
        return "converging", float(last + step), float(last_error + abs(step))
    return "not converged", math.nan, math.nan


def occupation_correlation_theta(correlation, length, x):
    if not correlation[0] > 0 or not np.isfinite(length):
        return math.nan
    return analysis.correlation_theta(x, correlation / correlation[0], CORRELATION_WINDOW[0],
                                      CORRELATION_WINDOW[1] * length)


SHOWN_TIMES = 6
"""Figures show at most this many output times (evenly spread in log t)."""


def shown(times) -> np.ndarray:
    return np.unique(np.round(np.linspace(0, len(times) - 1, min(SHOWN_TIMES, len(times)))).astype(int))


def _fitted(attrs, name, index) -> str:
    value, error, systematic = (attrs[f"{name}{suffix}_per_time"][index] for suffix in ("", "_stderr", "_systematic"))
    return "n/a" if not np.isfinite(value) else f"{analysis.format_fit(value, error)} ± {systematic:.2f} (sys)"


def intervals_figure(mean, attrs, config, run_config):
    """E and O at the shown times with their fitted exponents; inset: C_nn against x / width."""
    times = mean["time"].values
    widths = mean["C_rhorho_zero_length"].values
    curves = []
    for variable, dash in (("E", "-"), ("O", "--")):
        binned, _ = study.time_curves(mean, variable, "run_length", log_binned=True)
        for color, index in enumerate(shown(times)):
            curve = binned[index]
            curves.append(plot.Curve(curve.x, curve.y, f"{variable}, {curve.label}: {_fitted(attrs, variable + '_exponent', index)}",
                                     style=dict(color=f"C{color}", linestyle=dash)))
    window = (INTERVAL_FIT_FROM, float(mean["gap_weighted_length"].values[-1]))
    amplitude = float(mean["E"].isel(time=-1).sel(run_length=2))
    curves.append(plot.power_law_guide(window, -2.2, (window[0], 2 * amplitude), "slope -2.2 (PRL 2007)"))
    occupation = mean.assign(g=mean["C_nn"] / mean["C_nn"].sel(x=0), coarsening_length=mean["C_rhorho_zero_length"])
    _, collapsed = study.time_curves(occupation.isel(time=shown(times)), "g", "x", collapse,
                                     maximum=30 * widths[shown(times)], log_binned=True)
    return plot.scaling_figure(
        curves, collapsed, xlabel="x (boxes)", ylabel="E(x,t) (solid), O(x,t) (dashed)",
        inset_xlabel=r"$x/\ell_0$ (first zero of $C_{\rho\rho}-1$)", inset_ylabel=r"$C_{nn}(x)/C_{nn}(0)$",
        inset_scale=("log", "log"), inset_position="upper right", legend_position="lower left",
        title=f"latetime: {study.describe_gas(config)}, t delta = {times_delta(times[shown(times)], config)}\n"
              f"exponents on the flat range of the local slope (E: x <= {BOUNDS['E']}, O: x <= {BOUNDS['O']})",
        note=study.run_note(run_config, "L = 20000, delta = 0.004, t up to 8000"),
    )


def theta_figure(mean, attrs, config, run_config, k):
    """Connected density structure factors S/l against k l, l the clusters' width, with
    (solid) and without (dashed) the x = 0 replacement."""
    times = mean["time"].values
    widths = mean[BOUNDS["theta"]].values
    collapsed = []
    for color, index in enumerate(shown(times)):
        correlation = mean["C_rhorho"].isel(time=index).values
        for replace, dash in ((True, "-"), (False, "--")):
            values = analysis.structure_factor(correlation, background=1.0, replace_origin=replace)[1:]
            keep = values > 0
            binned = ensemble.log_bin(k[1:][keep] * widths[index], values[keep] / widths[index])
            name = "theta_density" if replace else "theta_density_raw"
            label = f"t = {times[index]:g}{'' if replace else ' raw'}: {_fitted(attrs, name, index)}"
            collapsed.append(plot.Curve(binned.x, binned.y, label, style=dict(color=f"C{color}", linestyle=dash)))
    z = np.array([2 * np.pi, 2 * np.pi * float(np.nanmin(widths)) / SHORTEST_WAVELENGTH])
    top = max(float(np.nanmax(c.y)) for c in collapsed if c.y.size)
    collapsed.append(plot.power_law_guide(z, -0.8, (z[0], top / 4), "slope -0.8 (PRL)"))
    collapsed.append(plot.power_law_guide(z, -2.0, (z[0], top / 4), "slope -2 (Porod)",
                                          style=dict(plot.GUIDE_STYLE, linestyle=":")))
    return plot.scaling_figure(
        collapsed, xlabel=r"$k\ell_0$", ylabel=r"$S/\ell_0$ (connected density; dashed: C(0) not replaced)",
        legend_position="lower left",
        title=f"latetime theta: {study.describe_gas(config)}; l_0 = first zero of C_rhorho - 1\n"
              f"tails: beyond S's half maximum, k <= 2 pi / {SHORTEST_WAVELENGTH:g}, above the noise floor",
        note=study.run_note(run_config, "L = 20000, delta = 0.004, t up to 8000"),
    )


def lengths_figure(mean, config, run_config):
    """The candidate lengths of the clusters against t."""
    times = mean["time"].values
    curves = [plot.Curve(times, mean["coarsening_length"].values, "coarsening_length (M / occupied runs)",
                         style=dict(color="black", linestyle=":"))]
    for index, (name, (_, _, definition)) in enumerate(CLUSTER_LENGTHS.items()):
        curves.append(plot.Curve(times, mean[name].values, f"{name}: {definition}", style=dict(color=f"C{index}")))
    curves.append(plot.power_law_guide(times, 2 / 3, (times[0], float(mean["gap_weighted_length"].values[0]) / 2),
                                       "t^(2/3)"))
    return plot.scaling_figure(
        curves, xlabel="t", ylabel="length (boxes)", legend_position="upper left",
        title=f"latetime lengths: {study.describe_gas(config)}\nwindows: E and theta up to {BOUNDS['E']}, "
              f"O and the C_nn cusp up to {BOUNDS['O']}", note=study.run_note(run_config))


def slopes_figure(mean, attrs, slopes, config, run_config):
    """Local slopes beside each fit: E and O (local exponents from the cumulative tails)
    against x, and theta (minus the local slope of the connected density S) against k;
    the fitted range of each time drawn thick."""
    times = mean["time"].values
    figure = Figure(figsize=(13.5, 4.6), layout="constrained")
    panels = figure.subplots(1, 3)
    for axes, name, reference, xlabel in zip(panels, ("E_exponent", "O_exponent", "theta_density"),
                                             (-2.2, -2.2, 0.8), ("x (boxes)", "x (boxes)", "k (rad / box)")):
        for color, index in enumerate(shown(times)):
            plot.draw_local_slopes(axes, slopes[index][name], f"C{color}",
                                   f"t = {times[index]:g}: {_fitted(attrs, name, index)}")
        axes.axhline(reference, color="gray", linestyle="--", linewidth=0.8)
        if name == "theta_density":
            axes.axhline(2.0, color="gray", linestyle=":", linewidth=0.8)
        axes.set(xscale="log", xlabel=xlabel, ylabel=f"local {name.replace('_exponent', ' exponent')}",
                 title=f"{name}: {attrs.get(name + '_convergence', '')}")
        axes.set_ylim(-5, 3) if name != "theta_density" else axes.set_ylim(-1, 5)
        axes.legend(fontsize=6, frameon=False)
    figure.suptitle(f"latetime local slopes: {study.describe_gas(config)}; thick: the fitted flat range", fontsize=10)
    plot.add_note(figure, study.run_note(run_config))
    return figure


def collapse(x, g, t, length):
    return theory.density_correlation_collapse(x, g, length)


def times_delta(times, config: dict) -> str:
    return ", ".join(f"{t * config['delta']:g}" for t in times)
