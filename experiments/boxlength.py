"""t_1, <rho^2>/<rho^2>_sticky and the growth exponent against the box length b of <rho^2> (beyond the paper)."""

from __future__ import annotations

import math

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from granjax import plot
from granjax.paper import analysis, study

NAME = "boxlength"
ORDER = 14

# The paper measures <rho^2> in boxes of one mean spacing. Every box length here comes from
# the same realizations (the particle positions at each output time), so the curves differ
# only by the coarse graining. seed 0 is that of S3deltas and mntdel0.001.
TINY = dict(length=200, realizations=2, times=tuple(np.geomspace(1, 60, 7)), deltas=(0.05, 0.1),
            sigmas=(math.inf, 3.0), r0=0.5, seed=0, box_lengths=(0.5, 1.0, 4.0), fit_from=3.0)
QUICK = dict(length=3000, realizations=4, times=tuple(np.geomspace(1, 2000, 18)), deltas=(0.01, 0.02, 0.04),
             sigmas=(math.inf, 3.0), r0=0.5, seed=0, box_lengths=(0.25, 0.5, 1.0, 2.0, 4.0, 16.0, 64.0),
             fit_from=30.0)
FULL = dict(length=study.PAPER_LENGTH, realizations=10, times=tuple(np.geomspace(1, 1e4, 25)),
            deltas=(0.001, 0.002, 0.004), sigmas=(math.inf, 3.0), r0=0.5, seed=0,
            box_lengths=(0.25, 0.5, 1.0, 2.0, 4.0, 16.0, 64.0), fit_from=30.0)

expected_cost = (
    "per realization to t = 1e4 at N = 20000: sigma 3 ~2.0e9 collisions (delta 0.001) + ~1e9 (0.002) + ~6e8 (0.004), "
    "sigma inf ~7e8 + ~4e8 + ~2e8 (counted with a sequential C heap code); 10 realizations ~5e10 collisions, "
    "~1.5 h on 2 cores; the particle states of every output time are kept for the box counts (80 MB per case)"
)


def cases(config: dict) -> dict:
    found = {"sticky": study.sticky_gas()}
    for sigma in config["sigmas"]:
        for delta in config["deltas"]:
            found[f"sigma = {sigma:g}, delta = {delta:g}"] = study.granular_gas(config["r0"], delta, sigma)
    return found


def run(config: dict, output_dir) -> list:
    models = cases(config)
    raws = study.gathered(lambda model=model: study.ensemble(model, config, config["times"], observables=("rho2",),
                                                             save_state=True, output_dir=output_dir)
                          for model in models.values())
    boxes = [box_count(config["length"], b) for b in config["box_lengths"]]
    rho2 = xr.concat([box_rho2(raw["position"].values, config["length"], boxes) for raw in raws],
                     dim=xr.Variable("case", list(models)))
    stacked = xr.Dataset(
        {"rho2_per_realization": (("case", "box_length", "realization", "time"), rho2.values,
                                  dict(long_name="second moment of the box density per realization",
                                       units="1", definition="sum_i rho_i^2 / M in M = round(L / b) boxes"))},
        coords=dict(case=list(models), box_length=("box_length", config["length"] / np.asarray(boxes, float),
                                                   dict(long_name="box length L / M", units="l0")),
                    time=raws[0]["time"], realization=raws[0]["realization"]),
        attrs=study.combined_attrs(raws, list(models)))
    for key in ("r0", "delta", "sigma"):
        stacked = stacked.assign_coords({key: ("case", [float(m.describe().get(key, np.nan)) for m in models.values()])})
    return analyse(stacked, config, output_dir)


def box_count(length: int, box_length: float) -> int:
    """M boxes of length L / M closest to ``box_length``."""
    return max(1, int(round(length / box_length)))


def box_rho2(positions: np.ndarray, length: float, boxes) -> xr.DataArray:
    """<rho^2> = sum_i rho_i^2 / M of wrapped positions (R, T, N) for each box count
    in ``boxes``: (box_length, realization, time)."""
    realizations, times, _ = positions.shape
    values = np.empty((len(boxes), realizations, times))
    for index, m in enumerate(boxes):
        box = np.minimum(np.floor(positions * (m / length)).astype(np.int64), m - 1)
        for r in range(realizations):
            for j in range(times):
                counts = np.bincount(box[r, j], minlength=m)
                values[index, r, j] = np.dot(counts, counts) / m
    return xr.DataArray(values, dims=("box_length", "realization", "time"))


def analyse(stacked, config: dict, output_dir) -> list:
    """Per box length: the ensemble mean <rho^2>, t_1 at every threshold
    (:func:`granjax.paper.analysis.with_crossover_times`) and the growth exponent of
    <rho^2> on fit_from <= t <= t_1(0.9) (sticky: t >= fit_from); writes boxlength.nc
    and its figure."""
    per_b = [per_box_length(stacked.isel(box_length=i), config["fit_from"]) for i in range(stacked.sizes["box_length"])]
    keep = list(analysis.CROSSOVER_FIELDS) + ["rho2", "rho2_stderr", "rho2_exponent", "rho2_exponent_stderr"]
    found = xr.concat([ds[keep] for ds in per_b], dim="box_length").transpose("case", "box_length", ...)
    result = stacked.drop_vars(keep, errors="ignore").assign({name: found[name] for name in keep})
    result["rho2"].attrs.update(long_name="ensemble mean of rho2_per_realization", units="1")
    result["rho2_stderr"].attrs.update(long_name="standard error of rho2", units="1")
    result["rho2_exponent"].attrs.update(
        long_name="growth exponent of <rho^2> on fit_from <= t <= t1 at threshold 0.9 (sticky: t >= fit_from)",
        units="1")
    result["rho2_exponent_stderr"].attrs.update(long_name="standard error of the fit (a lower bound)", units="1")
    data = study.write(result, output_dir, "boxlength.nc", fit_from=config["fit_from"],
                       t1_definition=analysis.CROSSOVER_DEFINITION)
    return [data, plot.save(figure(result, config), output_dir / "boxlength.png")]


def per_box_length(stacked, fit_from: float):
    """Mean <rho^2>, t_1 at every threshold and the growth exponent of each case at one
    box length (``stacked`` without the box_length dim)."""
    per_realization = stacked["rho2_per_realization"]
    count = stacked.sizes["realization"]
    mean = per_realization.mean("realization")
    error = per_realization.std("realization", ddof=1) / math.sqrt(count) if count > 1 else mean * np.inf
    found = analysis.with_crossover_times(stacked.assign(rho2=mean, rho2_stderr=error))
    times = stacked["time"].values
    exponents = []
    for case in found["case"].values:
        row = found.sel(case=case)
        end = times[-1] if case == "sticky" else float(row["t1"].sel(threshold=analysis.CROSSOVER_THRESHOLD))
        exponents.append(analysis.fit_power_law(times, row["rho2"].values, fit_from,
                                                end if math.isfinite(end) else times[-1])[:2])
    exponents = np.asarray(exponents)
    return found.assign(rho2_exponent=("case", exponents[:, 0]), rho2_exponent_stderr=("case", exponents[:, 1]))


def figure(result, config: dict) -> Figure:
    """(a) t_1 delta against b at thresholds 0.9 and 0.7, (b) the ratio to the sticky gas
    against t delta at every b for one case, (c) the growth exponent against b."""
    fig = Figure(figsize=(13.5, 4.6), layout="constrained")
    crossing, ratio, growth = fig.subplots(1, 3)
    b = result["box_length"].values
    granular = [case for case in result["case"].values if case != "sticky"]
    end = float(result["time"].values[-1])
    for index, case in enumerate(granular):
        delta = float(result["delta"].sel(case=case))
        color = f"C{index}"
        for threshold, dash in ((0.9, "-"), (0.7, "--")):
            row = result.sel(case=case, threshold=threshold)
            value, error = row["t1"].values * delta, row["t1_stderr"].values * delta
            crossing.errorbar(b, value, yerr=np.where(np.isfinite(error), error, np.nan), color=color,
                              linestyle=dash, marker="o", markersize=3, capsize=2, linewidth=1.0,
                              label=f"{case}, h = {threshold:g}")
            censored = ~np.isfinite(value)
            crossing.plot(b[censored], np.full(censored.sum(), end * delta), linestyle="none", marker="^",
                          markerfacecolor="none", color=color)
        growth.errorbar(b, result["rho2_exponent"].sel(case=case), yerr=result["rho2_exponent_stderr"].sel(case=case),
                        color=color, marker="o", markersize=3, capsize=2, linewidth=1.0, label=case)
    growth.errorbar(b, result["rho2_exponent"].sel(case="sticky"), yerr=result["rho2_exponent_stderr"].sel(case="sticky"),
                    color="black", linestyle=":", marker="s", markersize=3, capsize=2, label="sticky")
    growth.axhline(2 / 3, color="gray", linewidth=0.8)
    shown = granular[len(config["deltas"]) - 1]
    delta = float(result["delta"].sel(case=shown))
    times = result["time"].values
    for index, length in enumerate(b):
        values = (result["rho2"].sel(case=shown, box_length=length) / result["rho2"].sel(case="sticky", box_length=length))
        ratio.plot(times * delta, values, color=f"C{index}", linewidth=1.0, label=f"b = {length:.3g}")
    for threshold in analysis.CROSSOVER_THRESHOLDS:
        ratio.axhline(threshold, color="gray", linewidth=0.6, linestyle=":")
    crossing.set(xscale="log", yscale="log", xlabel="box length b (mean spacings)", ylabel=r"$t_1\,\delta$",
                 title="(a) t_1 delta (solid h = 0.9, dashed 0.7; open ^: not reached)")
    ratio.set(xscale="log", xlabel=r"$t\,\delta$", ylabel=r"$\langle\rho^2\rangle / \langle\rho^2\rangle_{sticky}$",
              title=f"(b) {shown}")
    growth.set(xscale="log", xlabel="box length b (mean spacings)", ylabel="growth exponent of <rho^2>",
               title=f"(c) exponent on {config['fit_from']:g} <= t <= t_1(0.9)")
    for axes in (crossing, ratio, growth):
        axes.legend(fontsize=6, frameon=False)
    plot.add_note(fig, study.run_note(config, "L = 20000, box length 1 only"))
    return fig


ANALYSES = {"boxlength.nc": analyse}
