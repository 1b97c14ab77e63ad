"""The claim-by-claim reproduction page, rendered from the published full-size datasets.

Each claim of the paper is a :class:`Claim`: where the paper makes it, what it
says, the paper's number, and a function that reads the full-size datasets in
``docs/data/full`` and returns granjax's number (with its error bar), how it was
measured and a verdict by a stated rule. ``python -m granjax.paper.docs reproduction``
writes ``docs/reproduction.md``; ``tests/test_docs.py`` fails when the page does
not match the data.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Callable

import numpy as np

from .analysis import fit_power_law, format_fit
from ..dataset import open_dataset
from ..theory import collapse_quality, rho2_delta_collapse

REPRODUCED, NOT_REPRODUCED, UNDECIDED = "reproduced", "not reproduced", "not decidable at this statistics"
TOLERANCE_SIGMAS = 2.0
"""A number agrees with the paper when it is within 2 standard errors (plus the paper's reading precision)."""


@dataclasses.dataclass(frozen=True)
class Finding:
    value: str
    method: str
    verdict: str
    reason: str


@dataclasses.dataclass(frozen=True)
class Claim:
    where: str
    claim: str
    paper: str
    measure: Callable[[Path], Finding]
    needs: tuple[str, ...]


def _attrs(data: Path, name: str) -> dict:
    return open_dataset(data / f"{name}.nc").attrs


def _size(attrs: dict) -> str:
    return f"N = L = {int(attrs['n'])}, R = {int(attrs['realizations'])}" if "n" in attrs else ""


def _agrees(value: float, error: float, expected: float, precision: float) -> bool:
    return abs(value - expected) <= TOLERANCE_SIGMAS * (error if math.isfinite(error) else 0.0) + precision


def _verdict(agrees: bool, value: float, error: float, expected: float, precision: float) -> tuple[str, str]:
    gap = f"distance from {expected:.3g} {'<=' if agrees else '>'} 2 x {error:.2g} + {precision:g}"
    return (REPRODUCED if agrees else NOT_REPRODUCED), gap


def _judged(value: float, error: float, systematic: float, expected: float, precision: float,
            resolution: float | None = None) -> tuple[str, str]:
    """A number against the paper's: not decidable when its error (statistical and
    systematic in quadrature) exceeds the distance it is judged by (``resolution``: the
    distance to the competing answer, e.g. Porod's theta = 2 against 0.8; else the
    paper's precision), else reproduced within 2 errors plus the precision."""
    total = math.hypot(error, systematic)
    distance = precision if resolution is None else resolution
    if not (math.isfinite(value) and math.isfinite(total)):
        return UNDECIDED, "no finite value or error bar"
    if total > distance:
        return UNDECIDED, f"error {total:.2g} > the distance {distance:g} it is judged by"
    return _verdict(_agrees(value, total, expected, precision), value, total, expected, precision)


THETA_RESOLUTION = 1.2
"""A theta is judged by the distance between Porod's 2 and the 2007 PRL's 0.8."""


def _exponent_claim(value, error, expected, precision, method, systematic: float = 0.0,
                    resolution: float | None = None) -> Finding:
    verdict, reason = _judged(value, error, systematic, expected, precision, resolution)
    shown = format_fit(value, error) + (f" ± {systematic:.2f} (sys)" if systematic else "")
    return Finding(shown, method, verdict, reason)


def _all_or_none(passed: list[bool]) -> str:
    """Reproduced when every window passes, not reproduced when none does, else undecided."""
    return REPRODUCED if all(passed) else NOT_REPRODUCED if not any(passed) else UNDECIDED


def _every(verdicts: list[str]) -> str:
    """Several parts of one claim: reproduced when every part is, not reproduced when
    one is not, else undecided."""
    if all(v == REPRODUCED for v in verdicts):
        return REPRODUCED
    return NOT_REPRODUCED if NOT_REPRODUCED in verdicts else UNDECIDED


def _chi2_constant(values, errors) -> tuple[float, int]:
    """chi^2 per degree of freedom of the values against their weighted mean."""
    values, errors = np.asarray(values, float), np.asarray(errors, float)
    keep = np.isfinite(values) & np.isfinite(errors) & (errors > 0)
    values, errors = values[keep], errors[keep]
    if values.size < 2:
        return math.nan, 0
    weights = errors**-2
    mean = np.sum(weights * values) / np.sum(weights)
    return float(np.sum(weights * (values - mean) ** 2) / (values.size - 1)), values.size - 1


def _growth(data: Path) -> Finding:
    s3 = _attrs(data, "S3deltas")
    mnt = _attrs(data, "mntdel0.001")
    cases = [c.strip() for c in str(mnt["fit_cases"]).split(",")]
    granular, granular_error, systematic = (float(np.asarray(mnt[key])[cases.index("sigma = 3")]) for key in (
        "rho2_exponent", "rho2_exponent_jackknife_stderr", "rho2_exponent_systematic"))
    sticky, sticky_error = float(s3["sticky_rho2_exponent"]), float(s3["sticky_rho2_exponent_stderr"])
    return _exponent_claim(granular, granular_error, 2 / 3, 0.03,
                           f"granular sigma 3, delta 0.001: power-law fit of <rho^2> on {mnt['fit_window']} "
                           f"(jackknife error; (sys): half the spread over the windows {mnt['fit_window_variants']}); "
                           f"sticky {format_fit(sticky, sticky_error)} (fit error); {_size(mnt)}",
                           systematic=systematic)


COLLAPSE_FROM = (0.05, 0.1, 0.2, 0.5)
"""Row 2 compares the curves on t delta >= each of these; 0.1 is the standard one."""


def _delta_collapse(data: Path) -> Finding:
    ds = open_dataset(data / "S3deltas.nc")
    times = ds["time"].values
    cases = [c for c in ds["case"].values if c != "sticky"]

    def measured(start):
        scaled, noise = [], []
        for case in cases:
            delta = float(ds["delta"].sel(case=case))
            late = times * delta >= start
            rho2 = ds["rho2"].sel(case=case).values
            x, y = rho2_delta_collapse(times, rho2, delta)
            scaled.append((x[late], y[late]))
            noise.append((ds["rho2_stderr"].sel(case=case).values / rho2)[late] ** 2)
        return collapse_quality(scaled), 2 * float(np.mean(np.concatenate(noise)))  # two curves' errors

    found = {start: measured(start) for start in COLLAPSE_FROM}
    passed = {start: quality <= 2 * level for start, (quality, level) in found.items()}
    quality, level = found[0.1]
    verdict = _all_or_none(list(passed.values()))
    others = ", ".join(f"t delta >= {start:g}: {q:.4f} ({l:.4f})" for start, (q, l) in found.items() if start != 0.1)
    return Finding(f"{quality:.4f} (statistical level {level:.4f}); {others}",
                   f"mean squared log deviation between the delta^(2/3) <rho^2>(t delta) curves of delta = "
                   f"0.001, 0.002, 0.004 on t delta >= 0.1 (and from the other starts shown), against twice the mean "
                   f"squared relative standard error of <rho^2>; {_size(ds.attrs)}", verdict,
                   f"deviation <= 2 x the statistical level from {sum(passed.values())} of {len(passed)} starts")


@dataclasses.dataclass(frozen=True)
class CrossoverTime:
    """A published t_1: the mean-ratio crossing, its jackknife error, the systematic
    spread against the survival median, and the last time where it is censored."""

    value: float
    stderr: float
    systematic: float
    lower_bound: float
    crossed: int
    realizations: int

    @property
    def error(self) -> float:
        """Statistical and systematic errors in quadrature."""
        return math.hypot(self.stderr, self.systematic) if math.isfinite(self.stderr) else math.inf

    @property
    def censored(self) -> bool:
        return not math.isfinite(self.value)

    def lowest(self) -> float:
        """The smallest t_1 the data allow (2 errors below; the lower bound if censored)."""
        return self.lower_bound if self.censored else self.value - TOLERANCE_SIGMAS * self.error

    def highest(self) -> float:
        return math.inf if self.censored else self.value + TOLERANCE_SIGMAS * self.error

    def __str__(self) -> str:
        counted = f" [{self.crossed}/{self.realizations}]"
        if self.censored:
            return (f"> {self.lower_bound:g}" if math.isfinite(self.lower_bound) else "never joined") + counted
        statistical = format_fit(self.value, self.stderr) if math.isfinite(self.stderr) else format_fit(
            self.value) + " ± inf"
        digits = 0 if abs(self.value) >= 100 else 2
        return f"{statistical} ± {self.systematic:.{digits}f} (sys){counted}"

    def scaled(self, factor: float) -> "CrossoverTime":
        return dataclasses.replace(self, value=self.value * factor, stderr=self.stderr * factor,
                                   systematic=self.systematic * factor, lower_bound=self.lower_bound * factor)


def _crossover_times(data: Path, name: str) -> tuple[dict, tuple[float, ...]]:
    """{case: {threshold: CrossoverTime}} of a published run, and its thresholds."""
    ds = open_dataset(data / f"{name}.nc")
    thresholds = tuple(float(h) for h in ds["threshold"].values)
    realizations = ds.sizes["realization"]
    found = {}
    for case in ds["case"].values:
        if case == "sticky":
            continue
        row = ds.sel(case=case)
        found[str(case)] = {}
        for h in thresholds:
            at = row.sel(threshold=h)
            value, median, bound = (float(at[k]) for k in ("t1", "t1_survival_median", "t1_lower_bound"))
            if not math.isfinite(median) and math.isfinite(value):
                median = float(ds["time"].values[-1])  # the median is later than the last time
            systematic = abs(median - value) if math.isfinite(value) else math.nan
            found[str(case)][h] = CrossoverTime(value, float(at["t1_stderr"]), systematic, bound,
                                                int(at["t1_crossed"]), realizations)
    return found, thresholds


FIG1_INSIDE, FIG1_AFTER, SEC4_INSIDE = 607.0, 8000.0, 1600.0
MUCH_LATER = 2.0
"""t >> t_1 read as t >= 2 t_1."""


def _t1_definitions(data: Path) -> tuple[list[float], str]:
    """The thresholds whose t_1 agrees with every use of t_1 in the paper: Fig. 1 (B)
    puts t = 600-607 inside t_c < t < t_1 and (C) t = 8000 at t >> t_1 (sigma inf,
    delta 0.004), and Sec. IV compares the gases at t = 200-1600 inside t_c < t < t_1
    (sigma 3, delta 0.001)."""
    xt, thresholds = _crossover_times(data, "xt_crossover")
    mnt, _ = _crossover_times(data, "mntdel0.001")
    consistent, notes = [], []
    for h in thresholds:
        fig1, sec4 = xt["granular"][h], mnt["sigma = 3"][h]
        uses = dict(B=fig1.highest() >= FIG1_INSIDE, C=fig1.lowest() * MUCH_LATER <= FIG1_AFTER,
                    IV=sec4.highest() >= SEC4_INSIDE)
        failed = [use for use, ok in uses.items() if not ok]
        if not failed:
            consistent.append(h)
        notes.append(f"{h:g}{' (fails ' + ', '.join(failed) + ')' if failed else ''}")
    return consistent, ", ".join(notes)


def _over_definitions(data: Path, decide: Callable[[float], tuple[str, str]], shown: Callable[[float], str],
                      method: str) -> Finding:
    """A t_1 row decided at every threshold consistent with the paper's usage:
    reproduced if one of them reproduces it, not reproduced only if every one decides
    against it, else not decidable."""
    consistent, _ = _t1_definitions(data)
    _, thresholds = _crossover_times(data, "xt_crossover")
    decided = {h: decide(h) for h in thresholds}
    if any(decided[h][0] == REPRODUCED for h in consistent):
        verdict = REPRODUCED
    elif consistent and all(decided[h][0] == NOT_REPRODUCED for h in consistent):
        verdict = NOT_REPRODUCED
    else:
        verdict = UNDECIDED
    value = "; ".join(f"{h:g}: {shown(h)}" for h in thresholds)
    reason = "; ".join(f"{h:g}{'' if h in consistent else ' (not paper-consistent)'}: {decided[h][0]} ({decided[h][1]})"
                       for h in thresholds)
    return Finding(value, f"{method}; paper-consistent thresholds: {', '.join(f'{h:g}' for h in consistent) or 'none'} "
                   "(see [t_1](#what-t_1-is))", verdict, reason)


def _constant(values: list[CrossoverTime], last_time: float) -> tuple[str, str]:
    """Whether t_1 values are one constant: chi^2/dof < 3 with the errors in quadrature;
    a censored value against a finite one decides only when the finite one is 2 errors
    below the censoring time."""
    finite = [v for v in values if not v.censored]
    censored = [v for v in values if v.censored]
    if censored and any(v.highest() < v_c.lower_bound for v in finite for v_c in censored):
        return NOT_REPRODUCED, f"a finite t_1 lies 2 errors below another's censoring time {last_time:g}"
    if censored:
        return UNDECIDED, f"{len(censored)} of {len(values)} not crossed by t = {last_time:g}"
    chi2, dof = _chi2_constant([v.value for v in values], [v.error for v in values])
    if not math.isfinite(chi2):
        return UNDECIDED, "fewer than two finite errors"
    return (REPRODUCED if chi2 < 3 else NOT_REPRODUCED), f"chi^2/dof = {chi2:.2f} ({dof} dof) vs 3"


def _t1_delta(data: Path) -> Finding:
    found, _ = _crossover_times(data, "S3deltas")
    s3 = open_dataset(data / "S3deltas.nc")
    deltas = {case: float(s3["delta"].sel(case=case)) for case in found}
    last = float(s3["time"].values[-1])

    def scaled(h):
        return [found[case][h].scaled(deltas[case]) for case in found]

    return _over_definitions(
        data, lambda h: _constant(scaled(h), last), lambda h: "t_1 delta = " + ", ".join(map(str, scaled(h))),
        f"t_1 delta at delta = {', '.join(f'{d:g}' for d in deltas.values())}, sigma 3; {_T1_METHOD}; "
        f"{_size(s3.attrs)}")


def _non_increasing(t1: list[CrossoverTime]) -> bool:
    """t_1 of sigmas in increasing order does not increase beyond 2 errors (a censored
    t_1 counts as its censoring time)."""
    return all(t1[i].highest() >= (t1[i + 1].lower_bound if t1[i + 1].censored else t1[i + 1].value)
               for i in range(len(t1) - 1))


def _t1_sigma(data: Path) -> Finding:
    found, _ = _crossover_times(data, "mntdel0.001")
    mnt = open_dataset(data / "mntdel0.001.nc")
    cases = list(found)

    def decide(h):
        t1 = [found[case][h] for case in cases]
        ordered = _non_increasing(t1)
        grows = t1[0].lowest() > t1[-1].highest()
        finite = not t1[-1].censored
        ok = ordered and grows and finite
        return (REPRODUCED if ok else NOT_REPRODUCED,
                f"non-increasing in sigma within 2 errors: {ordered}; sigma 3 above sigma inf by 2 errors: "
                f"{grows}; finite at sigma inf: {finite}")

    return _over_definitions(
        data, decide, lambda h: ", ".join(f"{c.split('=')[1].strip()}: {found[c][h]}" for c in cases),
        f"t_1 by sigma, delta 0.001, r0 0.5; {_T1_METHOD}; {_size(mnt.attrs)}")


def _small_sigma_cases(ds) -> list[tuple[float, str]]:
    """(sigma, case) of the granular cases of a smallsigma dataset, in increasing sigma."""
    return sorted((float(ds["sigma"].sel(case=case)), str(case)) for case in ds["case"].values if case != "sticky")


def _sigma_label(sigma: float) -> str:
    return "inf" if math.isinf(sigma) else {0.2: "1/5", 0.25: "1/4", 0.5: "1/2"}.get(round(sigma, 6), f"{sigma:g}")


def _t1_small_sigma(data: Path) -> Finding:
    found, _ = _crossover_times(data, "smallsigma")
    ds = open_dataset(data / "smallsigma.nc")
    cases = _small_sigma_cases(ds)
    at_three = next(index for index, (sigma, _) in enumerate(cases) if sigma == 3.0)

    def decide(h):
        t1 = [found[case][h] for _, case in cases]
        apart = [_sigma_label(sigma) for (sigma, _), t in zip(cases, t1) if t.censored and not math.isfinite(
            t.lower_bound)]
        if apart:
            return UNDECIDED, f"sigma {', '.join(apart)} never joins the sticky gas at this threshold"
        ordered = _non_increasing(t1)
        grows = t1[0].lowest() > t1[at_three].highest()
        verdict = REPRODUCED if ordered and grows else NOT_REPRODUCED if not ordered else UNDECIDED
        return verdict, (f"non-increasing in sigma within 2 errors: {ordered}; sigma {_sigma_label(cases[0][0])} "
                         f"above sigma 3 by 2 errors: {grows}")

    return _over_definitions(
        data, decide, lambda h: ", ".join(f"{_sigma_label(sigma)}: {found[case][h]}" for sigma, case in cases),
        f"t_1 by sigma, delta {float(ds['delta'].sel(case=cases[0][1])):.3g}, r0 0.5, {ds.attrs['regularizations']} "
        f"(the measured regularization of [smallsigma](smallsigma.md)); {_T1_METHOD}; {_size(ds.attrs)}")


def _small_sigma_growth(data: Path) -> Finding:
    ds = open_dataset(data / "smallsigma.nc")
    cases = [str(case) for case in ds["case"].values]
    fits = {key: dict(zip(cases, np.asarray(ds.attrs[key], float))) for key in (
        "rho2_exponent", "rho2_exponent_jackknife_stderr", "rho2_exponent_systematic")}
    small = [(sigma, case) for sigma, case in _small_sigma_cases(ds) if sigma < 0.3]
    findings = [_exponent_claim(fits["rho2_exponent"][case], fits["rho2_exponent_jackknife_stderr"][case], 2 / 3, 0.03,
                                "", systematic=fits["rho2_exponent_systematic"][case]) for _, case in small]
    sticky = format_fit(fits["rho2_exponent"]["sticky"], fits["rho2_exponent_jackknife_stderr"]["sticky"])
    return Finding(
        "; ".join(f"{_sigma_label(sigma)}: {finding.value}" for (sigma, _), finding in zip(small, findings)),
        f"power-law fit of <rho^2> on {ds.attrs['fit_window']} (jackknife error; (sys): half the spread over the "
        f"windows {ds.attrs['fit_window_variants']}); sticky on the same initial states {sticky}; "
        f"{ds.attrs['regularizations']}; {_size(ds.attrs)}",
        _every([finding.verdict for finding in findings]),
        "; ".join(f"{_sigma_label(sigma)}: {finding.verdict} ({finding.reason})"
                  for (sigma, _), finding in zip(small, findings)))


def _t1_r0(data: Path) -> Finding:
    found, _ = _crossover_times(data, "r0check")
    r0 = open_dataset(data / "r0check.nc")
    last = float(r0["time"].values[-1])
    return _over_definitions(
        data, lambda h: _constant([found[case][h] for case in found], last),
        lambda h: ", ".join(f"{c.split('=')[1].strip()}: {found[c][h]}" for c in found),
        f"t_1 by r0 (0.1, 0.5, 0.8), sigma 3, delta 0.004; late <rho^2> spread over r0 "
        f"{float(r0.attrs['late_rho2_relative_spread']):.1%}; {_T1_METHOD}; {_size(r0.attrs)}")


def _t1_fig1(data: Path) -> Finding:
    found, _ = _crossover_times(data, "xt_crossover")
    xt = open_dataset(data / "xt_crossover.nc")

    def decide(h):
        t1 = found["granular"][h]
        if t1.censored:
            return UNDECIDED, "not crossed"
        agrees = _agrees(t1.value, t1.error, 1500.0, 150.0)
        return _verdict(agrees, t1.value, t1.error, 1500.0, 150.0)

    return _over_definitions(data, decide, lambda h: str(found["granular"][h]),
                             f"sigma inf, delta 0.004, r0 0.5; {_T1_METHOD}; {_size(xt.attrs)}")


_T1_METHOD = ("t_1 at each threshold h: the ratio of the ensemble means <rho^2>/<rho^2>_sticky falls below h, "
              "jackknife error, ± the systematic spread against the survival median of the realizations' own "
              "crossings, [realizations crossed / R]; '> T': not crossed by the last time T")


def _pmass(data: Path) -> Finding:
    sticky, granular = _attrs(data, "pmass_sticky"), _attrs(data, "pmass_granular")
    s = (float(sticky["P_rho_exponent"]), float(sticky["P_rho_exponent_jackknife_stderr"]))
    g = (float(granular["P_rho_exponent"]), float(granular["P_rho_exponent_jackknife_stderr"]))
    pooled = ", ".join(f"{t:g}" for t in np.atleast_1d(granular["P_rho_pooled_times"]))
    finding = _exponent_claim(*g, -0.5, 0.05, f"slope of t^(4/3) P against z = rho/t^(2/3): {granular['fit_window']}; "
                              f"pooled times {pooled or 'none'} of {_times(granular)}; jackknife errors; (sys): half "
                              f"the spread over {granular['P_rho_exponent_variants']}; sticky {format_fit(*s)} ± "
                              f"{float(sticky['P_rho_exponent_systematic']):.2f} (sys); granular {_size(granular)}",
                              systematic=float(granular["P_rho_exponent_systematic"]))
    return dataclasses.replace(finding, value=f"granular {finding.value}")


def _times(attrs: dict) -> str:
    return "t = " + ", ".join(f"{t:g}" for t in np.atleast_1d(attrs["times"]))


def _epgp(data: Path) -> Finding:
    sticky, granular = _attrs(data, "epgp_sticky"), _attrs(data, "epgp_granular")
    g = (float(granular["empty_length_exponent"]), float(granular["empty_length_exponent_jackknife_stderr"]))
    s = (float(sticky["empty_length_exponent"]), float(sticky["empty_length_exponent_jackknife_stderr"]))
    others = open_dataset(data / "epgp_granular.nc")
    each = "; ".join(f"{name}: {format_fit(float(value), float(error))}" for name, value, error in zip(
        others["gap_scale"].values, others["gap_scale_exponent"].values, others["gap_scale_exponent_stderr"].values))
    finding = _exponent_claim(*g, 2 / 3, 0.03, f"mean empty run length ~ t^a over {_times(granular)}, "
                              f"{granular['fit_window']}; every gap scale: {each}; jackknife errors; sticky "
                              f"{format_fit(*s)} ± {float(sticky['empty_length_exponent_systematic']):.2f} (sys); "
                              f"granular {_size(granular)}",
                              systematic=float(granular["empty_length_exponent_systematic"]))
    return dataclasses.replace(finding, value=f"granular a = {finding.value}")


def _reach(ds, variable: str) -> float:
    """Smallest run length that holds 99% of the runs at the last output time."""
    o = ds[variable].isel(time=-1).values
    lengths = ds["run_length"].values
    return float(lengths[np.argmax(np.cumsum(o) >= 0.99 * o.sum())])


def _opgp(data: Path) -> Finding:
    sticky, granular = open_dataset(data / "opgp_sticky.nc"), open_dataset(data / "opgp_granular.nc")
    reach = _reach(sticky, "O"), _reach(granular, "O")
    within = reach[0] <= 4 and reach[1] <= 10
    names = ["exponential_width"] + [key for key in granular.attrs if key.startswith("exponential_width_to_")]
    shrinking = {name: all(np.asarray(ds.attrs[name], float)[-1] <= np.asarray(ds.attrs[name], float)[0]
                           for ds in (sticky, granular)) for name in names}
    widths = [np.asarray(ds.attrs["exponential_width"], float) for ds in (sticky, granular)]
    others = "; ".join(f"1..{name.rsplit('_', 1)[1]}: " + ", ".join(
        f"{np.asarray(ds.attrs[name])[0]:.2f} -> {np.asarray(ds.attrs[name])[-1]:.2f}" for ds in (sticky, granular))
        for name in names[1:])
    return Finding(f"99% of occupied runs within {reach[0]:g} (sticky) and {reach[1]:g} (granular) boxes; widths "
                   f"{widths[0][0]:.2f} -> {widths[0][-1]:.2f} (sticky), {widths[1][0]:.2f} -> {widths[1][-1]:.2f} "
                   f"(granular); other fit ends (sticky, granular): {others}",
                   f"{sticky.attrs['fit']}, first and last output time, and on {sticky.attrs['fit_variants']}; "
                   f"{_size(granular.attrs)}",
                   _all_or_none([within and shrunk for shrunk in shrinking.values()]),
                   f"reach <= 4 and <= 10 boxes: {within}; width at the last time <= the first: "
                   f"{sum(shrinking.values())} of {len(shrinking)} fit windows")


def _crho(data: Path) -> Finding:
    sticky, granular = _attrs(data, "crho_sticky"), _attrs(data, "crho_granular")
    judged = {gas: _judged(float(a["theta"]), float(a["theta_stderr"]), float(a["theta_systematic"]), 2.0, 0.25,
                           THETA_RESOLUTION) for gas, a in (("sticky", sticky), ("granular", granular))}
    verdicts = [verdict for verdict, _ in judged.values()]
    verdict = _every(verdicts)
    shown = ", ".join(f"{format_fit(float(a['theta']), float(a['theta_stderr']))} ± "
                      f"{float(a['theta_systematic']):.2f} (sys) ({gas})"
                      for gas, a in (("sticky", sticky), ("granular", granular)))
    return Finding(f"theta = {shown}", f"{granular['theta_definition']}; jackknife errors; (sys): half the spread "
                   f"over the windows {granular['theta_window_variants']}; {_size(granular)}", verdict,
                   "; ".join(f"{gas}: {reason}" for gas, (_, reason) in judged.items()))


def _dcorr(data: Path) -> Finding:
    sticky, granular = _attrs(data, "dcorr_sticky"), _attrs(data, "dcorr_granular")
    finding = _exponent_claim(float(granular["theta"]), float(granular["theta_stderr"]), 2.0, 0.1,
                              f"{granular['theta_definition']}; window {granular['fit_window']}; (sys): half the "
                              f"spread over {granular['theta_window_variants']}; sticky "
                              f"{format_fit(float(sticky['theta']), float(sticky['theta_stderr']))} ± "
                              f"{float(sticky['theta_systematic']):.2f} (sys); {_size(granular)}",
                              systematic=float(granular["theta_systematic"]), resolution=THETA_RESOLUTION)
    return dataclasses.replace(finding, value=f"granular theta = {finding.value}")


def _cvb(data: Path) -> Finding:
    sticky, granular = _attrs(data, "cvb_sticky"), _attrs(data, "cvb_granular")
    rows = []
    best = None
    for name in ("coarsening_length", "coarsening_length_empty", "coarsening_length_mass"):
        a, b = float(granular[f"f4_amplitude_{name}"]), float(granular[f"f4_rate_{name}"])
        sticky_amplitude = float(sticky[f"f4_amplitude_{name}"])
        ratio = a / sticky_amplitude if sticky_amplitude else math.nan
        rows.append(f"{name}: {a:.2f} exp(-{b:.2f} x/L), granular/sticky amplitude {ratio:.1f}")
        distance = abs(a - 3.0) / 3.0 + abs(b - 1.25) / 1.25
        best = min(best or (math.inf, name), (distance, name))
    judged = [_judged(float(granular[f"f4_{what}"]), float(granular[f"f4_{what}_stderr"]),
                      float(granular[f"f4_{what}_systematic"]), paper, 0.3 * paper)
              for what, paper in (("amplitude", 3.0), ("rate", 1.25))]
    verdicts = [verdict for verdict, _ in judged]
    verdict = _every(verdicts)
    shown = (f"figure's L: ({format_fit(float(granular['f4_amplitude']), float(granular['f4_amplitude_stderr']))} ± "
             f"{float(granular['f4_amplitude_systematic']):.2f} (sys)) exp(-({format_fit(float(granular['f4_rate']), float(granular['f4_rate_stderr']))}"
             f" ± {float(granular['f4_rate_systematic']):.2f} (sys)) x/L); ")
    return Finding(shown + "; ".join(rows), f"exponential fit of t^2 C_vv on {granular['fit_window']} (fit errors; "
                   f"(sys): half the spread over {granular['fit_window_variants']}); the figure uses "
                   f"{granular['figure_coarsening_length']}; {_size(granular)}", verdict,
                   f"amplitude: {judged[0][1]}; rate: {judged[1][1]} (within 2 errors + 30%); closest L: {best[1]}")


IIA_RANGES = ((0.1, 100.0), (0.1, 10.0), (1.0, 100.0))
"""Row 13 compares the IIA with the measurement on these s L ranges (the first is the standard)."""


def _iia(data: Path) -> Finding:
    found = {}
    for gas in ("sticky", "granular"):
        ds = open_dataset(data / f"iia_{gas}.nc")
        s = ds["scaled_s"].values
        deviation = np.abs(np.log(ds["laplace_iia"].values / ds["laplace_measured"].values))
        found[gas] = [float(np.mean(deviation[:, (s >= lo) & (s <= hi)])) for lo, hi in IIA_RANGES] + [
            float(np.max(np.mean(deviation, axis=1)))]
    granular = _attrs(data, "iia_granular")
    labels = [f"{lo:g} <= sL <= {hi:g}" for lo, hi in IIA_RANGES] + ["the worst output time"]
    shown = "; ".join(f"{label}: {found['sticky'][i]:.3f} (sticky), {found['granular'][i]:.3f} (granular)"
                      for i, label in enumerate(labels))
    passed = [max(found["sticky"][i], found["granular"][i]) <= 0.05 for i in range(len(labels))]
    return Finding(f"mean |log(IIA / measured)|: {shown}", f"{granular['definition']}; {_size(granular)}",
                   _all_or_none(passed), f"within 5% on average on {sum(passed)} of {len(passed)} ranges")


def _box_slopes(ds) -> dict:
    """{(case, threshold): a} of t_1 ~ b^a fitted over the box lengths b where t_1 is
    reached (at least three) in a boxlength dataset."""
    b = ds["box_length"].values
    slopes = {}
    for case in ds["case"].values:
        if case == "sticky":
            continue
        for h in ds["threshold"].values:
            values = ds["t1"].sel(case=case, threshold=h).values
            reached = np.isfinite(values)
            if reached.sum() >= 3:
                slopes[str(case), float(h)] = fit_power_law(b[reached], values[reached], 0, math.inf)[0]
    return slopes


def _t1_box_length(data: Path) -> Finding:
    """t_1 against the box length b of <rho^2>: constant over b at each paper-consistent
    threshold, for every (sigma, delta), if t_1 is the gas's and not the coarse graining's."""
    ds = open_dataset(data / "boxlength.nc")
    consistent, _ = _t1_definitions(data)
    b = ds["box_length"].values
    last = float(ds["time"].values[-1])
    cases = [str(case) for case in ds["case"].values if case != "sticky"]
    slopes = _box_slopes(ds)
    parts, verdicts, reasons = [], [], []
    for case in cases:
        row = ds.sel(case=case)
        shown = []
        for h in ds["threshold"].values:
            at = row.sel(threshold=h)
            values = [CrossoverTime(float(v), float(e), 0.0, float(lb), int(c), ds.sizes["realization"])
                      for v, e, lb, c in zip(at["t1"].values, at["t1_stderr"].values, at["t1_lower_bound"].values,
                                             at["t1_crossed"].values)]
            verdict, reason = _constant(values, last)
            reached = [v.value for v in values if not v.censored]
            spread = f"{min(reached):.0f}-{max(reached):.0f}" if reached else f"> {last:g}"
            if (case, float(h)) in slopes:
                spread += f" (~ b^{slopes[case, float(h)]:.2f})"
            shown.append(f"{float(h):g}: {spread}")
            if float(h) in consistent:
                verdicts.append(verdict)
                reasons.append(f"{case}, {float(h):g}: {verdict} ({reason})")
        exponents = row["rho2_exponent"].values
        parts.append(f"{case}: t_1 over b = {b[0]:.3g}-{b[-1]:.3g}: " + ", ".join(shown)
                     + f"; growth exponent {np.nanmin(exponents):.2f}-{np.nanmax(exponents):.2f}")
    if NOT_REPRODUCED in verdicts:
        verdict = NOT_REPRODUCED
    elif verdicts and all(v == REPRODUCED for v in verdicts):
        verdict = REPRODUCED
    else:
        verdict = UNDECIDED
    shown_reasons = [r for r in reasons if r.split(": ", 1)[1].startswith(verdict)] or reasons
    typical = (f"; median d log t_1 / d log b over cases and thresholds {np.median(list(slopes.values())):.2f}"
               if slopes else "")
    return Finding(" / ".join(parts) + typical,
                   f"one run, <rho^2> in boxes of b = {', '.join(f'{v:.3g}' for v in b)} mean spacings from the "
                   f"same positions; t_1 as in rows 3-6, ~ b^a: a power-law fit over the b where it is reached; "
                   f"{_size(ds.attrs)}; what it means: [t_1 and the box](#t_1-and-the-box-length)", verdict,
                   f"t_1 constant over b (chi^2/dof < 3, censored as in row 5) at every paper-consistent threshold "
                   f"for every case; {len(shown_reasons)} of {len(reasons)}: " + "; ".join(shown_reasons[:4]))


LATE_RUNS = ("latetime", "latetime_large", "latetime_long")
"""The late-time datasets: the paper's ring, and the 5x and 10x longer ones where they were run."""


def _late_runs(data: Path) -> list:
    return [open_dataset(data / f"{name}.nc") for name in LATE_RUNS if (data / f"{name}.nc").exists()]


def _late_value(attrs: dict, name: str) -> str:
    """One exponent at the last time it was fitted, with its errors, and its limit in t."""
    values = np.asarray(attrs[f"{name}_per_time"], float)
    finite = np.nonzero(np.isfinite(values))[0]
    if finite.size == 0:
        return "no flat range at any time"
    j = finite[-1]
    error, systematic = (float(np.asarray(attrs[f"{name}{s}_per_time"], float)[j]) for s in ("_stderr", "_systematic"))
    verdict = attrs[f"{name}_convergence"]
    limit = float(attrs[f"{name}_limit"])
    tail = f": {format_fit(limit, float(attrs[f'{name}_limit_error']))}" if math.isfinite(limit) else ""
    return f"{format_fit(float(values[j]), error)} ± {systematic:.2f} (sys) at the last fitted time; {verdict}{tail}"


def _late_decision(attrs: dict, names, expected: float, precision: float,
                   resolution: float | None = None) -> tuple[str, str]:
    """The verdict of late-time exponents from their limits in t: reproduced if every one
    has settled (converged, or converging with an extrapolated limit) and agrees with
    ``expected``; not reproduced if one disagrees; else not decidable."""
    verdicts, reasons = [], []
    for name in names:
        limit, error = float(attrs[f"{name}_limit"]), float(attrs[f"{name}_limit_error"])
        if not math.isfinite(limit):
            verdicts.append(UNDECIDED)
            reasons.append(f"{name}: {attrs[f'{name}_convergence']}")
            continue
        verdict, reason = _judged(limit, error, 0.0, expected, precision, resolution)
        verdicts.append(verdict)
        reasons.append(f"{name}: {reason}")
    return _every(verdicts), "; ".join(reasons)


def _late_row(data: Path, names, expected: float, precision: float, decided_by,
              resolution: float | None = None) -> Finding:
    runs = _late_runs(data)
    parts = [f"{_size(ds.attrs)}, t to {float(ds['time'].values[-1]):g}: "
             + "; ".join(f"{name}: {_late_value(ds.attrs, name)}" for name in names) for ds in runs]
    longest = max(runs, key=lambda ds: (float(ds["time"].values[-1]), int(ds.attrs["n"]))).attrs
    verdict, reason = _late_decision(longest, decided_by, expected, precision, resolution)
    windows = "; ".join(f"{name}: {longest[name + '_window']}" for name in names)
    return Finding(" / ".join(parts), f"{windows}; flat ranges, errors and convergence as in "
                   "[late times](#late-times); jackknife errors", verdict,
                   f"decided on the longest run ({_size(longest)}): {reason}")


def _late_intervals(data: Path) -> Finding:
    return _late_row(data, ("E_exponent", "O_exponent"), -2.2, 0.2, ("E_exponent", "O_exponent"))


def _late_theta(data: Path) -> Finding:
    names = ("theta_density", "theta_density_raw", "theta_velocity", "theta_velocity_raw", "theta_occupation",
             "theta_occupation_correlation")
    return _late_row(data, names, 0.8, 0.1, ("theta_density", "theta_velocity"), THETA_RESOLUTION)


CLAIMS = (
    Claim("Sec. III, Fig. 2", "<rho^2> ~ t^(2/3) for t_c < t < t_1, overlapping the sticky gas", "2/3", _growth,
          ("S3deltas", "mntdel0.001")),
    Claim("Sec. III, Fig. 2 inset", "delta^(2/3) <rho^2> collapses against t delta", "excellent collapse",
          _delta_collapse, ("S3deltas",)),
    Claim("Sec. III, eq. (sdeltas)", "t_1 ~ 1/delta", "t_1 delta constant", _t1_delta, ("S3deltas",)),
    Claim("Sec. III, Fig. 3", "t_1 grows as sigma decreases and is finite at sigma = inf", "qualitative",
          _t1_sigma, ("mntdel0.001",)),
    Claim("Sec. III, text", "t_1 does not depend on r0", "no r0 dependence", _t1_r0, ("r0check",)),
    Claim("Sec. III, Fig. 1 caption", "t_1 ~ 1500 for r0 0.5, delta 0.004, sigma inf", "1500", _t1_fig1,
          ("xt_crossover",)),
    Claim("Sec. IV A, Figs. 0pmass2, pd", "P(rho, t) = t^(-4/3) f1(rho / t^(2/3)), f1(z) ~ z^(-1/2)", "-1/2",
          _pmass, ("pmass_sticky", "pmass_granular")),
    Claim("Sec. IV B, Figs. 0epgp, epgp", "E(x, t) = t^(-2/3) f2(x / t^(2/3))", "2/3", _epgp,
          ("epgp_sticky", "epgp_granular")),
    Claim("Sec. IV B, Fig. 0opgp", "O(x, t) exponential; sticky runs within ~3 boxes, granular within ~9; "
          "width decreasing marginally", "3, 9", _opgp, ("opgp_sticky", "opgp_granular")),
    Claim("Sec. IV C, Figs. 0crho, crho", "C_rhorho = f3(x / L), linear at small x / L (Porod)", "theta = 2",
          _crho, ("crho_sticky", "crho_granular")),
    Claim("Sec. IV C, Figs. 0dcorr0G, dcorr", "S_rhorho = L g3(k L), g3 ~ (k L)^-2", "theta = 2", _dcorr,
          ("dcorr_sticky", "dcorr_granular")),
    Claim("Sec. IV D, Fig. cvb", "C_vv = t^-2 f4(x / L); granular f4 -> 3.0 exp(-1.25 x / L); sticky and "
          "granular differ by ~6 at small x / L", "3.0, 1.25, 6", _cvb, ("cvb_sticky", "cvb_granular")),
    Claim("Sec. VI, Fig. IIA", "the IIA gives C~(s) from O and E", "agreement", _iia, ("iia_sticky", "iia_granular")),
    Claim("Sec. IV B (2007 PRL)", "t >> t_1: E and O ~ x^-2.2", "-2.2", _late_intervals, ("latetime",)),
    Claim("Sec. II (2007 PRL)", "t >> t_1: theta ~ 0.8 in the density and velocity structure functions", "0.8",
          _late_theta, ("latetime",)),
    Claim("Sec. III (beyond the paper)", "t_1 is the gas's: it does not depend on the box length b of <rho^2> "
          "(the paper uses b = 1)", "b = 1 only", _t1_box_length, ("boxlength", "xt_crossover", "mntdel0.001")),
    Claim("Sec. II, hope (out of the paper's reach)", "the trend of sigma = 3 ... inf goes on to the realistic "
          "sigma = 1/5 (viscoelastic) and 1/4 (plastic): t_1 grows as sigma decreases", "hoped, not run",
          _t1_small_sigma, ("smallsigma", "xt_crossover", "mntdel0.001")),
    Claim("Sec. II, hope (out of the paper's reach)", "... with the same exponents: <rho^2> ~ t^(2/3) for "
          "t_c < t < t_1 at sigma = 1/5 and 1/4", "2/3, hoped", _small_sigma_growth, ("smallsigma",)),
)

_HEADER = """\
<!-- Generated by `python -m granjax.paper.docs reproduction` from docs/data/full: do not edit by hand. -->

# Reproduction, claim by claim

Every claim of Shinde, Das & Rajesh, PRE 79, 021303 (2009) (and of their 2007 PRL as
this paper states it), in the paper's order, measured at the paper's size (N = L = 20000
unless a row says otherwise) from the datasets in [data/full](data/full) (figures in
[figures/full](figures/full); the experiments of [experiments.md](experiments.md)). A
number agrees with the paper when it is within {sigmas:g} standard errors plus the
paper's reading precision, as each row's rule says, and is not decidable at this
statistics when its error (statistical and systematic in quadrature) exceeds the distance
it is judged by: that precision, or for theta the distance {resolution:g} between Porod's 2
and the 2007 PRL's 0.8; "(sys)" marks a systematic error, half the spread of the value over other
windows and estimators where a row states them; a row decided by a test rather than a
number (rows 2, 9 and 13) is reproduced when the test passes on every window it states, not
reproduced when it passes on none, and not decidable otherwise. The error bars are delete-one
jackknife errors over realizations where a row says so, else the standard error of the
realizations' mean or of a fit (a lower bound: points of one run are correlated).

| # | where | claim | paper | granjax | how measured | verdict |
| --- | --- | --- | --- | --- | --- | --- |
"""


_T1_SECTION = """

## What t_1 is

The paper does not define t_1. Here t_1(h) is where the ratio of the ensemble means
<rho^2>_granular / <rho^2>_sticky (same initial states) falls below h after its maximum
(the granular gas first falls behind the sticky one before t_c, then joins it), for
h = {thresholds}. Every realization counts: one that has not crossed by the last output
time T is in the mean ratio, and t_1 is reported as "> T" when the mean ratio has not
crossed. The statistical error is the delete-one jackknife over realizations; the
systematic one is the distance to the second estimator, the survival (Kaplan-Meier)
median of the realizations' own crossings (T where more than half are censored); a
verdict uses both in quadrature.

The paper uses t_1 three times: Fig. 1 (B) puts t = 600-607 inside t_c < t < t_1 and
(C) t = 8000 at t >> t_1 (read as t >= {much_later:g} t_1; sigma inf, delta 0.004), and Sec. IV
compares the gases at t = 200-1600 inside t_c < t < t_1 (sigma 3, delta 0.001). A
threshold is consistent with the paper when its t_1 meets all three within 2 errors:
{uses}. Rows 3-6 are decided at every consistent threshold: reproduced if one of them
reproduces the claim, not reproduced only if every one decides against it, else not
decidable.
"""


_LATE_SECTION = """

## Late times

Rows 14 and 15 are measured at every output time of the late-time runs. Each exponent is
fitted on the widest range of its window where its local slope is flat (the local slopes
are in the figures `latetime*_slopes.png`); the windows are bounded by the length that
follows the clusters (`latetime*_lengths.png`), not by M / occupied runs, which decreases
at t >> t_1. The systematic error is half the spread over other windows and estimators:
{variants}. A claim is decided from the limit of its exponent in t: {rule}. A value is
not decidable when its error, statistical and systematic in quadrature, exceeds the
precision it is judged by.
"""


_BOX_SECTION = """

## t_1 and the box length

<rho^2> counts particles in boxes of b mean spacings (the paper: b = 1). From the same
realizations, t_1 grows with b: over the cases and thresholds of row 16 the median of
d log t_1 / d log b is {slope:.2f} ({by_sigma}), and at b = {smallest:.3g} the mean ratio to the sticky gas
peaks at {lowest:.2f} ({low_case}) to {highest:.2f} ({high_case}), at b = {unit:.3g} at {unit_low:.2f}
to {unit_high:.2f}. A sticky cluster is a point; a granular cluster
has a width that grows with time (particles inside it separate at relative velocities
of order delta, where the restitution is close to 1), and <rho^2> in boxes smaller than
that width splits it{width}. So at sigma = inf t_1 ~ b / delta marks when the clusters'
width, growing as delta t, reaches the box, and t_1 ~ 1/delta (row 3) at b = 1 follows from
it; t_1 ~ b^a with a > 1 reads the same way where the width grows as t^(1/a) (not measured
here at finite sigma). The departure from the sticky gas at
t_1 that the paper reads from <rho^2> is then a departure of the clusters' inner
structure at the box scale; on coarser boxes the granular <rho^2> follows the sticky one
longer ([figure](figures/full/boxlength.png)), and the late-time rows (14, 15) measure the
clusters on their own scales.
"""


def _box_section(data: Path) -> str:
    ds = open_dataset(data / "boxlength.nc")
    found = _box_slopes(ds)
    slopes = list(found.values())
    sigmas = {str(case): float(ds["sigma"].sel(case=case)) for case in ds["case"].values if case != "sticky"}
    by_sigma = ", ".join(
        f"sigma = {sigma:g}: {np.median([a for (case, _), a in found.items() if sigmas[case] == sigma]):.2f}"
        for sigma in sorted(set(sigmas.values()), reverse=True)
        if any(sigmas[case] == sigma for case, _ in found))
    smallest = ds["box_length"].values[0]
    unit = ds["box_length"].values[int(np.argmin(np.abs(np.log(ds["box_length"].values))))]

    def peaks(b):
        return {str(case): float((ds["rho2"].sel(case=case, box_length=b)
                                  / ds["rho2"].sel(case="sticky", box_length=b)).max())
                for case in ds["case"].values if case != "sticky"}

    ratios, at_unit = peaks(smallest), peaks(unit)
    high_case, low_case = max(ratios, key=ratios.get), min(ratios, key=ratios.get)
    width = ""
    runs = _late_runs(data)
    if runs:
        late = max(runs, key=lambda ds: float(ds["time"].values[-1]))
        times, half = late["time"].values, late["C_nn_half_length"].values
        growth = fit_power_law(times, half, times[0], times[-1])[0]
        width = (f" (in the late-time run at sigma inf, delta {float(late.attrs['delta']):g}, the half-decay length "
                 f"of C_nn grows from {half[0]:.1f} boxes at t = {times[0]:g} to {half[-1]:.1f} at t = "
                 f"{times[-1]:g}, ~ t^{growth:.2f})")
    return _BOX_SECTION.format(slope=float(np.median(slopes)) if slopes else math.nan, by_sigma=by_sigma,
                               smallest=smallest,
                               highest=ratios[high_case], high_case=high_case, lowest=ratios[low_case],
                               low_case=low_case, unit=unit, unit_low=min(at_unit.values()),
                               unit_high=max(at_unit.values()), width=width)


def reproduction_page(data: Path) -> str:
    """The markdown of docs/reproduction.md from the datasets in ``data``."""
    data = Path(data)
    rows = []
    for number, claim in enumerate(CLAIMS, 1):
        missing = [name for name in claim.needs if not (data / f"{name}.nc").exists()]
        if missing:
            finding = Finding("-", "-", "not run at full size", f"missing {', '.join(missing)}")
        else:
            finding = claim.measure(data)
        cells = (str(number), claim.where, claim.claim, claim.paper, finding.value, finding.method)
        cells = [cell.replace("|", "\\|") for cell in cells]
        reason = finding.reason.replace("|", "\\|")
        rows.append("| " + " | ".join(cells) + f" | **{finding.verdict}** ({reason}) |")
    page = _HEADER.format(sigmas=TOLERANCE_SIGMAS, resolution=THETA_RESOLUTION) + "\n".join(rows) + "\n"
    if all((data / f"{name}.nc").exists() for name in ("xt_crossover", "mntdel0.001")):
        _, thresholds = _crossover_times(data, "xt_crossover")
        _, uses = _t1_definitions(data)
        page += _T1_SECTION.format(thresholds=", ".join(f"{h:g}" for h in thresholds), much_later=MUCH_LATER,
                                   uses=uses)
    if (data / "boxlength.nc").exists():
        page += _box_section(data)
    runs = _late_runs(data)
    if runs:
        page += _LATE_SECTION.format(variants=runs[0].attrs["systematic_variants"],
                                     rule=runs[0].attrs["convergence_rule"])
    return page
