"""O(x, t), the occupied-run distribution, lin-log: exponential with a width nearly constant in time; sticky gas (main) and granular gas (inset) (0opgp)."""

from __future__ import annotations

import numpy as np

from granjax import plot
from granjax.paper import analysis, study

NAME = "opgp"
ORDER = 7
TINY, QUICK, FULL = study.COMPARISON["tiny"], study.COMPARISON["quick"], study.COMPARISON["full"]
expected_cost = study.COMPARISON_COST


FIT_TO = 12.0
"""O(x) = a exp(-x / width) is fitted on 1 <= x <= 12 boxes."""
FIT_TO_VARIANTS = (6.0, 8.0, 20.0)
"""Other ends of the fit: the widths at each are stored beside the standard ones."""


def widths(curves, fit_to: float = FIT_TO) -> list:
    """(width, its fit error) of O(x) = a exp(-x / width) on 1 <= x <= ``fit_to`` per curve."""
    found = []
    for curve in curves:
        _, _, rate, rate_error = analysis.fit_exponential(curve.x, curve.y, 1.0, fit_to)
        found.append((1 / rate, rate_error / rate**2))
    return found


def run(config: dict, output_dir) -> list:
    (sticky, sticky_config), (granular, granular_config) = study.comparison_ensembles(config, output_dir)
    panels, written = {}, []
    for gas, mean in (("sticky", sticky), ("granular", granular)):
        curves, _ = study.time_curves(mean, "O", "run_length", maximum=max(FIT_TO_VARIANTS))
        found = widths(curves)
        variants = {f"exponential_width_to_{fit_to:g}": np.array([w for w, _ in widths(curves, fit_to)])
                    for fit_to in FIT_TO_VARIANTS}
        curves = [plot.Curve(c.x[c.x <= FIT_TO], c.y[c.x <= FIT_TO], c.label) for c in curves]
        panels[gas] = [plot.Curve(c.x, c.y, f"{c.label}: width {analysis.format_fit(*w)}") for c, w in zip(curves, found)]
        written.append(study.write(mean[["O", "O_stderr", "O_runs"]], output_dir, f"opgp_{gas}.nc",
                                exponential_width=np.array([w[0] for w in found]),
                                exponential_width_stderr=np.array([w[1] for w in found]), **variants,
                                fit=f"O(x) = a exp(-x / width) on 1 <= x <= {FIT_TO:g}",
                                fit_variants=", ".join(f"1 <= x <= {fit_to:g}" for fit_to in FIT_TO_VARIANTS)))
    figure = plot.scaling_figure(
        panels["sticky"], panels["granular"], xlabel="x (boxes)", ylabel="O(x,t) (sticky)",
        inset_xlabel="x", inset_ylabel="O(x,t) (granular)", scale=("linear", "log"), inset_scale=("linear", "log"),
        legend_position="lower left",
        title=f"opgp (0opgp): sticky gas; inset {study.describe_gas(granular_config)}",
        note=study.run_note(sticky_config) + " | granular: " + study.run_note(granular_config, "delta 0.001, t = 200-1600"),
    )
    return written + [plot.save(figure, output_dir / "opgp.png")]
