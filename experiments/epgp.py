"""E(x, t), the empty-interval distribution, of the sticky gas (0epgp) and the granular gas (epgp); collapse t^(2/3) E vs x / t^(2/3)."""

from __future__ import annotations

import math

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from granjax import plot, theory
from granjax.paper import analysis, study

NAME = "epgp"
ORDER = 6
TINY, QUICK, FULL = study.COMPARISON["tiny"], study.COMPARISON["quick"], study.COMPARISON["full"]
expected_cost = study.COMPARISON_COST
GAP_SCALES = dict(
    coarsening_length_empty="mean empty run length: empty boxes / empty runs",
    gap_weighted_length="mean empty run length weighted by length, sum l^2 E(l) / sum l E(l)",
    coarsening_length="M / occupied runs: the mean length of an empty run and the occupied run beside it",
)
"""Estimators of the gap scale, whose growth ~ t^a E(x, t) = t^(-2/3) f2(x / t^(2/3)) puts at
a = 2/3; the first is the standard one."""


def run(config: dict, output_dir) -> list:
    written = []
    raws = [raw for raw, _ in study.comparison_runs(config, output_dir)]
    for (mean, _), raw in zip(study.comparison_ensembles(config, output_dir), raws):
        dataset = mean[["E", "E_stderr", "E_runs", "coarsening_length_empty"]].assign(
            gap_scale_per_realization=gap_scales_per_realization(raw))
        written += analyse(dataset, config, output_dir)
    return written


def gap_scales_per_realization(raw) -> xr.DataArray:
    """Each :data:`GAP_SCALES` estimator of each realization at each output time."""
    run_length = raw["run_length"].values.astype(float)
    weighted = np.apply_along_axis(analysis.gap_weighted_length, -1,
                                   raw["E"].transpose("realization", "time", "run_length").values, run_length)
    values = dict(gap_weighted_length=weighted)
    for name in ("coarsening_length_empty", "coarsening_length"):
        values[name] = raw[name].transpose("realization", "time").values
    scale = xr.Variable("gap_scale", list(GAP_SCALES), dict(long_name="estimator of the gap scale"))
    return xr.DataArray(np.stack([values[name] for name in GAP_SCALES]), dims=("gap_scale", "realization", "time"),
                        coords=dict(gap_scale=scale, realization=raw["realization"], time=raw["time"]),
                        attrs=dict(long_name="gap scale of each realization; definitions in the attribute "
                                             "gap_scale_definitions", units="box"))


def growth_exponent(samples, times, pick: str = "widest"):
    """(FlatFit, jackknife error) of the gap scale ~ t^a on the flat range (``pick``,
    :func:`granjax.paper.analysis.flat_fit`) of its local slope over the output times;
    ``samples`` (realization, time). The jackknife refits on that range."""
    found = analysis.flat_fit(times, samples.mean(axis=0), times[0], times[-1], pick=pick)
    if not np.isfinite(found.exponent):
        return found, math.nan
    _, error = analysis.jackknife(lambda lengths: analysis.fit_power_law(times, lengths, found.lo, found.hi)[0],
                                  samples)
    return found, error


def analyse(dataset, config: dict, output_dir) -> list:
    """The growth exponent of every gap scale (:data:`GAP_SCALES`) on the flat range of its
    local slope in t, with jackknife errors; the standard one (mean empty run length, widest
    flat range) with the spread over the estimators, the other flat ranges and the two
    halves of the output times as its systematic error; from a run of :func:`run` (or its
    published dataset). Writes epgp_<gas>.nc and its figures."""
    gas = "sticky" if dataset.attrs["model"] == "sticky" else "granular"
    gas_config = {**config[gas], "mode": config["mode"]}
    scales = dataset["gap_scale_per_realization"].transpose("gap_scale", "realization", "time")
    times = scales["time"].values
    fits = {name: growth_exponent(scales.sel(gap_scale=name).values, times) for name in GAP_SCALES}
    means = {name: scales.sel(gap_scale=name).mean("realization").values for name in GAP_SCALES}
    half = times.size // 2 + 1  # the earlier and the later half share the middle time (two for an even count)
    halves = [analysis.fit_power_law(times[part], means[name][part], 0.0, np.inf)[0]
              for name in GAP_SCALES for part in (slice(None, half), slice(-half, None))]
    ranges = [analysis.flat_fit(times, means[name], times[0], times[-1], pick=pick).exponent
              for name in GAP_SCALES for pick in analysis.FLAT_PICKS]
    systematic = analysis.half_spread(ranges + halves)
    (standard, error) = fits["coarsening_length_empty"]
    result = dataset.assign(
        gap_scale_exponent=("gap_scale", np.array([fits[n][0].exponent for n in GAP_SCALES]),
                            dict(long_name="gap scale ~ t^a on the flat range of its local slope", units="1")),
        gap_scale_exponent_stderr=("gap_scale", np.array([fits[n][1] for n in GAP_SCALES]),
                                   dict(long_name="delete-one jackknife error over realizations", units="1")),
        gap_scale_window_lo=("gap_scale", np.array([fits[n][0].lo for n in GAP_SCALES]),
                             dict(long_name="first output time of the fit", units="t0")),
        gap_scale_window_hi=("gap_scale", np.array([fits[n][0].hi for n in GAP_SCALES]),
                             dict(long_name="last output time of the fit", units="t0")),
    )
    written = [study.write(result, output_dir, f"epgp_{gas}.nc", empty_length_exponent=standard.exponent,
                           empty_length_exponent_stderr=standard.stderr,
                           empty_length_exponent_jackknife_stderr=error,
                           empty_length_exponent_systematic=systematic, expected_exponent=2 / 3,
                           gap_scale_definitions="; ".join(f"{n}: {d}" for n, d in GAP_SCALES.items()),
                           fit_window=f"the flat range of the local slope d log l / d log t over the output times "
                                      f"(within {analysis.FLAT_TOLERANCE:g} of their median, >= "
                                      f"{analysis.FLAT_MINIMUM_POINTS} times spanning a factor "
                                      f"{analysis.FLAT_MINIMUM_SPAN:g}); systematic: half the spread over the "
                                      f"gap scales, the widest, lowest and highest flat ranges and the earlier and "
                                      f"the later half of the output times")]
    label = "0epgp" if gas == "sticky" else "epgp"
    summary = (f"mean empty length ~ t^{analysis.format_fit(standard.exponent, error)} ± {systematic:.2f} (sys) "
               "(jackknife; expected 2/3)")
    curves, collapsed = study.time_curves(dataset, "E", "run_length", lambda x, e, t, _: theory.empty_interval_collapse(
        x, e, t), log_binned=True)
    figure = plot.scaling_figure(
        curves, collapsed, xlabel="x (boxes)", ylabel=r"$E(x,t)$", inset_xlabel=r"$x/t^{2/3}$",
        inset_ylabel=r"$t^{2/3}E(x,t)$", inset_position="lower left",
        title=f"epgp ({label}): {study.describe_gas(gas_config)}\n{summary}",
        note=study.run_note(gas_config, "L = 20000" + (", delta = 0.001, t = 200-1600" if gas == "granular" else "")),
    )
    written.append(plot.save(figure, output_dir / f"epgp_{gas}.png"))
    written.append(plot.save(slopes_figure(fits, gas_config, label), output_dir / f"epgp_{gas}_slopes.png"))
    return written


def slopes_figure(fits, gas_config, label):
    """Local growth exponents d log l / d log t of each gap scale, the fitted range thick."""
    figure = Figure(figsize=(6.4, 4.6), layout="constrained")
    axes = figure.add_subplot()
    for index, (name, (found, error)) in enumerate(fits.items()):
        plot.draw_local_slopes(axes, found, f"C{index}", f"{name}: {analysis.format_fit(found.exponent, error)}")
    axes.axhline(2 / 3, color="gray", linestyle="--", linewidth=0.8)
    axes.set(xscale="log", xlabel="t", ylabel="local growth exponent of the gap scale", ylim=(0, 1.5),
             title=f"epgp ({label}) local slopes: {study.describe_gas(gas_config)}\nthick: the fitted flat range; "
                   "dashed line: 2/3")
    axes.legend(fontsize=7, frameon=False)
    plot.add_note(figure, study.run_note(gas_config))
    return figure


ANALYSES = {"epgp_sticky.nc": analyse, "epgp_granular.nc": analyse}
