"""<rho^2>(t) for sigma 3, 4, 5, 10, inf at fixed delta (r0 0.5): t_1 grows as sigma decreases, finite at sigma = inf."""

from __future__ import annotations

import math

import numpy as np

from granjax import plot
from granjax.paper import analysis, study

NAME = "mntdel0.001"
ORDER = 3

# fit_from: the sticky <rho^2> exponent is fitted on fit_from <= t; the granular ones on
# granular_fit_from <= t <= t_1 (after joining the sticky curve, before leaving it).
TINY = dict(length=200, realizations=2, times=tuple(np.geomspace(1, 60, 7)), delta=0.1, sigmas=(3.0, math.inf),
            r0=0.5, seed=0, fit_from=3.0, granular_fit_from=3.0)
# Quick: delta 0.01 instead of the paper's 0.001 (t_1 ~ 1-7 / delta within t <= 2000).
QUICK = dict(length=2000, realizations=4, times=tuple(np.geomspace(1, 2000, 18)), delta=0.01,
             sigmas=(3.0, 4.0, 5.0, 10.0, math.inf), r0=0.5, seed=0, fit_from=10.0, granular_fit_from=30.0)
FULL = dict(length=study.PAPER_LENGTH, realizations=10, times=tuple(np.geomspace(1, 1e4, 25)), delta=0.001,
            sigmas=(3.0, 4.0, 5.0, 10.0, math.inf), r0=0.5, seed=0, fit_from=10.0, granular_fit_from=30.0)

expected_cost = (
    "per realization to t = 1e4 at N = 20000, delta 0.001: ~2.0e9 collisions at sigma 3 down to ~7e8 at "
    "sigma inf (counted with a sequential C heap code), ~6e9 for the five sigmas; 10 realizations ~6e10 collisions, ~1.7 h at 1e7 "
    "collisions/s"
)


def run(config: dict, output_dir) -> list:
    cases = {"sticky": study.sticky_gas()}
    for sigma in config["sigmas"]:
        cases[f"sigma = {sigma:g}"] = study.granular_gas(config["r0"], config["delta"], sigma)
    stacked = study.run_cases(cases, config, config["times"], observables=("rho2",), output_dir=output_dir)
    return analyse(stacked, config, output_dir)


def analyse(stacked, config: dict, output_dir) -> list:
    """Growth exponents on granular_fit_from <= t <= t_1 and t_1 (every threshold) of a
    run of :func:`run` (or of its published dataset); writes mntdel0.001.nc and the figure."""
    stacked = analysis.with_crossover_times(stacked)
    times = stacked["time"].values
    t1 = analysis.crossover_times(stacked)
    exponents = analysis.growth_exponents(stacked, t1, config["fit_from"], config["granular_fit_from"])
    suffix = {case: f" (slope {analysis.format_fit(exponents[case][0], exponents[case][2])}" + (
        f", t_1 = {analysis.format_fit(t1[case].value, t1[case].stderr)})" if case in t1 else ")") for case in exponents}
    curves = study.rho2_curves(stacked, suffix)
    sticky_exponent, _, sticky_amplitude = analysis.fit_power_law(times, stacked["rho2"].sel(case="sticky").values,
                                                                  config["fit_from"], times[-1])
    curves.append(study.rho2_guide(times, config["fit_from"], sticky_amplitude, sticky_exponent))
    figure = plot.scaling_figure(
        curves, xlabel="t", ylabel=r"$\langle\rho^2\rangle$", legend_position="lower right",
        title=f"mntdel0.001: granular gas, delta = {config['delta']:g}, r0 = {config['r0']:g}; sticky dotted",
        note=study.run_note(config, "L = 20000, delta = 0.001 (quick: larger delta, so t_1 is reached)"),
    )
    data = study.write(stacked, output_dir, "mntdel0.001.nc", **analysis.growth_exponent_attrs(exponents),
                    fit_window=f"granular: {config['granular_fit_from']:g} <= t <= t_1; "
                               f"sticky: t >= {config['fit_from']:g}",
                    fit_window_variants=f"t >= {', '.join(f'{t:g}' for t in analysis.GROWTH_FIT_STARTS)} up to t_1 at "
                                        f"every threshold where it is reached (sticky: the last time)",
                    **analysis.crossover_attrs(t1))
    return [data, plot.save(figure, output_dir / "mntdel0.001.png")]


ANALYSES = {"mntdel0.001.nc": analyse}
