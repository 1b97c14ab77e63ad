"""Registry and runner of the paper-figure experiments, and what they share.

An experiment is a module ``experiments/<stem>.py`` (found in the source
checkout next to the package, or in ``$GRANJAX_EXPERIMENTS``) that defines

- ``NAME``: the paper's figure label (defaults to the file stem),
- ``ORDER``: its place in the paper (``granjax run all`` runs in this order),
- ``TINY``, ``QUICK``, ``FULL``: configuration dicts (seconds for the test
  suite; minutes on a laptop; the paper's sizes),
- ``expected_cost``: a sentence on the cost of the ``FULL`` run,
- ``run(config, output_dir) -> list[Path]``: writes netCDF files and PNGs.

The runner adds ``config["mode"]`` ("tiny", "quick" or "full") so figures can
say what kind of run they show. Files whose name starts with ``_`` are skipped.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import math
import os
import time as wallclock
from pathlib import Path
from types import ModuleType
from typing import Callable, Iterable

import numpy as np

from .errors import GranjaxError, InputError

EXPERIMENTS_ENV = "GRANJAX_EXPERIMENTS"
MODES = ("tiny", "quick", "full")
PAPER_LENGTH = 20000


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One discovered experiment module."""

    name: str
    module: ModuleType

    @property
    def summary(self) -> str:
        return (self.module.__doc__ or "").strip().splitlines()[0] if self.module.__doc__ else ""

    @property
    def expected_cost(self) -> str:
        return self.module.expected_cost

    def config(self, mode: str) -> dict:
        if mode not in MODES:
            raise InputError(f"mode must be one of {', '.join(MODES)}; got {mode!r}")
        return {**getattr(self.module, mode.upper()), "mode": mode}

    def run(self, mode: str, output_dir: Path) -> list[Path]:
        output_dir = Path(output_dir)
        output_dir.mkdir(parents=True, exist_ok=True)
        return [Path(path) for path in self.module.run(self.config(mode), output_dir)]


def experiments_directory() -> Path:
    """``$GRANJAX_EXPERIMENTS`` if set, else ``experiments/`` of the source checkout."""
    configured = os.environ.get(EXPERIMENTS_ENV)
    directory = Path(configured) if configured else Path(__file__).resolve().parents[1] / "experiments"
    if not directory.is_dir():
        raise InputError(
            f"no experiments directory at {directory}; set ${EXPERIMENTS_ENV} to the experiments/ "
            "folder of a granjax source checkout"
        )
    return directory


def discover(directory: Path | None = None) -> dict[str, Experiment]:
    """All experiments in ``directory`` (default :func:`experiments_directory`), in paper order."""
    directory = Path(directory) if directory is not None else experiments_directory()
    found = []
    for path in sorted(directory.glob("*.py")):
        if path.name.startswith("_"):
            continue
        module = _load(path)
        found.append((getattr(module, "ORDER", 1000), Experiment(getattr(module, "NAME", path.stem), module)))
    found.sort(key=lambda item: (item[0], item[1].name))
    return {experiment.name: experiment for _, experiment in found}


def _load(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"granjax_experiment_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    missing = [key for key in ("TINY", "QUICK", "FULL", "expected_cost", "run") if not hasattr(module, key)]
    if missing:
        raise GranjaxError(f"experiment {path} lacks {', '.join(missing)}")
    return module


def select(name: str, experiments: dict[str, Experiment]) -> list[Experiment]:
    """``"all"``, or the one experiment called ``name`` (case-insensitive; file stems work too)."""
    if name.lower() == "all":
        return list(experiments.values())
    for experiment in experiments.values():
        if name.lower() in (experiment.name.lower(), Path(experiment.module.__file__).stem.lower()):
            return [experiment]
    raise InputError(f"no experiment {name!r}; known: all, {', '.join(experiments)}")


def run_experiments(
    experiments: Iterable[Experiment], mode: str, output_dir: Path, report: Callable[[str], None] = print
) -> list[Path]:
    """Run each experiment into ``output_dir``, reporting names, wall times and written files."""
    written = []
    for experiment in experiments:
        report(f"== {experiment.name} ({mode}): {experiment.summary}")
        if mode == "full":
            report(f"   expected cost: {experiment.expected_cost}")
        start = wallclock.perf_counter()
        paths = experiment.run(mode, output_dir)
        report(f"   {wallclock.perf_counter() - start:.1f} s")
        for path in paths:
            report(f"   wrote {path}")
        written += paths
    return written


# ---------------------------------------------------------------------------
# What the experiment modules share: models, ensembles, output, labels.


def granular_gas(r0: float, delta: float, sigma: float):
    """The paper's granular gas on the fastest exact engine, default collapse guard."""
    from .models import GranularGas
    from .restitution import velocity_dependent

    return GranularGas(velocity_dependent(r0, delta, sigma))


def sticky_gas():
    from .models import StickyGas

    return StickyGas()


PIECES = "pieces"
"""Folder (inside an experiment's output folder) of the resumable simulation pieces."""


def ensemble(model, config: dict, times, observables="all", save_state: bool = False, output_dir=None):
    """Simulate ``config["realizations"]`` realizations (seed ``config["seed"]``)
    with N = L = ``config["length"]`` (density 1, box length 1, as in the paper)
    and return the raw dataset.

    With ``output_dir`` the run is a piece: it is checkpointed after every output
    time in ``output_dir/pieces/<key>.checkpoint`` (a killed experiment resumes
    there when run again) and its raw dataset is kept as ``pieces/<key>.nc``,
    reused by every experiment that asks for the same run (same model, N, seed,
    realizations, times, observables), e.g. the sigma 3, delta 0.001 case that
    S3deltas and mntdel0.001 share."""
    from .dataset import open_dataset
    from .simulate import SaveAt, simulate
    from .state import initial_state

    length = int(config["length"])
    state = initial_state(config["seed"], length, float(length), int(config["realizations"]))
    saveat = SaveAt(np.asarray(times, dtype=np.float64), observables, state=save_state)
    if output_dir is None:
        return simulate(model, state, saveat)
    key = json.dumps(dict(model=model.describe(), n=length, seed=int(config["seed"]),
                          realizations=int(config["realizations"]), times=list(saveat.times),
                          observables=list(saveat.observables), save_state=saveat.state), sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    directory = Path(output_dir) / PIECES
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{digest}.nc"
    if path.exists():
        return open_dataset(path)
    return simulate(model, state, saveat, checkpoint=directory / f"{digest}.checkpoint", resume=True,
                    output=path, attrs=dict(command=f"granjax run ({config['mode']}) piece {key}"))


def cached_ensemble(output_dir: Path, label: str, model, config: dict, times, observables="all"):
    """Ensemble mean of :func:`ensemble`, reused from ``output_dir`` when an earlier
    experiment of the same run already computed it with the same parameters
    (several figures share the sticky and granular comparison runs)."""
    from .dataset import open_dataset, write_netcdf
    from .ensemble import ensemble_mean

    key = json.dumps(dict(model=model.describe(), config={k: config[k] for k in sorted(config) if k != "mode"},
                          times=[float(t) for t in times], observables=observables), sort_keys=True, default=str)
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    path = Path(output_dir) / f"{label}.nc"
    if path.exists():
        cached = open_dataset(path)
        if cached.attrs.get("experiment_cache_key") == digest:
            return cached
    mean = ensemble_mean(ensemble(model, config, times, observables, output_dir=output_dir))
    mean.attrs["experiment_cache_key"] = digest
    write_netcdf(mean, path, overwrite=True)
    return mean


def write(dataset, output_dir: Path, filename: str, **attrs) -> Path:
    """Write ``dataset`` (with extra attributes, e.g. fitted exponents) as netCDF."""
    from .dataset import attribute_value, write_netcdf

    dataset = dataset.copy()
    dataset.attrs.update({key: attribute_value(value) for key, value in attrs.items()})
    path = Path(output_dir) / filename
    write_netcdf(dataset, path, overwrite=True)
    return path


def run_note(config: dict, paper: str = "") -> str:
    """The line each figure carries about what kind of run it shows."""
    mode = config["mode"]
    count = config["realizations"]
    size = f"L = {config['length']}, {count} realization{'' if count == 1 else 's'}"
    if mode == "full":
        return f"full run: {size}"
    return f"{mode.upper()} run ({size}; small L, short times, few realizations)" + (
        f"; paper: {paper}" if paper else "")


# The sticky and granular runs that the Sec. IV figures (P, E, O, C, S, IIA)
# share. The paper's Sec. IV compares the sticky gas with the granular gas at
# intermediate times t_c < t < t_1: sigma 3, r0 0.5, delta 0.001, granular
# times 200-1600 (t * delta = 0.2-1.6). Quick mode keeps t * delta with a 4x
# larger delta on a 5x smaller ring.
COMPARISON = dict(
    tiny=dict(
        sticky=dict(length=200, realizations=2, times=(5.0, 20.0), seed=1),
        granular=dict(length=200, realizations=2, times=(5.0, 20.0), r0=0.5, delta=0.05, sigma=3.0, seed=2),
    ),
    quick=dict(
        sticky=dict(length=PAPER_LENGTH, realizations=48, times=(30.0, 100.0, 300.0, 1000.0, 3000.0), seed=1),
        granular=dict(length=4000, realizations=8, times=(50.0, 100.0, 200.0, 400.0), r0=0.5, delta=0.004,
                      sigma=3.0, seed=2),
    ),
    full=dict(
        sticky=dict(length=PAPER_LENGTH, realizations=50, times=(100.0, 300.0, 1000.0, 3000.0, 10000.0), seed=1),
        granular=dict(length=PAPER_LENGTH, realizations=20, times=(200.0, 400.0, 800.0, 1600.0), r0=0.5,
                      delta=0.001, sigma=3.0, seed=2),
    ),
)

COMPARISON_COST = (
    "shared sticky run (seconds) and granular run at sigma 3, delta 0.001, L = 20000 to t = 1600: "
    "~7e8 collisions per realization (DESIGN 3.2), 20 realizations ~1.4e10 collisions, ~25 min at 1e7 "
    "collisions/s; computed once per output folder and reused by pmass, epgp, opgp, crho, dcorr, cvb, iia"
)


def comparison_ensembles(config: dict, output_dir: Path, observables="all"):
    """((sticky mean, its config), (granular mean, its config)) of the shared
    comparison runs ``config`` (one of :data:`COMPARISON`, plus "mode"), cached
    in ``output_dir``."""
    mode = config["mode"]
    sticky_config = {**config["sticky"], "mode": mode}
    granular_config = {**config["granular"], "mode": mode}
    sticky = cached_ensemble(output_dir, f"comparison_{mode}_sticky", sticky_gas(), sticky_config,
                             sticky_config["times"], observables)
    granular = cached_ensemble(
        output_dir, f"comparison_{mode}_granular",
        granular_gas(granular_config["r0"], granular_config["delta"], granular_config["sigma"]),
        granular_config, granular_config["times"], observables)
    return (sticky, sticky_config), (granular, granular_config)


def run_cases(cases: dict, config: dict, times, observables="all", output_dir=None):
    """Ensemble means of several models on the same initial conditions and
    times, stacked along a ``case`` dimension (coordinates ``case`` and the
    models' parameters, NaN where a model has none). ``rho2_per_realization``
    keeps <rho^2> of every realization (for t_1 with an error bar). With
    ``output_dir`` each case is a resumable, shared piece (:func:`ensemble`)."""
    import xarray as xr

    from .ensemble import ensemble_mean

    means = []
    for model in cases.values():
        raw = ensemble(model, config, times, observables, output_dir=output_dir)
        means.append(ensemble_mean(raw).assign(rho2_per_realization=raw["rho2"]))
    stacked = xr.concat(means, dim=xr.Variable("case", list(cases)), combine_attrs="drop_conflicts")
    for key in ("r0", "delta", "sigma"):
        values = [float(model.describe().get(key, np.nan)) for model in cases.values()]
        stacked = stacked.assign_coords({key: ("case", np.asarray(values))})
    return stacked


def fit_power_law(x, y, lo: float, hi: float) -> tuple[float, float, float]:
    """(exponent, its standard error, amplitude) of y = A x^exponent over
    lo <= x <= hi (:func:`granjax.ensemble.power_law_fit`); NaNs when fewer
    than three usable points are left."""
    from .ensemble import power_law_fit

    x, y = np.ravel(np.asarray(x, float)), np.ravel(np.asarray(y, float))
    try:
        fit = power_law_fit(x, y, x_range=(lo, hi))
    except InputError:
        return math.nan, math.nan, math.nan
    return fit.exponent, fit.exponent_stderr, fit.amplitude


def cusp_exponent(x, correlation, lo: float, hi: float) -> float:
    """theta of C(x) = a + b x^theta fitted on lo <= x <= hi (theta on a grid
    0.2..2 by 0.01, a and b by linear least squares): the Porod law is theta = 1,
    the late-time granular gas theta ~ 0.8 (their 2007 PRL). NaN when the best
    theta is an end of the grid: the data show no cusp of that form."""
    x, correlation = np.ravel(np.asarray(x, float)), np.ravel(np.asarray(correlation, float))
    keep = (x >= lo) & (x <= hi) & np.isfinite(correlation)
    if keep.sum() < 4:
        return math.nan
    x, correlation = x[keep], correlation[keep]
    thetas = np.arange(0.2, 2.0001, 0.01)
    residuals = [np.linalg.lstsq(np.stack([np.ones_like(x), x**theta], 1), correlation, rcond=None)[1]
                 for theta in thetas]
    residuals = [float(r[0]) if len(r) else math.inf for r in residuals]
    best = int(np.argmin(residuals))
    return float(thetas[best]) if 0 < best < len(thetas) - 1 else math.nan


def fit_exponential(x, y, lo: float, hi: float) -> tuple[float, float, float, float]:
    """(a, a_error, b, b_error) of y = a exp(-b x) fitted as a line in log y over
    lo <= x <= hi; two points give the line through them (errors NaN)."""
    x, y = np.ravel(np.asarray(x, float)), np.ravel(np.asarray(y, float))
    keep = (x >= lo) & (x <= hi) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if keep.sum() < 2:
        return (math.nan,) * 4
    if keep.sum() == 2:
        (slope, intercept), slope_error, intercept_error = np.polyfit(x[keep], np.log(y[keep]), 1), math.nan, math.nan
    else:
        (slope, intercept), covariance = np.polyfit(x[keep], np.log(y[keep]), 1, cov=True)
        slope_error, intercept_error = np.sqrt(np.diag(covariance))
    a = math.exp(intercept)
    return a, a * float(intercept_error), -float(slope), float(slope_error)


def mean_and_spread(values) -> tuple[float, float]:
    """Mean and standard deviation of the finite ``values`` (NaN, NaN if none)."""
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    return (float(values.mean()), float(values.std())) if values.size else (math.nan, math.nan)


def format_fit(value: float, error: float = math.nan) -> str:
    """'0.66 ± 0.01', '310 ± 20' (or 'n/a' for a fit that had too few points)."""
    if not np.isfinite(value):
        return "n/a"
    digits = 0 if abs(value) >= 100 else 2
    return f"{value:.{digits}f} ± {error:.{digits}f}" if np.isfinite(error) else f"{value:.{digits}f}"


def rho2_curves(stacked, label_suffix: dict | None = None) -> list:
    """One :class:`granjax.plot.Curve` of <rho^2>(t) per case of ``stacked``
    (the sticky case dotted and black, as in the paper's figures)."""
    from .plot import Curve

    label_suffix = label_suffix or {}
    curves = []
    for index, case in enumerate(stacked["case"].values):
        style = dict(color="black", linestyle=":", marker="none") if case == "sticky" else dict(color=f"C{index}")
        curves.append(Curve(stacked["time"].values, stacked["rho2"].sel(case=case).values,
                            f"{case}{label_suffix.get(case, '')}", style=style))
    return curves


def rho2_guide(times, fit_from: float, amplitude: float, exponent: float):
    """The t^(2/3) guide line, drawn 1.25x above the fitted sticky curve at the
    middle of the fit window (so both stay visible)."""
    from .plot import power_law_guide
    from .theory import STICKY_RHO2_EXPONENT

    middle = math.sqrt(fit_from * times[-1])
    return power_law_guide(times[times >= fit_from / 3], STICKY_RHO2_EXPONENT,
                           (middle, 1.25 * amplitude * middle**exponent), r"$t^{2/3}$")


CROSSOVER_THRESHOLD = 0.9
"""t_1: where granular <rho^2> falls below this fraction of the sticky one."""


def crossover_times(stacked, threshold: float = CROSSOVER_THRESHOLD) -> dict:
    """{case: :class:`granjax.theory.CrossoverTime`} of each granular case of
    :func:`run_cases`: where its <rho^2> falls below ``threshold`` times the
    sticky one, realization by realization (mean NaN if it never does)."""
    from .theory import crossover_time

    times = stacked["time"].values
    rho2 = stacked["rho2_per_realization"]
    sticky = rho2.sel(case="sticky").values
    return {case: crossover_time(times, rho2.sel(case=case).values, sticky, threshold)
            for case in stacked["case"].values if case != "sticky"}


def describe_gas(config: dict) -> str:
    """'sticky gas' or 'granular gas (r0 0.5, delta 0.01, sigma 3)' for titles."""
    if "delta" not in config:
        return "sticky gas"
    return f"granular gas (r0 {config['r0']:g}, delta {config['delta']:g}, sigma {config['sigma']:g})"


def time_curves(mean, variable: str, coordinate: str, collapse=None, *, log_binned: bool = False,
                minimum: float = 1.0, maximum=np.inf) -> tuple[list, list]:
    """Curves of ``variable`` against ``coordinate`` (``minimum`` <= values <=
    ``maximum``, a number or one per time) at each output time, and their
    collapse ``collapse(x, y, t, L(t)) -> (x', y')`` (one of the
    :mod:`granjax.theory` collapses; L the measured coarsening length).
    ``log_binned``: average over logarithmic bins first (P(rho), E(x), S(k))."""
    from .ensemble import log_bin
    from .plot import Curve

    curves, collapsed = [], []
    maximum = np.broadcast_to(maximum, mean["time"].shape)
    for index, t in enumerate(mean["time"].values):
        data = mean[variable].sel(time=t)
        x, y = data[coordinate].values.astype(float), data.values.astype(float)
        keep = (x >= minimum) & (x <= maximum[index])
        x, y = x[keep], y[keep]
        if log_binned:
            binned = log_bin(x, y)
            nonzero = binned.y > 0
            x, y = binned.x[nonzero], binned.y[nonzero]
        curves.append(Curve(x, y, f"t = {t:g}"))
        if collapse is not None:
            length = float(mean["coarsening_length"].sel(time=t)) if "coarsening_length" in mean else np.nan
            collapsed.append(Curve(*collapse(x, y, float(t), length)))
    return curves, collapsed
