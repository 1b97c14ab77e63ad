"""P(rho, t) of the sticky gas (0pmass2) and the granular gas at intermediate times (pd): slope -1/2; collapse t^(4/3) P vs rho / t^(2/3)."""

from __future__ import annotations

import numpy as np

from granjax import experiments as ex
from granjax import plot, theory

NAME = "pmass"
ORDER = 5
TINY, QUICK, FULL = ex.COMPARISON["tiny"], ex.COMPARISON["quick"], ex.COMPARISON["full"]
expected_cost = ex.COMPARISON_COST


def collapse(rho, p, t, length):
    return theory.density_distribution_collapse(rho, p, t)


def run(config: dict, output_dir) -> list:
    written = []
    for gas, (mean, gas_config) in zip(("sticky", "granular"), ex.comparison_ensembles(config, output_dir)):
        times = mean["time"].values
        curves, collapsed = ex.time_curves(mean, "P_rho", "rho", collapse, log_binned=True)
        last = mean["P_rho"].isel(time=-1)
        exponent, error, amplitude = ex.fit_power_law(last["rho"].values, last.values, 2.0,
                                                      max(0.3 * times[-1] ** (2 / 3), 5.0))
        anchor = amplitude * 2.0**exponent  # the fit at rho = 2, last time
        rho = last["rho"].values[(last.values > 0) & (last["rho"].values >= 1)]
        curves.append(plot.power_law_guide(rho, -0.5, (2.0, anchor),
                                           f"slope -1/2; fit at t = {times[-1]:g}: {ex.format_fit(exponent, error)}"))
        z = np.concatenate([curve.x for curve in collapsed])
        inset_guide = plot.power_law_guide(z[z > 0], -0.5, (2.0 * times[-1] ** (-2 / 3), anchor * times[-1] ** (4 / 3)))
        label = "0pmass2" if gas == "sticky" else "pd"
        figure = plot.scaling_figure(
            curves, collapsed + [inset_guide], xlabel=r"$\rho$", ylabel=r"$P(\rho,t)$",
            inset_xlabel=r"$\rho/t^{2/3}$", inset_ylabel=r"$t^{4/3}P(\rho,t)$", inset_position="lower left",
            title=f"pmass ({label}): {ex.describe_gas(gas_config)}",
            note=ex.run_note(gas_config, "L = 20000" + (", delta = 0.001, t = 200-1600" if gas == "granular" else "")),
        )
        written.append(ex.write(mean[["P_rho", "P_rho_stderr", "P_rho_overflow"]], output_dir, f"pmass_{gas}.nc",
                                P_rho_exponent=exponent, P_rho_exponent_stderr=error, expected_exponent=-0.5,
                                fit_window="2 <= rho <= max(0.3 t^(2/3), 5) at the last time"))
        written.append(plot.save(figure, output_dir / f"pmass_{gas}.png"))
    return written
