"""P(rho, t) of the sticky gas (0pmass2) and the granular gas at intermediate times (pd): slope -1/2; collapse t^(4/3) P vs rho / t^(2/3)."""

from __future__ import annotations

import math

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from granjax import plot
from granjax.ensemble import jackknife_stderr, local_slope
from granjax.paper import analysis, study
from granjax.theory import density_distribution_collapse as scaled

NAME = "pmass"
ORDER = 5
TINY, QUICK, FULL = study.COMPARISON["tiny"], study.COMPARISON["quick"], study.COMPARISON["full"]
expected_cost = study.COMPARISON_COST
FIT_Z_MAX = 1.0
"""f1(z) ~ z^(-1/2) holds below the cutoff of f1 at z = rho / t^(2/3) ~ 1; the fit is the
flat range of the local slope below it, which leaves out the bend into the cutoff and the
structure of boxes with a few particles (cluster edges) at small rho."""
BINS_PER_DECADE = 5
"""Logarithmic bins of rho: at 5 per decade a local slope between neighbouring bins has a
statistical error of ~0.1 at the paper's size (at 10, ~0.3: no range is flat)."""
VARIANTS = (dict(pick="lowest"), dict(pick="highest"), dict(z_max=0.5), dict(z_max=2.0))
"""The other windows whose spread, with that of the pooled times' own exponents, is the
systematic error: the flat range that starts lowest or ends highest, and other ends of
the small-z range."""


def run(config: dict, output_dir) -> list:
    written = []
    raws = [raw for raw, _ in study.comparison_runs(config, output_dir)]
    for (mean, _), raw in zip(study.comparison_ensembles(config, output_dir), raws):
        dataset = mean[["P_rho", "P_rho_stderr", "P_rho_overflow"]].assign(
            P_rho_binned_per_realization=binned_per_realization(raw["P_rho"]))
        written += analyse(dataset, config, output_dir)
    return written


def binned_per_realization(p_rho) -> xr.DataArray:
    """P(rho, t) of each realization averaged over logarithmic bins of rho >= 1
    (:data:`BINS_PER_DECADE`, :func:`granjax.paper.analysis.log_binned_rows`); coordinate
    rho_bin, the bins' geometric-mean rho."""
    rho = p_rho["rho"].values.astype(float)
    centres, binned = analysis.log_binned_rows(rho, p_rho.transpose("realization", "time", "rho").values,
                                               BINS_PER_DECADE)
    return xr.DataArray(binned, dims=("realization", "time", "rho_bin"),
                        coords=dict(realization=p_rho["realization"], time=p_rho["time"],
                                    rho_bin=("rho_bin", centres, dict(long_name="geometric-mean rho of the bin",
                                                                      units="1"))),
                        attrs=dict(long_name=f"P(rho, t) of each realization averaged over log bins of rho "
                                             f"({BINS_PER_DECADE} per decade)", units="1"))


def flat_tolerance(samples, rho, t, z_max: float) -> float:
    """How far a local slope of t^(4/3) P may stray from the median of a flat range at
    time t: :data:`granjax.paper.analysis.FLAT_TOLERANCE`, or twice the median
    jackknife error of the local slopes on z <= ``z_max`` where that is larger (a
    range is not flat when it bends by more than its noise). ``samples``: binned P
    (realization, rho_bin) at t."""
    count = samples.shape[0]
    z = rho / t ** (2 / 3)
    inside = z <= z_max
    if count < 3 or inside.sum() < 2:
        return analysis.FLAT_TOLERANCE
    total = samples[:, inside].sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        slopes = np.array([local_slope(z[inside], (total - row) / (count - 1))[1] for row in samples[:, inside]])
    error = jackknife_stderr(slopes)
    error = error[np.isfinite(error)]
    return max(analysis.FLAT_TOLERANCE, 2 * float(np.median(error))) if error.size else analysis.FLAT_TOLERANCE


def small_density_fit(samples, rho, times, z_max: float = FIT_Z_MAX, pick: str = "widest") -> dict:
    """The small-z exponent of f1 at each output time and pooled over the times that
    collapse. ``samples``: binned P (realization, time, rho_bin). Each time is fitted on
    the flat range (``pick``, :func:`granjax.paper.analysis.flat_fit`, within
    :func:`flat_tolerance`) of its local slope inside z <= ``z_max`` (the excess of boxes
    with a few particles at small rho, cluster edges, is not flat and stays out), with a
    jackknife error on that range; a time collapses when its fitted points agree with the
    last fitted time's curve (:func:`granjax.paper.analysis.collapse_chi2`); the pooled
    exponent is one fit of the fitted points of the collapsing times, with a jackknife
    error."""
    mean = samples.mean(axis=0)
    count = samples.shape[0]
    error = samples.std(axis=0, ddof=1) / math.sqrt(count) if count > 1 else np.full_like(mean, np.nan)
    relative = np.divide(error, mean, out=np.full_like(mean, np.nan), where=mean > 0)
    fits = [analysis.flat_fit(*scaled(rho, mean[i], t), 0.0, z_max, pick=pick,
                              tolerance=flat_tolerance(samples[:, i], rho, t, z_max)) for i, t in enumerate(times)]
    per_time = np.full(len(times), np.nan)
    per_time_error = np.full(len(times), np.nan)
    for i, (t, found) in enumerate(zip(times, fits)):
        if np.isfinite(found.exponent):
            per_time[i], per_time_error[i] = analysis.jackknife(
                lambda p: analysis.fit_power_law(*scaled(rho, p, t), found.lo, found.hi)[0], samples[:, i])
    fitted = np.nonzero(np.isfinite(per_time))[0]
    chi2 = np.full(len(times), np.nan)
    if fitted.size:
        last = fitted[-1]
        reference = (*scaled(rho, mean[last], times[last]), relative[last])
        for i in fitted:
            z, y = scaled(rho, mean[i], times[i])
            inside = (z >= fits[i].lo) & (z <= fits[i].hi)
            chi2[i] = analysis.collapse_chi2(reference, (z[inside], y[inside], relative[i][inside]))
    pooled = np.isfinite(per_time) & (chi2 <= analysis.COLLAPSE_CHI2)

    def pooled_fit(p):
        points = [scaled(rho, p[i], times[i]) for i in np.nonzero(pooled)[0]]
        windows = [(fits[i].lo, fits[i].hi) for i in np.nonzero(pooled)[0]]
        z = np.concatenate([x[(x >= lo) & (x <= hi)] for (x, _), (lo, hi) in zip(points, windows)])
        y = np.concatenate([v[(x >= lo) & (x <= hi)] for (x, v), (lo, hi) in zip(points, windows)])
        return analysis.fit_power_law(z, y, 0.0, np.inf)

    exponent, exponent_error, fit_error = math.nan, math.nan, math.nan
    if pooled.any():
        exponent, exponent_error = analysis.jackknife(lambda p: pooled_fit(p)[0], samples)
        fit_error = pooled_fit(mean)[1]
    return dict(exponent=exponent, stderr=exponent_error, fit_stderr=fit_error, per_time=per_time,
                per_time_stderr=per_time_error,
                lo=np.array([f.lo for f in fits]), hi=np.array([f.hi for f in fits]), chi2=chi2, pooled=pooled,
                fits=fits)


def analyse(dataset, config: dict, output_dir) -> list:
    """The small-z exponent of f1 per output time, pooled over the collapsing times, with
    its jackknife error and the systematic spread over :data:`VARIANTS` and the pooled
    times, from the binned
    per-realization P of a run of :func:`run` (or of its published dataset); writes
    pmass_<gas>.nc and its figures."""
    gas = "sticky" if dataset.attrs["model"] == "sticky" else "granular"
    gas_config = {**config[gas], "mode": config["mode"]}
    binned = dataset["P_rho_binned_per_realization"].transpose("realization", "time", "rho_bin")
    rho, times, samples = binned["rho_bin"].values, binned["time"].values, binned.values
    found = small_density_fit(samples, rho, times)
    others = [small_density_fit(samples, rho, times, **variant)["exponent"] for variant in VARIANTS]
    systematic = analysis.half_spread([found["exponent"], *others, *found["per_time"][found["pooled"]]])
    window = (f"per output time: the flat range (local slopes within {analysis.FLAT_TOLERANCE:g} or twice their "
              f"jackknife error of their median, "
              f">= {analysis.FLAT_MINIMUM_POINTS} log bins spanning a factor {analysis.FLAT_MINIMUM_SPAN:g}) of "
              f"t^(4/3) P against z = rho / t^(2/3) on z <= {FIT_Z_MAX:g}, {BINS_PER_DECADE} log bins per decade of "
              f"rho; pooled: "
              f"the times whose fitted points collapse on the last fitted time's curve (chi^2/dof <= "
              f"{analysis.COLLAPSE_CHI2:g})")
    variables = dict(
        P_rho_exponent_per_time=(found["per_time"], "small-z exponent of t^(4/3) P at this time", "1"),
        P_rho_exponent_per_time_stderr=(found["per_time_stderr"], "delete-one jackknife error over realizations",
                                        "1"),
        P_rho_window_lo=(found["lo"], "smallest z = rho / t^(2/3) of the fit at this time", "1"),
        P_rho_window_hi=(found["hi"], "largest z = rho / t^(2/3) of the fit at this time", "1"),
        P_rho_collapse_chi2=(found["chi2"], "chi^2/dof of this time's fitted points against the last fitted "
                                            "time's curve", "1"),
        P_rho_pooled=(found["pooled"].astype(float), "1: this time collapses and is pooled", "1"),
    )
    result = dataset.assign({name: ("time", values, dict(long_name=long_name, units=units))
                             for name, (values, long_name, units) in variables.items()})
    written = [study.write(result, output_dir, f"pmass_{gas}.nc", P_rho_exponent=found["exponent"],
                           P_rho_exponent_stderr=found["fit_stderr"],
                           P_rho_exponent_jackknife_stderr=found["stderr"], P_rho_exponent_systematic=systematic,
                           P_rho_exponent_variants=", ".join(", ".join(f"{key} {value}" for key, value in v.items())
                                                             for v in VARIANTS) + ", each pooled time alone",
                           P_rho_pooled_times=times[found["pooled"]], expected_exponent=-0.5, fit_window=window)]
    label = "0pmass2" if gas == "sticky" else "pd"
    summary = (f"small-z slope {analysis.format_fit(found['exponent'], found['stderr'])} ± {systematic:.2f} (sys), "
               f"{int(found['pooled'].sum())} of {times.size} times pooled (expected -1/2)")
    written.append(plot.save(collapse_figure(samples.mean(axis=0), rho, times, found, gas_config, label, summary),
                             output_dir / f"pmass_{gas}.png"))
    written.append(plot.save(slopes_figure(found, times, gas_config, label), output_dir / f"pmass_{gas}_slopes.png"))
    return written


def collapse_figure(mean, rho, times, found, gas_config, label, summary):
    """P(rho, t) at each output time and its collapse, with the pooled fit."""
    positive = [mean[i] > 0 for i in range(times.size)]
    curves = [plot.Curve(rho[keep], mean[i][keep], f"t = {t:g}") for i, (t, keep) in enumerate(zip(times, positive))]
    collapsed = [plot.Curve(*scaled(rho[keep], mean[i][keep], t)) for i, (t, keep) in enumerate(zip(times, positive))]
    last = curves[-1]
    middle = len(last.x) // 2
    curves.append(plot.power_law_guide(rho, -0.5, (last.x[middle], 3 * last.y[middle]), "slope -1/2"))
    pooled = np.nonzero(found["pooled"])[0]
    if pooled.size:
        lo, hi = float(np.min(found["lo"][pooled])), float(np.max(found["hi"][pooled]))
        z0, y0 = collapsed[pooled[-1]].x, collapsed[pooled[-1]].y
        inside = np.nonzero((z0 >= lo) & (z0 <= hi))[0]
        collapsed.append(plot.power_law_guide((lo, hi), found["exponent"], (z0[inside[0]], y0[inside[0]]),
                                              f"fit {analysis.format_fit(found['exponent'], found['stderr'])}"))
    return plot.scaling_figure(
        curves, collapsed, xlabel=r"$\rho$", ylabel=r"$P(\rho,t)$", inset_xlabel=r"$\rho/t^{2/3}$",
        inset_ylabel=r"$t^{4/3}P(\rho,t)$", inset_position="lower left",
        title=f"pmass ({label}): {study.describe_gas(gas_config)}\n{summary}",
        note=study.run_note(gas_config, "L = 20000" + (", delta = 0.001, t = 200-1600" if "delta" in gas_config
                                                       else "")))


def slopes_figure(found, times, gas_config, label):
    """Local slopes d log f1 / d log z at each output time, the fitted flat range thick;
    the times that collapse and are pooled drawn solid, the others dashed."""
    figure = Figure(figsize=(6.4, 4.6), layout="constrained")
    axes = figure.add_subplot()
    for index, (t, local) in enumerate(zip(times, found["fits"])):
        pooled = "pooled" if found["pooled"][index] else "not pooled"
        plot.draw_local_slopes(axes, local, f"C{index % 10}",
                               f"t = {t:g}: {analysis.format_fit(found['per_time'][index], found['per_time_stderr'][index])}"
                               f" ({pooled})", dashed=not found["pooled"][index])
    axes.axhline(-0.5, color="gray", linestyle="--", linewidth=0.8)
    axes.set(xscale="log", xlabel=r"$z = \rho/t^{2/3}$", ylabel=r"local slope of $t^{4/3}P$", ylim=(-4, 1.5),
             title=f"pmass ({label}) local slopes: {study.describe_gas(gas_config)}\nthick: the fitted flat range; "
                   f"dashed: not collapsed", )
    axes.axvline(FIT_Z_MAX, color="gray", linestyle=":", linewidth=0.8)
    axes.legend(fontsize=6, frameon=False)
    plot.add_note(figure, study.run_note(gas_config))
    return figure


ANALYSES = {"pmass_sticky.nc": analyse, "pmass_granular.nc": analyse}
