"""E(x, t), the empty-interval distribution, of the sticky gas (0epgp) and the granular gas (epgp); collapse t^(2/3) E vs x / t^(2/3)."""

from __future__ import annotations

import numpy as np

from granjax import plot, theory
from granjax.paper import analysis, study

NAME = "epgp"
ORDER = 6
TINY, QUICK, FULL = study.COMPARISON["tiny"], study.COMPARISON["quick"], study.COMPARISON["full"]
expected_cost = study.COMPARISON_COST


def collapse(x, e, t, length):
    return theory.empty_interval_collapse(x, e, t)


def run(config: dict, output_dir) -> list:
    written = []
    raws = [raw for raw, _ in study.comparison_runs(config, output_dir)]
    for gas, (mean, gas_config), raw in zip(("sticky", "granular"), study.comparison_ensembles(config, output_dir),
                                            raws):
        times = mean["time"].values
        curves, collapsed = study.time_curves(mean, "E", "run_length", collapse, log_binned=True)
        # the scale of E: its mean length should grow as t^(2/3)
        exponent, error, _ = analysis.fit_power_law(times, mean["coarsening_length_empty"].values, 0.0, float("inf"))
        _, jackknife_error = analysis.jackknife(lambda lengths: analysis.fit_power_law(times, lengths, 0.0, np.inf)[0],
                                                raw["coarsening_length_empty"].values)
        label = "0epgp" if gas == "sticky" else "epgp"
        figure = plot.scaling_figure(
            curves, collapsed, xlabel="x (boxes)", ylabel=r"$E(x,t)$", inset_xlabel=r"$x/t^{2/3}$",
            inset_ylabel=r"$t^{2/3}E(x,t)$", inset_position="lower left",
            title=f"epgp ({label}): {study.describe_gas(gas_config)}\n"
                  f"mean empty length ~ t^{analysis.format_fit(exponent, jackknife_error)} (jackknife; expected 2/3)",
            note=study.run_note(gas_config, "L = 20000" + (", delta = 0.001, t = 200-1600" if gas == "granular" else "")),
        )
        written.append(study.write(mean[["E", "E_stderr", "E_runs", "coarsening_length_empty"]], output_dir,
                                f"epgp_{gas}.nc", empty_length_exponent=exponent,
                                empty_length_exponent_stderr=error, expected_exponent=2 / 3,
                                empty_length_exponent_jackknife_stderr=jackknife_error))
        written.append(plot.save(figure, output_dir / f"epgp_{gas}.png"))
    return written
