"""Space-time density of the granular gas (sigma inf) in three regimes: t << t_c, t_c < t < t_1, t >> t_1."""

from __future__ import annotations

import math

import numpy as np

from granjax import plot
from granjax.paper import analysis, study

NAME = "xt"
ORDER = 1

# window starts scale as 1 / delta: the paper's (0, 600, 8000) at delta 0.004 (t_1 ~ 1500);
# tiny keeps t delta with delta 0.1.
# crossover: <rho^2>(t) of this gas against the sticky gas from the same initial states, for the caption's
# t_1 ~ 1500 (t_1 at every threshold of analysis.CROSSOVER_THRESHOLDS: the paper does not define t_1).
TINY = dict(length=200, realizations=1, delta=0.1, r0=0.5, sigma=math.inf, starts=(0.0, 24.0, 320.0),
            duration=7.0, step=1.0, window=100, seed=0,
            crossover=dict(length=200, realizations=3, times=tuple(np.geomspace(1, 400, 10)), seed=5))
# quick: the paper's parameters and windows on a 5x smaller ring (~1e8 collisions in all)
QUICK = dict(length=4000, realizations=1, delta=0.004, r0=0.5, sigma=math.inf, starts=(0.0, 600.0, 8000.0),
             duration=7.0, step=0.25, window=400, seed=0,
             crossover=dict(length=4000, realizations=4, times=tuple(np.geomspace(10, 1e4, 19)), seed=5))
FULL = dict(length=study.PAPER_LENGTH, realizations=1, delta=0.004, r0=0.5, sigma=math.inf,
            starts=(0.0, 600.0, 8000.0), duration=7.0, step=0.1, window=500, seed=0,
            crossover=dict(length=study.PAPER_LENGTH, realizations=10, times=tuple(np.geomspace(10, 1e4, 25)),
                           seed=5))
expected_cost = (
    "one realization, N = 20000, sigma inf, delta 0.004 to t = 8007: ~1.7e8 collisions (counted with a "
    "sequential C heap code), and 10 realizations to t = 1e4 for t_1 (~2e9): ~3 min at 1e7 collisions/s"
)


def run(config: dict, output_dir) -> list:
    frames = [np.arange(start, start + config["duration"] + 1e-9, config["step"]) for start in config["starts"]]
    times = np.concatenate(frames)
    model = study.granular_gas(config["r0"], config["delta"], config["sigma"])
    data = study.ensemble(model, config, times, observables=("rho2",), save_state=True)
    window, length = config["window"], config["length"]
    positions = data["position"].isel(realization=0).values  # (time, particle), box length 1
    counts = np.stack([np.bincount(np.floor(row).astype(int) % length, minlength=length) for row in positions])
    labels = ("(A) t << t_c", "(B) t_c < t < t_1", "(C) t >> t_1")
    panels, rows, first_boxes, first = [], [], [], 0
    for label, frame in zip(labels, frames):
        block = counts[first:first + len(frame)]
        start = densest_window(block[0], window)
        boxes = start + np.arange(window)
        rows.append(block[:, boxes % length])
        first_boxes.append(np.full(len(frame), start))
        panels.append((f"{label}: t = {frame[0]:g}-{frame[-1]:g}, boxes {start}-{start + window - 1} (mod L)",
                       boxes, frame, rows[-1]))
        first += len(frame)
    figure = plot.spacetime_figure(panels, note=study.run_note(
        config, "L = 20000, delta = 0.004, t = 0-7, 600-607, 8000-8007 (window starts scale as 1/delta)"))
    figure.suptitle(f"xt: granular gas, r0 = {config['r0']:g}, delta = {config['delta']:g}, sigma = inf; "
                    f"per panel the densest {window} boxes", fontsize=9)
    data = data.assign(box_density=(("time", "box"), np.concatenate(rows)),
                       window_first_box=("time", np.concatenate(first_boxes)))
    data["box_density"].attrs.update(long_name="particles per box in the panel's window", units="1")
    data["window_first_box"].attrs.update(long_name="first box of the window shown (box index mod L)",
                                          units="box")
    path = study.write(data, output_dir, "xt.nc", window_starts=np.asarray(config["starts"]), window_boxes=window)
    return [path, plot.save(figure, output_dir / "xt.png"), *crossover(config, output_dir)]


def crossover(config: dict, output_dir) -> list:
    """<rho^2> of this gas against the sticky gas from the same initial states."""
    run_config = {**config["crossover"], "mode": config["mode"]}
    cases = {"sticky": study.sticky_gas(),
             "granular": study.granular_gas(config["r0"], config["delta"], config["sigma"])}
    stacked = study.run_cases(cases, run_config, run_config["times"], observables=("rho2",), output_dir=output_dir)
    return crossover_analysis(stacked, config, output_dir)


def crossover_analysis(stacked, config: dict, output_dir) -> list:
    """t_1 at each threshold of <rho^2> / <rho^2>_sticky, with its error bar, of a run of
    :func:`crossover` (or of its published dataset); writes xt_crossover.nc and its figure."""
    run_config = {**config["crossover"], "mode": config["mode"]}
    stacked = analysis.with_crossover_times(stacked)
    times = stacked["time"].values
    thresholds = stacked["threshold"].values
    ratio = stacked["rho2"].sel(case="granular").values / stacked["rho2"].sel(case="sticky").values
    curves = [plot.Curve(times, ratio, "granular / sticky <rho^2>")]
    granular = stacked.sel(case="granular")
    for index, threshold in enumerate(thresholds):
        row = granular.sel(threshold=threshold)
        curves.append(plot.Curve(np.array([times[0], times[-1]]), np.array([threshold, threshold]),
                                 f"{threshold:g}: t_1 = {analysis.format_fit(float(row.t1), float(row.t1_stderr))} "
                                 f"({int(row.t1_crossed)}/{stacked.sizes['realization']} cross)",
                                 style=dict(color=f"C{index + 1}", linestyle=":", marker="none")))
    figure = plot.scaling_figure(
        curves, xlabel="t", ylabel=r"$\langle\rho^2\rangle / \langle\rho^2\rangle_{sticky}$", scale=("log", "linear"),
        legend_position="lower left",
        title=f"xt crossover: r0 = {config['r0']:g}, delta = {config['delta']:g}, sigma = inf; "
              "paper (Fig. 1): t_1 ~ 1500",
        note=study.run_note(run_config, "L = 20000"))
    data = study.write(stacked, output_dir, "xt_crossover.nc", thresholds=thresholds,
                       t1=granular["t1"].values, t1_stderr=granular["t1_stderr"].values,
                       t1_crossed=granular["t1_crossed"].values, paper_t1=1500.0,
                       t1_definition=analysis.CROSSOVER_DEFINITION)
    return [data, plot.save(figure, output_dir / "xt_crossover.png")]


ANALYSES = {"xt_crossover.nc": crossover_analysis}


def densest_window(counts: np.ndarray, window: int) -> int:
    """First box of the ``window`` consecutive boxes (circularly) holding the most particles."""
    prefix = np.concatenate([[0], np.cumsum(np.concatenate([counts, counts[:window]]))])
    return int(np.argmax(prefix[window:window + len(counts)] - prefix[:len(counts)]))
