"""Space-time density of the granular gas (sigma inf) in three regimes: t << t_c, t_c < t < t_1, t >> t_1."""

from __future__ import annotations

import math

import numpy as np

from granjax import experiments as ex
from granjax import plot

NAME = "xt"
ORDER = 1

# window starts scale as 1 / delta: the paper's (0, 600, 8000) at delta 0.004 (t_1 ~ 1500);
# tiny keeps t delta with delta 0.1.
TINY = dict(length=200, realizations=1, delta=0.1, r0=0.5, sigma=math.inf, starts=(0.0, 24.0, 320.0),
            duration=7.0, step=1.0, window=100, seed=0)
# quick: the paper's parameters and windows on a 5x smaller ring (~1e8 collisions in all)
QUICK = dict(length=4000, realizations=1, delta=0.004, r0=0.5, sigma=math.inf, starts=(0.0, 600.0, 8000.0),
             duration=7.0, step=0.25, window=400, seed=0)
FULL = dict(length=ex.PAPER_LENGTH, realizations=1, delta=0.004, r0=0.5, sigma=math.inf,
            starts=(0.0, 600.0, 8000.0), duration=7.0, step=0.1, window=500, seed=0)

expected_cost = (
    "one realization, N = 20000, sigma inf, delta 0.004 to t = 8007: ~1.7e8 collisions (DESIGN 3.2), "
    "~20 s at 1e7 collisions/s (~1.5 min on the pure-JAX engine)"
)


def run(config: dict, output_dir) -> list:
    frames = [np.arange(start, start + config["duration"] + 1e-9, config["step"]) for start in config["starts"]]
    times = np.concatenate(frames)
    model = ex.granular_gas(config["r0"], config["delta"], config["sigma"])
    data = ex.ensemble(model, config, times, observables=("rho2",), save_state=True)
    window = config["window"]
    positions = data["position"].isel(realization=0).values  # (time, particle), box length 1
    density = np.stack([np.bincount(np.floor(row).astype(int) % config["length"], minlength=config["length"])
                        for row in positions])[:, :window]
    labels = ("(A) t << t_c", "(B) t_c < t < t_1", "(C) t >> t_1")
    panels, first = [], 0
    for label, frame in zip(labels, frames):
        panels.append((f"{label}: t = {frame[0]:g}-{frame[-1]:g}", np.arange(window), frame,
                       density[first:first + len(frame)]))
        first += len(frame)
    figure = plot.spacetime_figure(panels, note=ex.run_note(
        config, "L = 20000, delta = 0.004, t = 0-7, 600-607, 8000-8007 (window starts scale as 1/delta)"))
    figure.suptitle(f"xt: granular gas, r0 = {config['r0']:g}, delta = {config['delta']:g}, sigma = inf; "
                    f"first {window} boxes", fontsize=9)
    path = ex.write(data.assign(box_density=(("time", "box"), density)), output_dir, "xt.nc",
                    window_starts=np.asarray(config["starts"]), window_boxes=window)
    return [path, plot.save(figure, output_dir / "xt.png")]
