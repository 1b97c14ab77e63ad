"""<rho^2>(t) for several delta at sigma 3, r0 0.5, against the sticky gas; collapse delta^(2/3) <rho^2> vs t delta."""

from __future__ import annotations

import numpy as np

from granjax import plot, theory
from granjax.paper import analysis, study

NAME = "S3deltas"
ORDER = 2

# fit_from: the sticky <rho^2> exponent is fitted on fit_from <= t <= the last time.
TINY = dict(length=200, realizations=2, times=tuple(np.geomspace(1, 60, 7)), deltas=(0.05, 0.1), sigma=3.0,
            r0=0.5, seed=0, fit_from=3.0)
# Quick: 10x larger delta than the paper, so that t_1 ~ 3-7 / delta falls inside t <= 2000.
QUICK = dict(length=3000, realizations=4, times=tuple(np.geomspace(1, 2000, 18)), deltas=(0.01, 0.02, 0.04),
             sigma=3.0, r0=0.5, seed=0, fit_from=10.0)
FULL = dict(length=study.PAPER_LENGTH, realizations=10, times=tuple(np.geomspace(1, 1e4, 25)),
            deltas=(0.001, 0.002, 0.004), sigma=3.0, r0=0.5, seed=0, fit_from=10.0)

expected_cost = (
    "per realization to t = 1e4 at N = 20000: ~2.0e9 collisions (delta 0.001) + ~1e9 (0.002) + ~6e8 (0.004) "
    "(counted with a sequential C heap code); 10 realizations ~3.6e10 collisions, ~1 h at 1e7 collisions/s (several hours on the "
    "pure-JAX engine at ~2e6/s)"
)


def run(config: dict, output_dir) -> list:
    cases = {"sticky": study.sticky_gas()}
    for delta in config["deltas"]:
        cases[f"delta = {delta:g}"] = study.granular_gas(config["r0"], delta, config["sigma"])
    stacked = study.run_cases(cases, config, config["times"], observables=("rho2",), output_dir=output_dir)
    return analyse(stacked, config, output_dir)


def analyse(stacked, config: dict, output_dir) -> list:
    """The sticky exponent, t_1 (every threshold) and the delta collapse of a run of
    :func:`run` (or of its published dataset); writes S3deltas.nc and the figure."""
    stacked = analysis.with_crossover_times(stacked)
    times = stacked["time"].values
    sticky = stacked["rho2"].sel(case="sticky").values
    exponent, error, amplitude = analysis.fit_power_law(times, sticky, config["fit_from"], times[-1])
    granular = [case for case in stacked["case"].values if case != "sticky"]
    deltas = {case: float(stacked["delta"].sel(case=case)) for case in granular}
    t1 = analysis.crossover_times(stacked)
    t1_delta = {case: (t1[case].value * deltas[case], t1[case].stderr * deltas[case]) for case in granular}
    collapsed = {case: theory.rho2_delta_collapse(times, stacked["rho2"].sel(case=case).values, deltas[case])
                 for case in granular}
    quality = theory.collapse_quality(list(collapsed.values())) if len(granular) > 1 else float("nan")

    suffix = {"sticky": f" (fitted slope {analysis.format_fit(exponent, error)})"}
    suffix.update({case: f", t_1 delta = {analysis.format_fit(*t1_delta[case])}" for case in granular})
    curves = study.rho2_curves(stacked, suffix)
    curves.append(study.rho2_guide(times, config["fit_from"], amplitude, exponent))
    inset = [plot.Curve(*collapsed[case], style=dict(color=f"C{index + 1}")) for index, case in enumerate(granular)]
    figure = plot.scaling_figure(
        curves, inset, xlabel="t", ylabel=r"$\langle\rho^2\rangle$", inset_xlabel=r"$t\,\delta$",
        inset_ylabel=r"$\delta^{2/3}\langle\rho^2\rangle$", inset_position="upper left", legend_position="lower right",
        title=f"S3deltas: granular gas, sigma = {config['sigma']:g}, r0 = {config['r0']:g}; sticky dotted\n"
              f"collapse quality (mean squared log deviation) {quality:.3f}",
        note=study.run_note(config, "L = 20000, delta = 0.001-0.004 (quick: larger delta, so t_1 ~ 1/delta is reached)"),
    )
    data = study.write(stacked, output_dir, "S3deltas.nc", sticky_rho2_exponent=exponent,
                       sticky_rho2_exponent_stderr=error, expected_rho2_exponent=theory.STICKY_RHO2_EXPONENT,
                       **analysis.crossover_attrs(t1), t1_times_delta=np.array([t1_delta[c][0] for c in granular]),
                       collapse_quality=quality)
    return [data, plot.save(figure, output_dir / "S3deltas.png")]


ANALYSES = {"S3deltas.nc": analyse}
