"""C_rhorho(x, t) of the sticky gas (0crho_inset) and the granular gas (crho_inset); collapse in x / L(t), linear at small x / L (Porod)."""

from __future__ import annotations

import numpy as np

from granjax import experiments as ex
from granjax import plot, theory

NAME = "crho"
ORDER = 8
TINY, QUICK, FULL = ex.COMPARISON["tiny"], ex.COMPARISON["quick"], ex.COMPARISON["full"]
expected_cost = ex.COMPARISON_COST
MAX_SCALED = 3.0  # the collapse is drawn for x / L <= 3


def collapse(x, c, t, length):
    return theory.density_correlation_collapse(x, c, length)


def run(config: dict, output_dir) -> list:
    written = []
    for gas, (mean, gas_config) in zip(("sticky", "granular"), ex.comparison_ensembles(config, output_dir)):
        times = mean["time"].values
        length = mean["coarsening_length"].values
        curves, collapsed = ex.time_curves(mean, "C_rhorho", "x", collapse, maximum=MAX_SCALED * length)
        thetas = np.array([ex.cusp_exponent(c.x, c.y, 0.5 * scale) for c, scale in zip(curves, length)])
        theta, spread = ex.mean_and_spread(thetas)
        collapsed.append(plot.Curve([0, MAX_SCALED], [1, 1], r"$\langle\rho\rangle^2 = 1$", style=plot.GUIDE_STYLE))
        label = "0crho_inset" if gas == "sticky" else "crho_inset"
        figure = plot.scaling_figure(
            curves, collapsed, xlabel="x (boxes)", ylabel=r"$C_{\rho\rho}(x,t)$, x >= 1",
            inset_xlabel=r"$x/\mathcal{L}(t)$", inset_ylabel=r"$C_{\rho\rho}$", scale=("log", "linear"),
            inset_scale=("linear", "linear"), inset_position="upper right",
            title=f"crho ({label}): {ex.describe_gas(gas_config)}\n"
                  f"cusp C = a + b x^theta on 1 <= x <= L/2: theta = {ex.format_fit(theta, spread)} (Porod: 1)",
            note=ex.run_note(gas_config, "L = 20000" + (", delta = 0.001, t = 200-1600" if gas == "granular" else "")),
        )
        written.append(ex.write(mean[["C_rhorho", "C_rhorho_stderr", "coarsening_length"]], output_dir,
                                f"crho_{gas}.nc", cusp_theta=thetas, cusp_theta_mean=theta,
                                cusp_theta_spread=spread, expected_theta=1.0,
                                coarsening_length_definition="M / number of occupied runs"))
        written.append(plot.save(figure, output_dir / f"crho_{gas}.png"))
    return written
