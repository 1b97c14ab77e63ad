"""t_1 does not depend on r0: <rho^2>(t) for r0 = 0.1, 0.5, 0.8 at fixed delta and sigma (Sec. III text)."""

from __future__ import annotations

import numpy as np

from granjax import plot
from granjax.paper import analysis, study

NAME = "r0check"
ORDER = 4

TINY = dict(length=200, realizations=2, times=tuple(np.geomspace(1, 60, 5)), delta=0.1, sigma=3.0,
            r0s=(0.1, 0.8), seed=0)
# Quick: delta 0.01 (t_1 ~ 200-300) instead of 0.004, on a smaller ring.
QUICK = dict(length=3000, realizations=4, times=tuple(np.geomspace(1, 2000, 18)), delta=0.01, sigma=3.0,
             r0s=(0.1, 0.5, 0.8), seed=0)
FULL = dict(length=study.PAPER_LENGTH, realizations=10, times=tuple(np.geomspace(1, 1e4, 25)), delta=0.004,
            sigma=3.0, r0s=(0.1, 0.5, 0.8), seed=0)

LATE_T_DELTA = 3.0

expected_cost = (
    "per realization to t = 1e4 at N = 20000, sigma 3, delta 0.004: ~6e8 collisions at r0 0.5 "
    "(counted with a sequential C heap code; r0 0.1 costs less, 0.8 more, ~2e9 for three r0); 10 realizations ~2e10 collisions, "
    "~35 min at 1e7 collisions/s"
)


def run(config: dict, output_dir) -> list:
    cases = {"sticky": study.sticky_gas()}
    for r0 in config["r0s"]:
        cases[f"r0 = {r0:g}"] = study.granular_gas(r0, config["delta"], config["sigma"])
    stacked = study.run_cases(cases, config, config["times"], observables=("rho2",), output_dir=output_dir)
    return analyse(stacked, config, output_dir)


def analyse(stacked, config: dict, output_dir) -> list:
    """t_1 (every threshold) and the late spread of <rho^2> over r0 of a run of
    :func:`run` (or of its published dataset); writes r0check.nc and the figure."""
    stacked = analysis.with_crossover_times(stacked)
    times = stacked["time"].values
    sticky = stacked["rho2"].sel(case="sticky").values
    t1 = analysis.crossover_times(stacked)
    t1_values = np.array([t1[case].value for case in t1])
    mean_t1, std_t1 = analysis.mean_and_spread(t1_values)
    spread = std_t1 / mean_t1
    # r0 sets t_c (how fast clusters form) and so the threshold crossing; the claim is
    # about the curves after it: their spread over r0 at t delta >= LATE_T_DELTA
    granular = stacked["rho2"].sel(case=[case for case in stacked["case"].values if case != "sticky"])
    late = granular.sel(time=times * config["delta"] >= LATE_T_DELTA)
    late_spread = float((late.std("case") / late.mean("case")).mean()) if late.sizes["time"] else float("nan")
    curves = study.rho2_curves(stacked, {case: f", t_1 = {analysis.format_fit(value.value, value.stderr)}" for case, value in t1.items()})
    ratios = [plot.Curve(times * config["delta"], stacked["rho2"].sel(case=case).values / sticky,
                         style=dict(color=f"C{index}"))
              for index, case in enumerate(stacked["case"].values) if case != "sticky"]
    ratios.append(plot.Curve(times * config["delta"], np.full_like(times, analysis.CROSSOVER_THRESHOLD), f"{analysis.CROSSOVER_THRESHOLD:g}: t_1",
                             style=plot.GUIDE_STYLE))
    figure = plot.scaling_figure(
        curves, ratios, xlabel="t", ylabel=r"$\langle\rho^2\rangle$", inset_xlabel=r"$t\,\delta$",
        inset_ylabel=r"$\langle\rho^2\rangle / \langle\rho^2\rangle_{sticky}$", inset_scale=("log", "linear"),
        inset_position="lower right",
        title=f"r0check: delta {config['delta']:g}, sigma {config['sigma']:g}; at t delta >= {LATE_T_DELTA:g} "
              f"<rho^2> differs by {late_spread:.0%} over r0\n(crossing times t_1 spread {spread:.0%}: r0 sets t_c, "
              f"which shifts them)",
        note=study.run_note(config, "L = 20000, delta = 0.004"),
    )
    data = study.write(stacked, output_dir, "r0check.nc", **analysis.crossover_attrs(t1), t1_relative_spread=spread,
                       late_rho2_relative_spread=late_spread, late_t_delta=LATE_T_DELTA)
    return [data, plot.save(figure, output_dir / "r0check.png")]


ANALYSES = {"r0check.nc": analyse}
