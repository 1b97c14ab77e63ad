"""S_rhorho(k, t) (transform of 1 - C_rhorho) of the sticky gas (0dcorr0G) and the granular gas (dcorr); collapse S / L vs k L, slope -2 (Porod)."""

from __future__ import annotations

import numpy as np

from granjax import plot, theory
from granjax.paper import analysis, study

NAME = "dcorr"
ORDER = 9
TINY, QUICK, FULL = study.COMPARISON["tiny"], study.COMPARISON["quick"], study.COMPARISON["full"]
expected_cost = study.COMPARISON_COST
# in k L, and k <= 1 (a box): the tail where S/L stays above its noise; at the paper's size (sticky R = 50,
# granular R = 20) S/L falls from ~0.3 at k L = 1.5 to ~0.01 at k L = 5, the level of its scatter beyond
FIT_WINDOW = (1.0, 5.0)
WINDOW_VARIANTS = ((1.0, 3.0), (1.5, 5.0), (1.0, 8.0), (2.0, 8.0))
"""Other k L windows, whose spread is the systematic error of theta."""
# S_rhorho is the transform of rho_mean^2 - C' (C' = C_rhorho with C'(0) = 2 C(1) - C(2)), as the paper
# defines it; its negative is the connected structure factor (the transform of C' - rho_mean^2). theta is
# fitted on whichever of the two is positive in the window, per realization ensemble (jackknife errors).


def collapse(k, s, t, length):
    return theory.structure_factor_collapse(k, s, length)


def tail_theta(raw, sign: float):
    """theta of sign * S_rhorho with all output times pooled, its jackknife error, and half
    its spread over :data:`WINDOW_VARIANTS` (the systematic error)."""
    k = raw["k"].values
    keep = (k > 0) & (k <= 1.0)

    def estimate(s, lengths, window=FIT_WINDOW):
        return analysis.scaled_tail_theta(k[keep], sign * s[:, keep], lengths, window)

    samples = raw["S_rhorho"].values, raw["coarsening_length"].values
    theta, error = analysis.jackknife(estimate, *samples)
    means = [sample.mean(axis=0) for sample in samples]
    return theta, error, analysis.half_spread([theta, *(estimate(*means, window) for window in WINDOW_VARIANTS)])


def run(config: dict, output_dir) -> list:
    written = []
    raws = [raw for raw, _ in study.comparison_runs(config, output_dir)]
    for gas, (mean, gas_config), raw in zip(("sticky", "granular"), study.comparison_ensembles(config, output_dir),
                                            raws):
        theta_paper, theta_paper_error, theta_paper_systematic = tail_theta(raw, 1.0)
        theta_connected, theta_connected_error, theta_connected_systematic = tail_theta(raw, -1.0)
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
                  f"(Porod: -2); theta = {analysis.format_fit(theta_paper, theta_paper_error)} (jackknife)",
            note=study.run_note(gas_config, "L = 20000" + (", delta = 0.001, t = 200-1600" if gas == "granular" else "")),
        )
        written.append(study.write(mean[["S_rhorho", "S_rhorho_stderr", "S_rhorho_raw", "coarsening_length"]],
                                output_dir, f"dcorr_{gas}.nc", S_rhorho_exponent=exponent,
                                S_rhorho_exponent_stderr=error, expected_exponent=-2.0,
                                theta=theta_paper, theta_stderr=theta_paper_error,
                                theta_systematic=theta_paper_systematic, theta_connected=theta_connected,
                                theta_connected_stderr=theta_connected_error,
                                theta_connected_systematic=theta_connected_systematic, expected_theta=2.0,
                                theta_window_variants="; ".join(f"{lo:g} <= k L <= {hi:g}"
                                                                for lo, hi in WINDOW_VARIANTS),
                                theta_definition="S/L ~ (kL)^-theta on the window, output times pooled, log-binned "
                                                 "in kL; theta: S_rhorho as defined (rho_mean^2 - C'); "
                                                 "theta_connected: -S_rhorho (C' - rho_mean^2); errors: "
                                                 "delete-one jackknife over realizations",
                                fit_window=f"{FIT_WINDOW[0]:g} <= k L <= {FIT_WINDOW[1]:g}, k <= 1, all output times "
                                           "pooled, log-binned"))
        written.append(plot.save(figure, output_dir / f"dcorr_{gas}.png"))
    return written
