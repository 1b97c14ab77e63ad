"""Late times t >> t_1 (Shinde, Das & Rajesh, PRL 2007): O and E become power laws (exponent ~2.2) and the Porod law fails (theta ~ 0.8)."""

from __future__ import annotations

import math

import numpy as np

from granjax import experiments as ex
from granjax import plot, theory

NAME = "latetime"
ORDER = 12

# The paper's late-time example (Fig. xt (C)): sigma inf, delta 0.004, t ~ 8000 = 32 / delta, t_1 ~ 1500.
TINY = dict(length=200, realizations=2, times=(80.0, 160.0), delta=0.2, r0=0.5, sigma=math.inf, seed=3)
QUICK = dict(length=2000, realizations=4, times=(200.0, 400.0, 800.0), delta=0.04, r0=0.5, sigma=math.inf, seed=3)
FULL = dict(length=ex.PAPER_LENGTH, realizations=20, times=(2000.0, 4000.0, 8000.0), delta=0.004, r0=0.5,
            sigma=math.inf, seed=3)

expected_cost = (
    "N = 20000, sigma inf, delta 0.004 to t = 8000: ~1.7e8 collisions per realization (DESIGN 3.2); "
    "20 realizations ~3.3e9 collisions, ~6 min at 1e7 collisions/s"
)
INTERVAL_FIT = (2.0, 0.2)  # x from 2 boxes to 0.2 L_ring
TAIL_FIT = (3.0, 30.0)  # k L


def collapse(k, s, t, length):
    return theory.structure_factor_collapse(k, s, length)


def run(config: dict, output_dir) -> list:
    model = ex.granular_gas(config["r0"], config["delta"], config["sigma"])
    mean = ex.cached_ensemble(output_dir, f"latetime_{config['mode']}_run", model, config, config["times"])
    hi = INTERVAL_FIT[1] * config["length"]
    curves, fits = [], {}
    for variable, dash in (("E", "-"), ("O", "--")):
        binned, _ = ex.time_curves(mean, variable, "run_length", log_binned=True)
        last = mean[variable].isel(time=-1)
        fits[variable] = ex.fit_power_law(last["run_length"].values, last.values, INTERVAL_FIT[0], hi)
        for index, curve in enumerate(binned):
            label = f"{variable}, {curve.label}" + (
                f"; fit {ex.format_fit(*fits[variable][:2])}" if index == len(binned) - 1 else "")
            curves.append(plot.Curve(curve.x, curve.y, label, style=dict(color=f"C{index}", linestyle=dash)))
    e_exponent, _, e_amplitude = fits["E"]
    curves.append(plot.power_law_guide([INTERVAL_FIT[0], hi], -2.2,
                                       (INTERVAL_FIT[0], e_amplitude * INTERVAL_FIT[0] ** e_exponent),
                                       "slope -2.2 (PRL 2007)"))
    _, collapsed = ex.time_curves(mean, "S_rhorho", "k", collapse, minimum=1e-12, maximum=1.0, log_binned=True)
    exponent, error, amplitude = ex.fit_power_law(np.concatenate([c.x for c in collapsed]),
                                                  np.concatenate([c.y for c in collapsed]), *TAIL_FIT)
    theta = -exponent - 1
    anchor = (TAIL_FIT[0], amplitude * TAIL_FIT[0] ** exponent)
    collapsed.append(plot.power_law_guide(TAIL_FIT, exponent, anchor,
                                          f"fit {ex.format_fit(exponent, error)}: theta = {theta:.2f}"))
    collapsed.append(plot.power_law_guide(TAIL_FIT, -2.0, anchor, "Porod -2", dict(plot.GUIDE_STYLE, color="grey")))
    thetas = [ex.cusp_exponent(mean["x"].values, mean["C_rhorho"].sel(time=t).values, 0.5 * length)
              for t, length in zip(mean["time"].values, mean["coarsening_length"].values)]
    figure = plot.scaling_figure(
        curves, collapsed, xlabel="x (boxes)", ylabel="E(x,t) (solid), O(x,t) (dashed)",
        inset_xlabel=r"$k\mathcal{L}$", inset_ylabel=r"$S_{\rho\rho}/\mathcal{L}$", inset_position="upper right",
        title=f"latetime: {ex.describe_gas(config)}, t delta = {times_delta(config)}\n"
              f"E ~ x^{ex.format_fit(*fits['E'][:2])}, O ~ x^{ex.format_fit(*fits['O'][:2])} (PRL: -2.2); "
              f"S tail theta = {theta:.2f} (PRL: 0.8, Porod: 1)",
        note=ex.run_note(config, "L = 20000, delta = 0.004, t up to 8000 (quick: delta 0.04, t up to 800)"),
    )
    data = ex.write(mean, output_dir, "latetime.nc", E_exponent=fits["E"][0], E_exponent_stderr=fits["E"][1],
                    O_exponent=fits["O"][0], O_exponent_stderr=fits["O"][1], expected_interval_exponent=-2.2,
                    S_rhorho_exponent=exponent, S_rhorho_exponent_stderr=error, theta_from_S=theta,
                    cusp_theta=np.asarray(thetas), expected_theta=0.8,
                    fit_windows="E, O: 2 <= x <= 0.2 L_ring at the last time; S: 3 <= kL <= 30, times pooled")
    return [data, plot.save(figure, output_dir / "latetime.png")]


def times_delta(config: dict) -> str:
    return ", ".join(f"{t * config['delta']:g}" for t in config["times"])
