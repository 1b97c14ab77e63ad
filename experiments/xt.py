"""Space-time density of the granular gas (sigma inf) in three regimes: t << t_c, t_c < t < t_1, t >> t_1."""

from __future__ import annotations

import math

import numpy as np

from granjax import plot, study

NAME = "xt"
ORDER = 1

# window starts scale as 1 / delta: the paper's (0, 600, 8000) at delta 0.004 (t_1 ~ 1500);
# tiny keeps t delta with delta 0.1.
TINY = dict(length=200, realizations=1, delta=0.1, r0=0.5, sigma=math.inf, starts=(0.0, 24.0, 320.0),
            duration=7.0, step=1.0, window=100, seed=0)
# quick: the paper's parameters and windows on a 5x smaller ring (~1e8 collisions in all)
QUICK = dict(length=4000, realizations=1, delta=0.004, r0=0.5, sigma=math.inf, starts=(0.0, 600.0, 8000.0),
             duration=7.0, step=0.25, window=400, seed=0)
FULL = dict(length=study.PAPER_LENGTH, realizations=1, delta=0.004, r0=0.5, sigma=math.inf,
            starts=(0.0, 600.0, 8000.0), duration=7.0, step=0.1, window=500, seed=0)

expected_cost = (
    "one realization, N = 20000, sigma inf, delta 0.004 to t = 8007: ~1.7e8 collisions (counted with a sequential C heap code), "
    "~20 s at 1e7 collisions/s (~1.5 min on the pure-JAX engine)"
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
    return [path, plot.save(figure, output_dir / "xt.png")]


def densest_window(counts: np.ndarray, window: int) -> int:
    """First box of the ``window`` consecutive boxes (circularly) holding the most particles."""
    prefix = np.concatenate([[0], np.cumsum(np.concatenate([counts, counts[:window]]))])
    return int(np.argmax(prefix[window:window + len(counts)] - prefix[:len(counts)]))
