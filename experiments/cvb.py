"""C_vv(x, t) of the sticky gas (0cvb_inset) and the granular gas (cvb_inset); collapse t^2 C_vv vs x / L, the paper's fit 3.0 exp(-1.25 x / L)."""

from __future__ import annotations

import numpy as np

from granjax import ensemble, plot, theory
from granjax.paper import analysis, study

NAME = "cvb"
ORDER = 10
TINY, QUICK, FULL = study.COMPARISON["tiny"], study.COMPARISON["quick"], study.COMPARISON["full"]
expected_cost = study.COMPARISON_COST
MAX_SCALED = 3.0
FIT_WINDOW = (0.1, 1.5)  # in x / L, at the last time
WINDOW_VARIANTS = ((0.1, 1.0), (0.2, 1.5), (0.1, 2.0), (0.3, 2.0))
"""Other x / L windows, whose spread is the systematic error of the amplitude and rate."""
LENGTHS = ("coarsening_length", "coarsening_length_empty", "coarsening_length_mass")
"""The coarsening lengths granjax measures; the figure scales with the first."""


def collapse(x, c_vv, t, length):
    return theory.velocity_correlation_collapse(x, c_vv, t, length)


def run(config: dict, output_dir) -> list:
    written = []
    for gas, (mean, gas_config) in zip(("sticky", "granular"), study.comparison_ensembles(config, output_dir)):
        times = mean["time"].values
        length = mean["coarsening_length"].values
        curves, collapsed = study.time_curves(mean, "C_vv", "x", collapse, minimum=1.0,
                                           maximum=MAX_SCALED * length, log_binned=True)
        a, a_error, b, b_error = analysis.fit_exponential(collapsed[-1].x, collapsed[-1].y, *FIT_WINDOW)
        variants = np.array([analysis.fit_exponential(collapsed[-1].x, collapsed[-1].y, *w) for w in WINDOW_VARIANTS])
        a_systematic, b_systematic = (analysis.half_spread(np.append(variants[:, i], v)) for i, v in ((0, a), (2, b)))
        fitted = f"fit (t = {times[-1]:g}): ({analysis.format_fit(a, a_error)}) exp(-({analysis.format_fit(b, b_error)}) x/L)"
        collapsed.append(plot.function_guide([0, MAX_SCALED], lambda z: a * np.exp(-b * z), fitted))
        if gas == "granular":
            collapsed.append(plot.function_guide([0, MAX_SCALED], theory.granular_velocity_correlation, "paper: 3.0 exp(-1.25 x/L)",
                                                 plot.GUIDE_STYLE))
        label = "0cvb_inset" if gas == "sticky" else "cvb_inset"
        figure = plot.scaling_figure(
            curves, collapsed, xlabel="x (boxes)", ylabel=r"$C_{vv}(x,t)$, x >= 1 (x = 0: the box variance)", inset_xlabel=r"$x/\mathcal{L}$",
            inset_ylabel=r"$t^2 C_{vv}$", scale=("linear", "linear"), inset_scale=("linear", "linear"), legend_position="center",
            title=f"cvb ({label}): {study.describe_gas(gas_config)}",
            note=study.run_note(gas_config, "L = 20000" + (", delta = 0.001, t = 200-1600" if gas == "granular" else "")),
        )
        per_length = {}
        for name in LENGTHS:
            scale = float(mean[name].isel(time=-1))
            values = mean["C_vv"].isel(time=-1)
            x = values["x"].values.astype(float)
            keep = (x >= 1) & (x <= MAX_SCALED * scale)
            binned = ensemble.log_bin(x[keep], values.values[keep])
            z, f4 = theory.velocity_correlation_collapse(binned.x, binned.y, float(times[-1]), scale)
            fit = analysis.fit_exponential(z, f4, *FIT_WINDOW)
            per_length.update({f"f4_amplitude_{name}": fit[0], f"f4_amplitude_stderr_{name}": fit[1],
                               f"f4_rate_{name}": fit[2], f"f4_rate_stderr_{name}": fit[3]})
        written.append(study.write(mean[["C_vv", "C_vv_stderr", *LENGTHS]], output_dir, f"cvb_{gas}.nc",
                                f4_amplitude=a, f4_amplitude_stderr=a_error, f4_rate=b, f4_rate_stderr=b_error,
                                f4_amplitude_systematic=a_systematic, f4_rate_systematic=b_systematic,
                                fit_window_variants="; ".join(f"{lo:g} <= x / L <= {hi:g}"
                                                              for lo, hi in WINDOW_VARIANTS),
                                **per_length, figure_coarsening_length="coarsening_length",
                                fit_window="0.1 <= x / L <= 1.5 at the last time, log-binned in x",
                                paper_granular_fit="3.0 exp(-1.25 x / L)"))
        written.append(plot.save(figure, output_dir / f"cvb_{gas}.png"))
    return written
