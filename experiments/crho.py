"""C_rhorho(x, t) of the sticky gas (0crho_inset) and the granular gas (crho_inset); collapse in x / L(t), linear at small x / L (Porod)."""

from __future__ import annotations

import numpy as np

from granjax import plot, theory
from granjax.paper import analysis, study

NAME = "crho"
ORDER = 8
TINY, QUICK, FULL = study.COMPARISON["tiny"], study.COMPARISON["quick"], study.COMPARISON["full"]
expected_cost = study.COMPARISON_COST
MAX_SCALED = 3.0  # the collapse is drawn for x / L <= 3
CUSP_WINDOW = (0.1, 2.0)  # x / L, all output times pooled
WINDOW_VARIANTS = ((0.05, 2.0), (0.2, 2.0), (0.1, 1.0), (0.1, 3.0))
"""Other cusp windows, whose spread is the systematic error of theta."""


def collapse(x, c, t, length):
    return theory.density_correlation_collapse(x, c, length)


def pooled_collapse(mean):
    """The collapsed, log-binned C_rhorho(x / L) of every output time of ``mean`` (x / L
    <= :data:`MAX_SCALED`), pooled; and the curves and their collapse."""
    length = mean["coarsening_length"].values
    curves, collapsed = study.time_curves(mean, "C_rhorho", "x", collapse, maximum=MAX_SCALED * length,
                                          log_binned=True)
    return (np.concatenate([c.x for c in collapsed]), np.concatenate([c.y for c in collapsed])), curves, collapsed


def paper_theta(mean, window=CUSP_WINDOW) -> float:
    """The paper's theta from the pooled collapse of ``mean`` on ``window`` (x / L)."""
    return analysis.correlation_theta(*pooled_collapse(mean)[0], *window)


def run(config: dict, output_dir) -> list:
    written = []
    raws = [raw for raw, _ in study.comparison_runs(config, output_dir)]
    for gas, (mean, gas_config), raw in zip(("sticky", "granular"), study.comparison_ensembles(config, output_dir),
                                            raws):
        pooled, curves, collapsed = pooled_collapse(mean)
        theta = analysis.cusp_exponent(*pooled, *CUSP_WINDOW)
        porod_theta = analysis.correlation_theta(*pooled, *CUSP_WINDOW)
        fields = mean[["C_rhorho", "coarsening_length"]]
        _, porod_theta_error = analysis.jackknife(
            lambda c, lengths: paper_theta(fields.copy(data={"C_rhorho": c, "coarsening_length": lengths})),
            raw["C_rhorho"].values, raw["coarsening_length"].values)
        systematic = analysis.half_spread([porod_theta, *(analysis.correlation_theta(*pooled, *w)
                                                          for w in WINDOW_VARIANTS)])
        collapsed.append(plot.Curve(np.array([0, MAX_SCALED]), np.array([1, 1]), r"$\langle\rho\rangle^2 = 1$",
                                    style=plot.GUIDE_STYLE))
        label = "0crho_inset" if gas == "sticky" else "crho_inset"
        figure = plot.scaling_figure(
            curves, collapsed, xlabel="x (boxes)", ylabel=r"$C_{\rho\rho}(x,t)$, x >= 1",
            inset_xlabel=r"$x/\mathcal{L}(t)$", inset_ylabel=r"$C_{\rho\rho}$", scale=("log", "linear"),
            inset_scale=("linear", "linear"), inset_position="upper right", legend_position="lower right",
            title=f"crho ({label}): {study.describe_gas(gas_config)}\n"
                  f"f3(z) = a + b z^theta on {CUSP_WINDOW[0]:g} <= z <= {CUSP_WINDOW[1]:g}: theta = "
                  f"{analysis.format_fit(theta)} (Porod, linear: 1); paper's theta "
                  f"{analysis.format_fit(porod_theta, porod_theta_error)} ± {systematic:.2f} (sys) "
                  "(Porod: 2)",
            note=study.run_note(gas_config, "L = 20000" + (", delta = 0.001, t = 200-1600" if gas == "granular" else "")),
        )
        written.append(study.write(mean[["C_rhorho", "C_rhorho_stderr", "coarsening_length"]], output_dir,
                                f"crho_{gas}.nc", cusp_theta=theta, expected_theta=1.0, theta=porod_theta,
                                theta_stderr=porod_theta_error, theta_systematic=systematic,
                                theta_window_variants="; ".join(f"{lo:g} <= x/L <= {hi:g}" for lo, hi in WINDOW_VARIANTS),
                                expected_porod_theta=2.0,
                                theta_definition="the paper's theta (S ~ k^-theta): f3 = a + b z^(theta - 1) on the "
                                                 "cusp window, theta - 1 in -0.95..1.5 (admits a divergence)",
                                cusp_fit="C = a + b (x/L)^theta on 0.1 <= x/L <= 2, log-binned, times pooled",
                                coarsening_length_definition="M / number of occupied runs"))
        written.append(plot.save(figure, output_dir / f"crho_{gas}.png"))
    return written
