"""P(rho, t) of the sticky gas (0pmass2) and the granular gas at intermediate times (pd): slope -1/2; collapse t^(4/3) P vs rho / t^(2/3)."""

from __future__ import annotations

import numpy as np

from granjax import plot, theory
from granjax.paper import analysis, study

NAME = "pmass"
ORDER = 5
TINY, QUICK, FULL = study.COMPARISON["tiny"], study.COMPARISON["quick"], study.COMPARISON["full"]
expected_cost = study.COMPARISON_COST
# fit of the collapse, all output times pooled: rho / t^(2/3) in FIT_WINDOW and rho >= FIT_RHO_MIN
# (the granular gas has an excess of boxes with a few particles, cluster edges, at small rho)
FIT_WINDOW = (0.02, 0.3)  # f1(z) ~ z^(-1/2) only for z << 1
FIT_RHO_MIN = 4


def collapse(rho, p, t, length):
    return theory.density_distribution_collapse(rho, p, t)


def small_density_fit(mean):
    """(exponent, fit stderr, amplitude) of t^(4/3) P = f1(rho / t^(2/3)) ~ z^a on the window,
    rho >= FIT_RHO_MIN, log-binned, output times pooled; and the curves it was fitted on."""
    curves, collapsed = study.time_curves(mean, "P_rho", "rho", collapse, log_binned=True)
    pooled = [(z, y) for curve, scaled in zip(curves, collapsed) for rho, z, y in zip(curve.x, scaled.x, scaled.y)
              if rho >= FIT_RHO_MIN]
    return analysis.fit_power_law(*np.array(pooled).T, *FIT_WINDOW), curves, collapsed


def run(config: dict, output_dir) -> list:
    written = []
    raws = [raw for raw, _ in study.comparison_runs(config, output_dir)]
    for gas, (mean, gas_config), raw in zip(("sticky", "granular"), study.comparison_ensembles(config, output_dir),
                                            raws):
        (exponent, error, amplitude), curves, collapsed = small_density_fit(mean)
        _, jackknife_error = analysis.jackknife(
            lambda p: small_density_fit(mean[["P_rho"]].copy(data={"P_rho": p}))[0][0], raw["P_rho"].values)
        last = curves[-1]
        middle = len(last.x) // 2
        curves.append(plot.power_law_guide(np.concatenate([c.x for c in curves]), -0.5,
                                           (last.x[middle], 3 * last.y[middle]), "slope -1/2"))
        collapsed.append(plot.power_law_guide(FIT_WINDOW, exponent, (FIT_WINDOW[0], amplitude * FIT_WINDOW[0] ** exponent),
                                              f"fit {analysis.format_fit(exponent, error)}"))
        label = "0pmass2" if gas == "sticky" else "pd"
        figure = plot.scaling_figure(
            curves, collapsed, xlabel=r"$\rho$", ylabel=r"$P(\rho,t)$",
            inset_xlabel=r"$\rho/t^{2/3}$", inset_ylabel=r"$t^{4/3}P(\rho,t)$", inset_position="lower left",
            title=f"pmass ({label}): {study.describe_gas(gas_config)}\n"
                  f"small-z slope {analysis.format_fit(exponent, jackknife_error)} (jackknife; expected -1/2)",
            note=study.run_note(gas_config, "L = 20000" + (", delta = 0.001, t = 200-1600" if gas == "granular" else "")),
        )
        written.append(study.write(mean[["P_rho", "P_rho_stderr", "P_rho_overflow"]], output_dir, f"pmass_{gas}.nc",
                                P_rho_exponent=exponent, P_rho_exponent_stderr=error, expected_exponent=-0.5,
                                P_rho_exponent_jackknife_stderr=jackknife_error,
                                fit_window="0.02 <= rho / t^(2/3) <= 0.3 and rho >= 4, log-binned, all output times pooled"))
        written.append(plot.save(figure, output_dir / f"pmass_{gas}.png"))
    return written
