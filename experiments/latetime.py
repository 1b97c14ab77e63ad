"""Late times t >> t_1 (Shinde, Das & Rajesh, PRL 2007): O and E become power laws (exponent ~2.2) and the Porod law fails (theta ~ 0.8)."""

from __future__ import annotations

import math

import numpy as np

from granjax import ensemble, plot, theory
from granjax.paper import analysis, study

NAME = "latetime"
ORDER = 12

# The paper's late-time example (Fig. xt (C)): sigma inf, delta 0.004, t ~ 8000 = 32 / delta, t_1 ~ 1500,
# t_2 ~ delta^-3 ~ 1.6e7. ``large``: a 5x longer ring, where more clusters are left at late times.
TINY = dict(length=200, realizations=3, times=(80.0, 160.0), delta=0.2, r0=0.5, sigma=math.inf, seed=3,
            large=None)
QUICK = dict(length=8000, realizations=4, times=(2000.0, 4000.0, 8000.0), delta=0.004, r0=0.5, sigma=math.inf,
             seed=3, large=None)
FULL = dict(length=study.PAPER_LENGTH, realizations=20, times=(2000.0, 4000.0, 8000.0, 16000.0, 32000.0),
            delta=0.004, r0=0.5, sigma=math.inf, seed=3,
            large=dict(length=100_000, realizations=4, times=(8000.0, 16000.0, 32000.0), seed=4))

expected_cost = (
    "sigma inf, delta 0.004: N = 20000 to t = 32000, ~3.3e8 collisions per realization (1.66e8 to t = 8000, "
    "counted with a sequential C heap code; ~t^0.5 after), 20 realizations ~6.6e9; N = 1e5, 4 realizations "
    "~6.6e9: 355 s for both with the ghost engine (auto; 2 cores, 2026-12-18)"
)
INTERVAL_FIT_FROM = 2.0  # boxes; E and O are fitted on 2 <= x <= L(t), log-binned
CORRELATION_WINDOW = (1.0, 0.5)  # x from 1 box to 0.5 L(t)
TAIL_WINDOW = (30.0, 300.0)  # k L >> 1: wavelengths from L/5 to L/50, inside the spread clusters
LATE = 2.0  # t delta from which a time counts as t >> t_1 (t_1 delta ~ 1.2 at sigma = inf)


def run(config: dict, output_dir) -> list:
    written = []
    for label, run_config in runs(config):
        model = study.granular_gas(config["r0"], config["delta"], config["sigma"])
        raw = study.ensemble(model, run_config, run_config["times"], output_dir=output_dir)
        written += measure(raw, label, config, run_config, output_dir)
    return written


def runs(config: dict) -> list:
    """("latetime", the main run) and, with ``large``, ("latetime_large", the long ring)."""
    main = {key: config[key] for key in ("length", "realizations", "times", "seed", "mode")}
    found = [("latetime", main)]
    if config.get("large"):
        found.append(("latetime_large", {**config["large"], "mode": config["mode"]}))
    return found


def measure(raw, label: str, config: dict, run_config: dict, output_dir) -> list:
    """Exponents of E, O and theta (four estimators) at every output time, each
    with a jackknife error bar over realizations; the figures."""
    mean = ensemble.ensemble_mean(raw)
    times = mean["time"].values
    boxes = raw.sizes["x"]
    k = 2 * np.pi * np.arange(boxes // 2 + 1) / boxes
    x = np.arange(boxes, dtype=float)
    lengths_raw = raw["coarsening_length"].values  # (R, T)
    results = {}
    for index in range(times.size):
        def at(name):
            return raw[name].isel(time=index).values

        lengths = lengths_raw[:, index]
        fits = dict(
            E_exponent=(interval_exponent, at("E"), lengths),
            O_exponent=(interval_exponent, at("O"), lengths),
            theta_density=(density_theta, at("C_rhorho"), lengths),
            theta_occupation=(occupation_theta, at("C_nn"), lengths),
            theta_velocity=(velocity_theta, at("C_vv"), lengths),
            theta_occupation_correlation=(occupation_correlation_theta, at("C_nn"), lengths),
        )
        for name, (estimate, samples, length) in fits.items():
            value, error = analysis.jackknife(lambda c, L: estimate(c, float(L), k, x), samples, length)
            results.setdefault(name, []).append(value)
            results.setdefault(name + "_stderr", []).append(error)
    attrs = {f"{name}_per_time": np.asarray(values) for name, values in results.items()}
    occupation = mean.assign(g=mean["C_nn"] / mean["C_nn"].sel(x=0))
    correlations, _ = study.time_curves(occupation, "g", "x", maximum=3 * mean["coarsening_length"].values,
                                        log_binned=True)
    cusp = np.array([analysis.cusp_exponent(curve.x, curve.y, 1.0, 0.5 * length)
                     for curve, length in zip(correlations, mean["coarsening_length"].values)])
    figures = [plot.save(intervals_figure(mean, attrs, config, run_config), output_dir / f"{label}.png"),
               plot.save(theta_figure(mean, attrs, config, run_config, k), output_dir / f"{label}_theta.png")]
    late = times * config["delta"] >= LATE
    summary = {f"{name}_late_mean": analysis.mean_and_spread(attrs[f"{name}_per_time"][late])[0]
               for name in results if not name.endswith("_stderr")}
    cusp_mean, cusp_spread = analysis.mean_and_spread(cusp)
    data = study.write(
        mean, output_dir, f"{label}.nc", **attrs, **summary, expected_interval_exponent=-2.2, expected_theta=0.8,
        late_from_t_delta=LATE,
        E_exponent=attrs["E_exponent_per_time"][-1], E_exponent_stderr=attrs["E_exponent_stderr_per_time"][-1],
        O_exponent=attrs["O_exponent_per_time"][-1], O_exponent_stderr=attrs["O_exponent_stderr_per_time"][-1],
        cusp_theta=cusp, cusp_theta_mean=cusp_mean, cusp_theta_spread=cusp_spread, cusp_theta_as_theta=cusp + 1,
        fit_windows=f"E, O: {INTERVAL_FIT_FROM:g} <= x <= L(t), log-binned; theta from structure factors: "
                    f"S/L ~ (kL)^-theta on {TAIL_WINDOW[0]:g} <= kL <= {TAIL_WINDOW[1]:g}, log-binned; "
                    f"cusp_theta (theta' = theta - 1, grid 0.2..2, NaN at its ends) and "
                    f"theta from C_nn: C_nn/C_nn(0) = a + b x^(theta-1) on {CORRELATION_WINDOW[0]:g} <= x <= "
                    f"{CORRELATION_WINDOW[1]:g} L(t); L = coarsening_length; errors: delete-one jackknife "
                    "over realizations",
        theta_definitions="theta_density: connected density structure factor -S_rhorho (the transform of "
                          "C_rhorho - rho_mean^2 with the x = 0 value replaced by 2 C(1) - C(2)); "
                          "theta_occupation: transform of C_nn - C_nn(0)^2 (n_i = box i occupied); "
                          "theta_velocity: transform of C_vv with the x = 0 replacement; "
                          "theta_occupation_correlation: the small-x power form of C_nn",
    )
    return [data, *figures]


def interval_exponent(distribution, length, k, x):
    """Exponent of E or O ~ x^-a on 2 <= x <= L (log-binned)."""
    lengths = np.arange(1, distribution.size + 1, dtype=float)
    keep = distribution > 0
    if keep.sum() < 3:
        return math.nan
    binned = ensemble.log_bin(lengths[keep], distribution[keep])
    return analysis.fit_power_law(binned.x, binned.y, INTERVAL_FIT_FROM, length)[0]


def density_theta(correlation, length, k, x):
    return _tail_theta(analysis.structure_factor(correlation, background=1.0), length, k)


def occupation_theta(correlation, length, k, x):
    s = analysis.structure_factor(correlation, background=correlation[0] ** 2, replace_origin=False)
    return _tail_theta(s, length, k)


def velocity_theta(correlation, length, k, x):
    return _tail_theta(analysis.structure_factor(correlation), length, k)


def occupation_correlation_theta(correlation, length, k, x):
    if not correlation[0] > 0:
        return math.nan
    return analysis.correlation_theta(x, correlation / correlation[0], CORRELATION_WINDOW[0],
                                      CORRELATION_WINDOW[1] * length)


def _tail_theta(structure_factor, length, k):
    return analysis.scaled_tail_theta(k[1:], structure_factor[None, 1:], np.array([length]), TAIL_WINDOW)


def intervals_figure(mean, attrs, config, run_config):
    times = mean["time"].values
    lengths = mean["coarsening_length"].values
    curves = []
    for variable, dash in (("E", "-"), ("O", "--")):
        binned, _ = study.time_curves(mean, variable, "run_length", log_binned=True)
        for index, curve in enumerate(binned):
            exponent = attrs[f"{variable}_exponent_per_time"][index]
            error = attrs[f"{variable}_exponent_stderr_per_time"][index]
            curves.append(plot.Curve(curve.x, curve.y, f"{variable}, {curve.label}: {analysis.format_fit(exponent, error)}",
                                     style=dict(color=f"C{index}", linestyle=dash)))
    window = (INTERVAL_FIT_FROM, lengths[-1])
    amplitude = float(mean["E"].isel(time=-1).sel(run_length=2))
    curves.append(plot.power_law_guide(window, -2.2, (window[0], 2 * amplitude), "slope -2.2 (PRL 2007)"))
    occupation = mean.assign(g=mean["C_nn"] / mean["C_nn"].sel(x=0))
    _, collapsed = study.time_curves(occupation, "g", "x", collapse, maximum=3 * lengths, log_binned=True)
    return plot.scaling_figure(
        curves, collapsed, xlabel="x (boxes)", ylabel="E(x,t) (solid), O(x,t) (dashed)",
        inset_xlabel=r"$x/\mathcal{L}$", inset_ylabel=r"$C_{nn}(x)/C_{nn}(0)$", inset_scale=("log", "log"),
        inset_position="upper right", legend_position="lower left",
        title=f"latetime: {study.describe_gas(config)}, t delta = {times_delta(times, config)}\n"
              f"exponents on 2 <= x <= L(t), jackknife errors (PRL: -2.2)",
        note=study.run_note(run_config, "L = 20000, delta = 0.004, t up to 8000"),
    )


def theta_figure(mean, attrs, config, run_config, k):
    """Scaled connected structure factors S/L against kL (density solid, occupation dashed)."""
    times = mean["time"].values
    lengths = mean["coarsening_length"].values
    curves, collapsed = [], []
    for index, t in enumerate(times):
        density = analysis.structure_factor(mean["C_rhorho"].isel(time=index).values, background=1.0)[1:]
        c_nn = mean["C_nn"].isel(time=index).values
        occupation = analysis.structure_factor(c_nn, background=c_nn[0] ** 2, replace_origin=False)[1:]
        theta = attrs["theta_occupation_per_time"][index]
        error = attrs["theta_occupation_stderr_per_time"][index]
        for values, dash, name in ((density, "-", "density"), (occupation, "--", "occupation")):
            keep = values > 0
            binned = ensemble.log_bin(k[1:][keep] * lengths[index], values[keep] / lengths[index])
            label = f"t = {t:g}" + (f": theta_occ {analysis.format_fit(theta, error)}" if name == "occupation" else "")
            collapsed.append(plot.Curve(binned.x, binned.y, label, style=dict(color=f"C{index}", linestyle=dash)))
        curves.append(plot.Curve(k[1:], occupation, f"t = {t:g}", style=dict(color=f"C{index}")))
    z = np.asarray(TAIL_WINDOW)
    top = max(float(np.nanmax(c.y)) for c in collapsed if c.y.size)
    collapsed.append(plot.power_law_guide(z, -0.8, (z[0], top / 4), "slope -0.8 (PRL)"))
    collapsed.append(plot.power_law_guide(z, -2.0, (z[0], top / 4), "slope -2 (Porod)",
                                          style=dict(plot.GUIDE_STYLE, linestyle=":")))
    return plot.scaling_figure(
        collapsed, curves, xlabel=r"$k\mathcal{L}$", ylabel=r"$S/\mathcal{L}$ (density solid, occupation dashed)",
        inset_xlabel="k", inset_ylabel=r"$S_{nn}(k)$", inset_position="lower left", legend_position="upper right",
        title=f"latetime theta: {study.describe_gas(config)}; tail fit {TAIL_WINDOW[0]:g} <= kL <= {TAIL_WINDOW[1]:g}",
        note=study.run_note(run_config, "L = 20000, delta = 0.004, t up to 8000"),
    )


def collapse(x, g, t, length):
    return theory.density_correlation_collapse(x, g, length)


def times_delta(times, config: dict) -> str:
    return ", ".join(f"{t * config['delta']:g}" for t in times)
