"""S_rhorho(k, t) (transform of 1 - C_rhorho) of the sticky gas (0dcorr0G) and the granular gas (dcorr); collapse S / L vs k L, slope -2 (Porod)."""

from __future__ import annotations

import numpy as np

from granjax import analysis, plot, study, theory

NAME = "dcorr"
ORDER = 9
TINY, QUICK, FULL = study.COMPARISON["tiny"], study.COMPARISON["quick"], study.COMPARISON["full"]
expected_cost = study.COMPARISON_COST
FIT_WINDOW = (2.0, 10.0)  # in k L, and k <= 1 (a box)


def collapse(k, s, t, length):
    return theory.structure_factor_collapse(k, s, length)


def run(config: dict, output_dir) -> list:
    written = []
    for gas, (mean, gas_config) in zip(("sticky", "granular"), study.comparison_ensembles(config, output_dir)):
        curves, collapsed = study.time_curves(mean, "S_rhorho", "k", collapse, minimum=1e-12, maximum=1.0,
                                           log_binned=True)
        scaled_k = np.concatenate([c.x for c in collapsed])
        scaled_s = np.concatenate([c.y for c in collapsed])
        exponent, error, amplitude = analysis.fit_power_law(scaled_k, scaled_s, *FIT_WINDOW)
        collapsed.append(plot.power_law_guide((FIT_WINDOW[0] / 2, FIT_WINDOW[1] * 2), -2.0, (FIT_WINDOW[0], amplitude * FIT_WINDOW[0] ** exponent),
                                              f"slope -2; fit {analysis.format_fit(exponent, error)}"))
        label = "0dcorr0G" if gas == "sticky" else "dcorr"
        figure = plot.scaling_figure(
            curves, collapsed, xlabel="k", ylabel=r"$S_{\rho\rho}(k,t)$", inset_xlabel=r"$k\mathcal{L}$",
            inset_ylabel=r"$S_{\rho\rho}/\mathcal{L}$", inset_position="lower left",
            title=f"dcorr ({label}): {study.describe_gas(gas_config)}\n"
                  f"tail fit on {FIT_WINDOW[0]:g} <= kL <= {FIT_WINDOW[1]:g}: {analysis.format_fit(exponent, error)} "
                  f"(Porod: -2; theta = {-exponent - 1:.2f})",
            note=study.run_note(gas_config, "L = 20000" + (", delta = 0.001, t = 200-1600" if gas == "granular" else "")),
        )
        written.append(study.write(mean[["S_rhorho", "S_rhorho_stderr", "S_rhorho_raw", "coarsening_length"]],
                                output_dir, f"dcorr_{gas}.nc", S_rhorho_exponent=exponent,
                                S_rhorho_exponent_stderr=error, expected_exponent=-2.0,
                                fit_window="2 <= k L <= 10, k <= 1, all output times pooled, log-binned"))
        written.append(plot.save(figure, output_dir / f"dcorr_{gas}.png"))
    return written
