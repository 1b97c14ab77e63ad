"""Figures: the paper's "curves with a scaling-collapse inset" layout, the
space-time density plot, and a quick look at any :func:`granjax.simulate.simulate`
dataset. Uses matplotlib's object API only (no pyplot state), so it works
with any backend and in threads.
"""

from __future__ import annotations

import dataclasses
import textwrap
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from .ensemble import log_bin
from .errors import InputError

GUIDE_STYLE = dict(color="black", linestyle="--", linewidth=1.0, marker="none")
NOTE_STYLE = dict(fontsize=7, color="firebrick", style="italic")


@dataclasses.dataclass(frozen=True)
class Curve:
    """One line of a figure. Curves without a colour take ``C<index>`` of their
    panel, so the same index has the same colour in the main panel and the inset."""

    x: np.ndarray
    y: np.ndarray
    label: str = ""
    error: np.ndarray | None = None
    style: Mapping = dataclasses.field(default_factory=dict)


def power_law_guide(x, exponent: float, through: tuple[float, float], label: str | None = None,
                    style: Mapping = GUIDE_STYLE) -> Curve:
    """The line ``y = y0 (x / x0)^exponent`` through ``through = (x0, y0)`` over the
    range of the positive ``x`` (no line if there is none)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x) & (x > 0)]
    x = np.geomspace(x.min(), x.max(), 50) if x.size else x
    x0, y0 = through
    return Curve(x, y0 * (x / x0) ** exponent, label if label is not None else f"slope {exponent:g}", style=style)


def function_guide(x, function: Callable[[np.ndarray], np.ndarray], label: str, style: Mapping | None = None) -> Curve:
    """A reference function drawn as a guide over the range of ``x`` (e.g. the
    paper's fit 3.0 exp(-1.25 z)); a solid black line unless ``style`` is given."""
    x = np.linspace(np.min(x), np.max(x), 200)
    return Curve(x, function(x), label, style=style or dict(color="black", linewidth=1.2, marker="none"))


def scaling_figure(
    curves: Sequence[Curve],
    collapsed: Sequence[Curve] = (),
    *,
    xlabel: str,
    ylabel: str,
    inset_xlabel: str = "",
    inset_ylabel: str = "",
    scale: tuple[str, str] = ("log", "log"),
    inset_scale: tuple[str, str] = ("log", "log"),
    inset_position: str = "upper right",
    legend_position: str = "best",
    title: str = "",
    note: str = "",
) -> Figure:
    """Main panel of ``curves``; when ``collapsed`` is given, an inset with them
    (the scaling collapse); ``note`` (e.g. "QUICK run ...") under the axes."""
    figure = Figure(figsize=(6.4, 4.8), layout="constrained")
    axes = figure.add_subplot()
    draw(axes, curves, scale, legend_position=legend_position)
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    if title:
        axes.set_title(title, fontsize=10)
    if collapsed:
        inset = axes.inset_axes(_INSET_BOUNDS[inset_position])
        draw(inset, collapsed, inset_scale, legend_size=6)
        inset.set_xlabel(inset_xlabel, fontsize=8)
        inset.set_ylabel(inset_ylabel, fontsize=8)
        inset.tick_params(labelsize=7)
    add_note(figure, note)
    return figure


_INSET_BOUNDS = {
    "upper right": (0.60, 0.56, 0.37, 0.40),
    "lower right": (0.60, 0.12, 0.37, 0.40),
    "upper left": (0.12, 0.56, 0.37, 0.40),
    "lower left": (0.12, 0.12, 0.37, 0.40),
}


def add_note(figure: Figure, note: str, width: int = 110) -> None:
    """Put ``note`` (what kind of run this is) under the axes, wrapped; the
    constrained layout makes room for it."""
    if note:
        figure.supxlabel(textwrap.fill(note, width), **NOTE_STYLE)


def draw(axes, curves: Sequence[Curve], scale=("log", "log"), legend_size: float = 8,
         legend_position: str = "best") -> None:
    """Draw ``curves`` on ``axes``; values a log axis cannot show are left out."""
    axes.set_xscale(scale[0])
    axes.set_yscale(scale[1])
    for axis, kind in zip((axes.xaxis, axes.yaxis), scale):
        if kind == "log":
            axis.set_minor_formatter(NullFormatter())
    for index, curve in enumerate(curves):
        x, y = np.asarray(curve.x, float), np.asarray(curve.y, float)
        keep = _visible(x, y, scale)
        style = {"color": f"C{index % 10}", "marker": ".", "markersize": 3, "linewidth": 1.0, **curve.style}
        if curve.error is not None and scale[1] == "linear":
            axes.errorbar(x[keep], y[keep], yerr=np.asarray(curve.error, float)[keep], label=curve.label or None,
                          **style)
        else:
            axes.plot(x[keep], y[keep], label=curve.label or None, **style)
    if any(curve.label for curve in curves):
        axes.legend(fontsize=legend_size, frameon=False, loc=legend_position)


def draw_local_slopes(axes, local, color: str, label: str, dashed: bool = False) -> None:
    """The local slopes of a flat-range fit (``local``: midpoints ``slope_x``, ``slope``,
    and its range ``lo``, ``hi``) against x, the fitted range drawn thick (nothing where
    it has no slopes)."""
    if not local.slope.size:
        return
    style = dict(color=color, linestyle="--" if dashed else "-")
    axes.plot(local.slope_x, local.slope, linewidth=0.8, label=label, **style)
    inside = (local.slope_x >= local.lo) & (local.slope_x <= local.hi)
    axes.plot(local.slope_x[inside], local.slope[inside], linewidth=2.5, **style)


def _visible(x, y, scale) -> np.ndarray:
    """Mask of the points a (log) axis can show."""
    keep = np.isfinite(x) & np.isfinite(y)
    if scale[0] == "log":
        keep &= x > 0
    if scale[1] == "log":
        keep &= y > 0
    return keep


def spacetime_figure(panels: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray]], note: str = "") -> Figure:
    """Space-time density panels ``(title, box_positions, times, density[time, box])``,
    darker for denser (the paper's Fig. 1)."""
    figure = Figure(figsize=(6.4, 2.2 * len(panels) + 0.4), layout="constrained")
    for index, (title, positions, times, density) in enumerate(panels, start=1):
        axes = figure.add_subplot(len(panels), 1, index)
        image = axes.pcolormesh(positions, times, density, cmap="Greys", shading="nearest",
                                vmin=0, vmax=max(float(np.percentile(density, 99.5)), 1.0))
        axes.set_title(title, fontsize=9)
        axes.set_ylabel("t")
        figure.colorbar(image, ax=axes, label=r"$\rho$", pad=0.01)
    axes.set_xlabel("x (box)")
    add_note(figure, note)
    return figure


def save(figure: Figure, path) -> Path:
    """Write ``figure`` as PNG (folders created) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    return path


# ---------------------------------------------------------------------------
# Quick look at a simulate dataset.

_QUICKLOOK_PANELS = (
    # variable, coordinate, x label, scales, log-binned in the coordinate
    ("rho2", "time", "t", ("log", "log"), False),
    ("kinetic_energy", "time", "t", ("log", "log"), False),
    ("P_rho", "rho", r"$\rho$", ("log", "log"), True),
    ("E", "run_length", "x (boxes)", ("log", "log"), True),
    ("O", "run_length", "x (boxes)", ("linear", "log"), False),
    ("C_rhorho", "x", "x (boxes), half ring", ("log", "linear"), True),
    ("S_rhorho", "k", "k", ("log", "log"), True),
    ("C_vv", "x", "x (boxes), half ring", ("log", "linear"), True),
)
_LEGEND_PANELS = ("rho2", "P_rho")


def quicklook(dataset, max_times: int = 5) -> Figure:
    """A panel per observable the dataset holds: time series against t, the
    others at up to ``max_times`` output times (log-binned where the panel is
    log in x; correlations on the half ring). Averages over ``realization``;
    a ``model`` dimension (as in the demo) is drawn as separate line styles."""
    if "realization" in dataset.dims:
        dataset = dataset.mean("realization")
    panels = [panel for panel in _QUICKLOOK_PANELS if panel[0] in dataset]
    if not panels:
        raise InputError("the dataset holds none of the observables granjax plots (rho2, P_rho, E, O, C_rhorho, "
                         "S_rhorho, C_vv, kinetic_energy); simulate with one of them")
    models = list(dataset["model"].values) if "model" in dataset.dims else [None]
    columns = min(len(panels), 3)
    rows = -(-len(panels) // columns)
    figure = Figure(figsize=(4.0 * columns, 3.2 * rows), layout="constrained")
    times = dataset["time"].values
    shown = np.unique(np.linspace(0, len(times) - 1, min(max_times, len(times))).round().astype(int))
    for index, (name, coordinate, xlabel, scale, binned) in enumerate(panels, start=1):
        axes = figure.add_subplot(rows, columns, index)
        curves = []
        for number, model in enumerate(models):
            data = dataset[name] if model is None else dataset[name].sel(model=model)
            dash = dict(linestyle=("-", "--", ":", "-.")[number % 4])
            prefix = "" if model is None else f"{model} "
            if coordinate == "time":
                curves.append(Curve(times, data.values, prefix.strip(), style={"color": f"C{number}", **dash}))
                continue
            x = data[coordinate].values.astype(float)
            keep = x <= x.max() / 2 if coordinate == "x" else np.ones(x.shape, bool)
            for color, t in enumerate(shown):
                y = data.isel(time=t).values[keep]
                points = log_bin(x[keep], y)[:2] if binned else (x[keep], y)
                curves.append(Curve(*points, f"{prefix}t = {times[t]:g}", style={"color": f"C{color}", **dash}))
        draw(axes, curves, scale, legend_size=6)
        if name not in _LEGEND_PANELS and axes.get_legend() is not None:
            axes.get_legend().remove()
        axes.set_xlabel(xlabel)
        axes.set_title(name, fontsize=9)
    title = ", ".join(f"{key} = {dataset.attrs[key]}" for key in ("model", "r0", "delta", "sigma", "length")
                      if key in dataset.attrs)
    if title:
        figure.suptitle(title, fontsize=9)
    return figure
