"""Late times t >> t_1 (Shinde, Das & Rajesh, PRL 2007): O and E become power laws (exponent ~2.2) and the Porod law fails (theta ~ 0.8)."""

from __future__ import annotations

import math

import numpy as np

from granjax import analysis, plot, study, theory

NAME = "latetime"
ORDER = 12

# The paper's late-time example (Fig. xt (C)): sigma inf, delta 0.004, t ~ 8000 = 32 / delta, t_1 ~ 1500.
TINY = dict(length=200, realizations=2, times=(80.0, 160.0), delta=0.2, r0=0.5, sigma=math.inf, seed=3)
# quick: the paper's parameters on a smaller ring, L = 8000 (~3e7 collisions per 4000 particles to t = 8000)
QUICK = dict(length=8000, realizations=4, times=(2000.0, 4000.0, 8000.0), delta=0.004, r0=0.5, sigma=math.inf,
             seed=3)
FULL = dict(length=study.PAPER_LENGTH, realizations=20, times=(2000.0, 4000.0, 8000.0), delta=0.004, r0=0.5,
            sigma=math.inf, seed=3)

expected_cost = (
    "N = 20000, sigma inf, delta 0.004 to t = 8000: ~1.7e8 collisions per realization (counted with a sequential C heap code); "
    "20 realizations ~3.3e9 collisions, ~6 min at 1e7 collisions/s"
)
INTERVAL_FIT_FROM = 2.0  # boxes; to the coarsening length at the last time, log-binned


def run(config: dict, output_dir) -> list:
    model = study.granular_gas(config["r0"], config["delta"], config["sigma"])
    mean = study.cached_ensemble(output_dir, f"latetime_{config['mode']}_run", model, config, config["times"])
    lengths = mean["coarsening_length"].values
    curves, fits = [], {}
    for variable, dash in (("E", "-"), ("O", "--")):
        binned, _ = study.time_curves(mean, variable, "run_length", log_binned=True)
        fits[variable] = analysis.fit_power_law(binned[-1].x, binned[-1].y, INTERVAL_FIT_FROM, lengths[-1])
        for index, curve in enumerate(binned):
            label = f"{variable}, {curve.label}" + (
                f"; fit {analysis.format_fit(*fits[variable][:2])}" if index == len(binned) - 1 else "")
            curves.append(plot.Curve(curve.x, curve.y, label, style=dict(color=f"C{index}", linestyle=dash)))
    e_exponent, _, e_amplitude = fits["E"]
    window = (INTERVAL_FIT_FROM, lengths[-1])
    curves.append(plot.power_law_guide(window, -2.2, (window[0], 2 * e_amplitude * window[0] ** e_exponent),
                                       "slope -2.2 (PRL 2007)"))
    # occupation correlation g(x) = P(x occupied | 0 occupied): bounded, unlike C_rhorho,
    # whose small-x peak from clusters spread over many boxes dominates at late times
    occupation = mean.assign(g=mean["C_nn"] / mean["C_nn"].sel(x=0))
    correlations, collapsed = study.time_curves(occupation, "g", "x", collapse, maximum=3 * lengths,
                                             log_binned=True)
    thetas = [analysis.cusp_exponent(curve.x, curve.y, 1.0, 0.5 * length) for curve, length in zip(correlations, lengths)]
    theta, spread = analysis.mean_and_spread(thetas)
    figure = plot.scaling_figure(
        curves, collapsed, xlabel="x (boxes)", ylabel="E(x,t) (solid), O(x,t) (dashed)",
        inset_xlabel=r"$x/\mathcal{L}$", inset_ylabel=r"$C_{nn}(x)/C_{nn}(0)$", inset_scale=("log", "log"),
        inset_position="upper right", legend_position="lower left",
        title=f"latetime: {study.describe_gas(config)}, t delta = {times_delta(config)}\n"
              f"E ~ x^{analysis.format_fit(*fits['E'][:2])}, O ~ x^{analysis.format_fit(*fits['O'][:2])} (PRL -2.2); "
              f"theta {analysis.format_fit(theta, spread)} (PRL 0.8)",
        note=study.run_note(config, "L = 20000, delta = 0.004, t up to 8000"),
    )
    data = study.write(mean, output_dir, "latetime.nc", E_exponent=fits["E"][0], E_exponent_stderr=fits["E"][1],
                    O_exponent=fits["O"][0], O_exponent_stderr=fits["O"][1], expected_interval_exponent=-2.2,
                    cusp_theta=np.asarray(thetas), cusp_theta_mean=theta, cusp_theta_spread=spread,
                    expected_theta=0.8,
                    fit_windows="E, O: 2 <= x <= L(t) at the last time, log-binned; theta: "
                                "C_nn(x)/C_nn(0) = a + b x^theta on 1 <= x <= L(t)/2, log-binned")
    return [data, plot.save(figure, output_dir / "latetime.png")]


def collapse(x, g, t, length):
    return theory.density_correlation_collapse(x, g, length)


def times_delta(config: dict) -> str:
    return ", ".join(f"{t * config['delta']:g}" for t in config["times"])
