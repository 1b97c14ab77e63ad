"""Independent interval approximation (Sec. VI): C~(s) predicted from the measured O and E against the Laplace transform of the measured occupation correlation."""

from __future__ import annotations

import numpy as np

from granjax import plot, theory
from granjax.paper import study

NAME = "iia"
ORDER = 11
TINY, QUICK, FULL = study.COMPARISON["tiny"], study.COMPARISON["quick"], study.COMPARISON["full"]
expected_cost = study.COMPARISON_COST
SCALED_S = np.geomspace(0.1, 100.0, 40)  # s L


def run(config: dict, output_dir) -> list:
    written = []
    for gas, (mean, gas_config) in zip(("sticky", "granular"), study.comparison_ensembles(config, output_dir)):
        times = mean["time"].values
        curves, ratios, predicted_all, measured_all = [], [], [], []
        for index, t in enumerate(times):
            length = float(mean["coarsening_length"].sel(time=t))
            s = SCALED_S / length
            at = mean.sel(time=t)
            predicted = theory.iia_correlation_laplace(s, at["O"].values, at["E"].values)
            measured = theory.measured_correlation_laplace(at["C_nn"].values, s)
            predicted_all.append(predicted)
            measured_all.append(measured)
            color = dict(color=f"C{index}")
            curves.append(plot.Curve(SCALED_S, measured / length, f"t = {t:g} measured",
                                     style=dict(color, linestyle="none", marker="o", markersize=3)))
            curves.append(plot.Curve(SCALED_S, predicted / length, style=dict(color, marker="none")))
            ratios.append(plot.Curve(SCALED_S, predicted / measured, style=color))
        deviation = float(np.mean(np.abs(np.log(np.array(predicted_all) / np.array(measured_all)))))
        ratios.append(plot.Curve(SCALED_S, np.ones_like(SCALED_S), style=plot.GUIDE_STYLE))
        figure = plot.scaling_figure(
            curves, ratios, xlabel=r"$s\mathcal{L}$", ylabel=r"$\tilde C(s)/\mathcal{L}$ (points: measured, lines: IIA)",
            inset_xlabel=r"$s\mathcal{L}$", inset_ylabel="IIA / measured", inset_scale=("log", "linear"),
            inset_position="upper right", legend_position="lower left",
            title=f"iia: {study.describe_gas(gas_config)}\nmean |log(IIA / measured)| = {deviation:.3f}",
            note=study.run_note(gas_config, "L = 20000" + (", delta = 0.001, t = 200-1600" if gas == "granular" else "")),
        )
        result = mean[["coarsening_length"]].assign(
            scaled_s=("scaled_s", SCALED_S),
            laplace_measured=(("time", "scaled_s"), np.array(measured_all)),
            laplace_iia=(("time", "scaled_s"), np.array(predicted_all)))
        written.append(study.write(result, output_dir, f"iia_{gas}.nc", mean_abs_log_deviation=deviation,
                                definition="C(x) = C_nn(x) / C_nn(0); s = scaled_s / coarsening_length"))
        written.append(plot.save(figure, output_dir / f"iia_{gas}.png"))
    return written
