"""Beyond the paper's reach: <rho^2>(t), t_1 and the growth exponent for sigma = 1/5,
1/4, 1/2, 1 joined to the paper's sigma = 3 and inf, with the elastic-velocity
regularization (collisions with |v_rel| < v_e elastic) and its measured effect."""

from __future__ import annotations

import math

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from granjax import plot
from granjax.paper import analysis, study
from granjax.theory import STICKY_RHO2_EXPONENT

NAME = "smallsigma"
ORDER = 13

# studied: the regularizations of the study, ("elastic velocity", v_e / delta) or
# ("tc model", t_c); convergence: plans, each per sigma the exact model (or the plan's
# reference regularization) against v_e = f delta for f in floors and against t_c in
# tc_times, on t <= until (before the exact model's clusters stall at small sigma), at the
# config's first delta or at the plan's deltas (one per sigma), with the config's length and
# realizations unless the plan sets its own. fit_from: start of the growth-exponent window
# (after t_c). piece_realizations: realizations per resumable piece (study.ensemble).
TINY = dict(length=200, realizations=2, piece_realizations=1, times=tuple(np.geomspace(1, 60, 7)), deltas=(0.1,),
            sigmas=(0.2, 3.0), r0=0.5, seed=0, studied=(("tc model", 1e-3),), fit_from=3.0,
            convergence=(dict(sigmas=(3.0, 0.2), until=(60.0, 8.0), floors=(0.1,), tc_times=(1e-2,)),
                         dict(sigmas=(0.2,), until=(8.0,), floors=(0.3,), tc_times=(), reference=("tc model", 1e-3))))
# quick: delta 0.02 puts t delta = 10 at t = 500, where the collisions of sigma <= 1 cost a
# quarter of delta 0.01's at the same t delta
QUICK = dict(length=2000, realizations=4, times=tuple(np.geomspace(1, 500, 16)), deltas=(0.02,),
             sigmas=(0.2, 0.25, 0.5, 1.0, 3.0, math.inf), r0=0.5, seed=0, studied=(("elastic velocity", 0.01),),
             fit_from=5.0,
             convergence=(dict(sigmas=(3.0, 0.2), until=(500.0, 7.5), floors=(0.1, 0.01), tc_times=(1e-4, 1e-5, 1e-6)),
                          # the paper's deltas: sigma 3 at 0.001 (Fig. 1), inf at 0.004 (Fig. 5), 1/5 at 0.001
                          dict(sigmas=(3.0, math.inf, 0.2), deltas=(0.001, 0.004, 0.001), until=(500.0, 500.0, 10.0),
                               floors=(0.1, 0.01), tc_times=(1e-6,))))
# full: the paper's ring at delta 0.004 (delta 0.001 costs > 10x more, expected_cost), in
# pieces of 4 realizations; the regularization's convergence at sigma 1/5 compares v_e =
# delta / 30 and delta / 300 with the studied delta / 100 on the first three decades of t,
# on the first piece's 4 realizations (paired on the same states; 4 more would cost
# 3.9e10 collisions, most of them at delta / 300)
FULL = dict(length=study.PAPER_LENGTH, realizations=8, piece_realizations=4, times=tuple(np.geomspace(1, 1e4, 25)),
            deltas=(0.004,), sigmas=(0.2, 0.25, 0.5, 1.0, 3.0, math.inf), r0=0.5, seed=0,
            studied=(("elastic velocity", 0.01),), fit_from=10.0,
            convergence=(dict(sigmas=(0.2,), until=(1000.0,), floors=(1 / 30, 1 / 300), tc_times=(),
                              reference=("elastic velocity", 0.01), realizations=4),))

expected_cost = (
    "measured 2026-12-21 (2-core AMD EPYC VM, N = 20000, delta 0.004, v_e = delta / 100), collisions per realization "
    "to t = 1e4, mean of 8: sigma 1/5 1.33e10, 1/4 1.33e10, 1/2 1.27e10, 1 6.3e9, 3 5.4e8, inf 1.8e8 (island engine); "
    "the convergence runs to t = 1000 (4 realizations): v_e = delta / 30 9.9e8, delta / 300 8.8e9; at 1.3-1.7e7 "
    "collisions/s on both cores, the default 8 realizations 4.1e11 collisions, ~8.7 h of two cores, --realizations 4 "
    "(the first piece of every case) 2.1e11, ~5 h; delta 0.001 (not configured): >= 2e11 collisions per realization at "
    "sigma 1/5, >= 2.5 h each"
)


def run(config: dict, output_dir) -> list:
    return study_run(config, output_dir) + convergence(config, output_dir)


def gas(config: dict, delta: float, sigma: float, regularization: tuple | None = None):
    """The granular gas at r0, delta, sigma, exact (None) or regularized:
    ("elastic velocity", f) is v_e = f delta, ("tc model", t_c) the TC model."""
    options = {}
    if regularization is not None:
        kind, value = regularization
        options = dict(elastic_velocity=value * delta) if kind == "elastic velocity" else dict(tc_time=value)
    return study.granular_gas(config["r0"], delta, sigma, **options)


def regularizations(plan: dict) -> dict:
    """{case label: regularization} of the convergence plan."""
    cases = {f"v_e = {f:g} delta": ("elastic velocity", f) for f in plan["floors"]}
    cases.update({f"t_c = {t:g}": ("tc model", t) for t in plan["tc_times"]})
    return cases


def convergence(config: dict, output_dir) -> list:
    """The exact model (or the plan's reference regularization) against v_e = f delta
    and against the TC model with t_c on t <= until, per plan of ``config["convergence"]``
    and sigma: the largest deviation of <rho^2> over the ensemble's standard error, the
    paired deviation over its own error, and the collision count relative to the reference's."""
    rows, runs, labels = [], [], []
    for plan in config["convergence"]:
        sized = dict(config, **{key: plan[key] for key in ("length", "realizations") if key in plan})
        deltas = plan.get("deltas", (config["deltas"][0],) * len(plan["sigmas"]))
        for sigma, delta, until in zip(plan["sigmas"], deltas, plan["until"]):
            stacked, plan_rows = _converge(sized, plan, delta, sigma, until, output_dir)
            runs.append(stacked)
            rows += plan_rows
            labels.append(f"delta = {delta:g}, sigma = {sigma:g}")
    table = {key: np.array([row[key] for row in rows]) for key in rows[0]}
    return [_write_table(table, study.combined_attrs(runs, labels), output_dir)]


def _converge(config: dict, plan: dict, delta: float, sigma: float, until: float, output_dir):
    """One sigma of a convergence plan: its stacked run and its table rows. The
    regularizations are compared with the plan's ``reference`` regularization if
    it has one, else with the exact model; the reference and the sticky gas run
    to the study's last time (the study's own pieces), the others to ``until``."""
    times = tuple(t for t in config["times"] if t <= until)
    reference = plan.get("reference")
    label = "exact" if reference is None else _rule_label(reference)
    shared = {"sticky": study.sticky_gas(), label: gas(config, delta, sigma, reference)}
    compared = {case: gas(config, delta, sigma, rule) for case, rule in regularizations(plan).items()}
    if reference is None:
        stacked = study.run_cases({**shared, **compared}, config, times, observables=("rho2",), output_dir=output_dir)
    else:
        stacked = xr.concat([
            study.run_cases(shared, config, config["times"], observables=("rho2",), output_dir=output_dir).sel(
                time=list(times)),
            study.run_cases(compared, config, times, observables=("rho2",), output_dir=output_dir),
        ], dim="case", combine_attrs="drop_conflicts")
    rows = []
    compared_with = stacked["rho2_per_realization"].sel(case=label).values
    error = stacked["rho2_stderr"].sel(case=label).values
    t1 = analysis.crossover_times(stacked)
    for case, (kind, value) in regularizations(plan).items():
        paired = stacked["rho2_per_realization"].sel(case=case).values - compared_with
        mean, spread = paired.mean(axis=0), paired.std(axis=0, ddof=1) / math.sqrt(paired.shape[0])
        collisions = stacked["collisions"].sel(case=case).values[-1] / stacked["collisions"].sel(
            case=label).values[-1]
        rows.append(dict(sigma=sigma, delta=delta, length=int(config["length"]), until=times[-1],
                         regularization=kind, parameter=value, reference=label,
                         effect_over_error=_max_ratio(mean, error),
                         paired_effect_over_error=_max_ratio(mean, spread),
                         relative_effect=float(np.max(np.abs(mean) / stacked["rho2"].sel(case=label).values)),
                         collision_ratio=float(collisions), t1=t1[case].value, t1_exact=t1[label].value))
    return stacked, rows


def _max_ratio(deviation, error) -> float:
    error = np.where(error > 0, error, np.nan)
    ratio = np.abs(deviation) / error
    return float(np.nanmax(ratio)) if np.any(np.isfinite(ratio)) else 0.0


def _write_table(table: dict, attrs: dict, output_dir):
    dataset = xr.Dataset({key: ("row", values, dict(long_name=_TABLE_NAMES[key])) for key, values in table.items()},
                         attrs=attrs)
    return study.write(dataset, output_dir, "smallsigma_convergence.nc",
                       title="smallsigma: effect of the regularizations against the exact model or a reference one")


_TABLE_NAMES = dict(
    sigma="sigma of r(v_rel)", delta="delta of r(v_rel)", length="N = L of the runs", until="last time compared",
    regularization="elastic velocity (v_e = parameter delta) or tc model (t_c = parameter)",
    parameter="v_e / delta, or t_c",
    reference="what the regularization is compared with: the exact model or a reference regularization",
    effect_over_error="max over t of |<rho^2>(v_e) - <rho^2>(reference)| / standard error of <rho^2>(reference)",
    paired_effect_over_error="max over t of the same deviation / its own standard error (same initial states)",
    relative_effect="max over t of |<rho^2>(v_e) - <rho^2>(reference)| / <rho^2>(reference)",
    collision_ratio="collisions at the last time compared, regularized / reference",
    t1="t_1 of the regularized gas (NaN: not reached by the last time compared)",
    t1_exact="t_1 of the reference (the exact model unless the row's reference says otherwise)",
)


def study_run(config: dict, output_dir) -> list:
    """Sticky gas and every (delta, sigma) under each regularization of
    ``config["studied"]`` on the same initial states: :func:`analyse` of the run."""
    cases = {"sticky": study.sticky_gas()}
    for rule in config["studied"]:
        for delta in config["deltas"]:
            for sigma in config["sigmas"]:
                cases[_label(delta, sigma, rule)] = gas(config, delta, sigma, rule)
    return analyse(study.run_cases(cases, config, config["times"], observables=("rho2",), output_dir=output_dir),
                   config, output_dir)


def analyse(stacked, config: dict, output_dir) -> list:
    """t_1 at every threshold and the growth exponent of <rho^2> on fit_from <= t <= t_1
    (the last time where t_1 is not reached; jackknife error, systematic over the windows
    of :func:`granjax.paper.analysis.growth_exponent`) of a run of :func:`study_run` or of
    its published dataset (the sigmas it holds); writes smallsigma.nc and its figure."""
    present = set(stacked["case"].values.tolist())
    config = dict(config, realizations=stacked.sizes["realization"], sigmas=tuple(
        sigma for sigma in config["sigmas"] if all(_label(delta, sigma, rule) in present
                                                   for delta in config["deltas"] for rule in config["studied"])))
    stacked = analysis.with_crossover_times(stacked)
    t1 = analysis.crossover_times(stacked)
    exponents = analysis.growth_exponents(stacked, t1, config["fit_from"], config["fit_from"])
    data = study.write(
        stacked, output_dir, "smallsigma.nc", **analysis.growth_exponent_attrs(exponents),
        fit_window=f"{config['fit_from']:g} <= t <= t_1 (t_1: the last output time where t_1 is not reached; "
                   "sticky: the last time)",
        fit_window_variants=f"t >= {', '.join(f'{t:g}' for t in analysis.GROWTH_FIT_STARTS)} up to t_1 at every "
                            "threshold where it is reached (else the last time)",
        **analysis.crossover_attrs(t1),
        regularizations="; ".join(_rule_label(rule) for rule in config["studied"]))
    return [data, plot.save(_figure(stacked, t1, exponents, config), output_dir / "smallsigma.png")]


ANALYSES = {"smallsigma.nc": analyse}


def _rule_label(rule: tuple) -> str:
    kind, value = rule
    return f"v_e = {value:g} delta" if kind == "elastic velocity" else f"t_c = {value:g}"


def _label(delta: float, sigma: float, rule: tuple) -> str:
    return f"delta = {delta:g}, sigma = {sigma:g}, {_rule_label(rule)}"


def _figure(stacked, t1: dict, exponents: dict, config: dict) -> Figure:
    figure = Figure(figsize=(13.5, 4.6), layout="constrained")
    growth, crossover, slope = figure.subplots(1, 3)
    first = _rule_label(config["studied"][0])
    shown = stacked.sel(case=[c for c in stacked["case"].values if c == "sticky" or c.endswith(first)])
    plot.draw(growth, study.rho2_curves(shown), legend_size=6, legend_position="lower right")
    growth.set(xlabel="t", ylabel=r"$\langle\rho^2\rangle$", title=f"(a) <rho^2>, {first}; sticky dotted")
    sigmas, end = config["sigmas"], float(stacked["time"].values[-1])
    x = np.arange(len(sigmas), dtype=float)  # sigma as categories, in the config's order
    for index, delta in enumerate(config["deltas"]):
        for kind, rule in enumerate(config["studied"]):
            cases = [_label(delta, s, rule) for s in sigmas]
            label = f"delta = {delta:g}, {_rule_label(rule)}"
            style = dict(color=f"C{index}", marker="os^v"[kind % 4], markersize=4, capsize=3,
                         linestyle=("-", "--", ":", "-.")[kind % 4], linewidth=1.0)
            means = np.array([t1[c].value for c in cases])
            errors = np.array([t1[c].stderr for c in cases])
            crossover.errorbar(x, means, yerr=np.where(np.isfinite(errors), errors, np.nan), label=label, **style)
            missing = ~np.isfinite(means)
            if missing.any():
                crossover.plot(x[missing], np.full(missing.sum(), end), linestyle="none", marker="^",
                               markerfacecolor="none", color=f"C{index}")
            slope.errorbar(x, [exponents[c][0] for c in cases], yerr=[math.hypot(*exponents[c][2:]) for c in cases],
                           label=label, **style)
    labels = ["inf" if math.isinf(s) else f"{s:g}" for s in sigmas]
    for axes in (crossover, slope):
        axes.set_xticks(x, labels)
        axes.set_xlabel("sigma")
    crossover.set_yscale("log")
    crossover.set(ylabel="t_1", title=f"(b) t_1 (open ^: not reached by t = {end:g})")
    slope.axhline(STICKY_RHO2_EXPONENT, color="black", linestyle="--", linewidth=1.0, label="2/3")
    sticky, error = exponents["sticky"][0], math.hypot(*exponents["sticky"][2:])
    slope.axhspan(sticky - error, sticky + error, color="gray", alpha=0.25, label="sticky gas, measured")
    for axes in (crossover, slope):
        axes.legend(fontsize=7, frameon=False)
    slope.set(ylabel="growth exponent of <rho^2>",
              title=f"(c) growth exponent, {config['fit_from']:g} <= t <= t_1")
    plot.add_note(figure, study.run_note(config, "sigma >= 3 only, L = 20000"), width=180)
    return figure
