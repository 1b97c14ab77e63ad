"""What the experiments share: the paper's models, ensembles run as resumable
pieces, the comparison runs of the paper's Sec. IV, stacked cases, and the
labels and curves their figures use.

On a cluster (:func:`run_experiments_on_cluster`) the experiments run in
rounds: each runs until it asks for a piece that is not computed yet, every
piece asked for in the round is computed at once as one set of tasks on the
cluster (every parameter set times every realization chunk), and the
experiments run again. The helpers that need several pieces (:func:`run_cases`,
:func:`comparison_ensembles`) ask for all of them before waiting, so a figure
with several deltas or sigmas uses the whole cluster at once.
"""

from __future__ import annotations

import contextvars
import hashlib
import json
import math
import time as wallclock
from pathlib import Path

import numpy as np
import xarray as xr

from ..dataset import attribute_value, merge_runs, open_dataset, write_netcdf
from ..ensemble import ensemble_mean, log_bin
from ..granular import GranularGas
from ..plot import Curve, power_law_guide
from ..restitution import velocity_dependent
from ..distributed import connect, parse_cluster
from ..errors import GranjaxError
from ..simulate import Output, SaveAt, simulate, simulate_many
from ..state import initial_state
from ..sticky import StickyGas
from ..theory import STICKY_RHO2_EXPONENT

PAPER_LENGTH = 20000
"""The paper's ring: L = N = 20000 (density 1, box length 1)."""


def granular_gas(r0: float, delta: float, sigma: float, elastic_velocity: float | None = None,
                 tc_time: float | None = None):
    """The paper's granular gas on the fastest exact engine, default collapse guard
    (with ``elastic_velocity`` or ``tc_time``: the regularized gas, :class:`granjax.GranularGas`)."""
    return GranularGas(velocity_dependent(r0, delta, sigma), elastic_velocity=elastic_velocity, tc_time=tc_time)


def sticky_gas():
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
    S3deltas and mntdel0.001 share. With ``config["piece_realizations"] = B``
    the run is pieces of B realizations each (realizations 0..B-1, B..2B-1, ...,
    merged bit for bit by :func:`granjax.merge_runs`), so that a run with fewer
    realizations first is the first pieces of a larger one."""
    realizations = int(config["realizations"])
    block = int(config.get("piece_realizations", realizations))
    if output_dir is None or block >= realizations:
        return _piece(model, config, times, observables, save_state, output_dir, 0, realizations)
    blocks = gathered(lambda first=first: _piece(model, config, times, observables, save_state, output_dir, first,
                                                 min(block, realizations - first))
                      for first in range(0, realizations, block))
    return merge_runs(blocks, [f"realizations {b['realization'].values[0]}-{b['realization'].values[-1]}"
                               for b in blocks], command=f"granjax run ({config['mode']}): pieces merged")


def _piece(model, config: dict, times, observables, save_state: bool, output_dir, first: int, realizations: int):
    """Realizations ``first`` .. ``first + realizations - 1`` of :func:`ensemble`."""
    length = int(config["length"])
    state = initial_state(config["seed"], length, float(length), realizations, first_realization=first)
    saveat = SaveAt(np.asarray(times, dtype=np.float64), observables, state=save_state)
    key = piece_key(model, length, int(config["seed"]), realizations, saveat, first)
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    sweep = _SWEEP.get()
    if output_dir is None:
        job = dict(model=model, state=state, saveat=saveat)
        return simulate(**job) if sweep is None else sweep.piece(digest, job)
    directory = Path(output_dir) / PIECES
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{digest}.nc"
    if path.exists():
        return open_dataset(path)
    job = dict(model=model, state=state, saveat=saveat, first_realization=first,
               attrs=dict(command=f"granjax run ({config['mode']}) piece {key}"),
               output=Output(path, checkpoint=directory / f"{digest}.checkpoint", resume=True))
    return simulate(**job) if sweep is None else sweep.piece(digest, job, keep=False)


def piece_key(model, n: int, seed: int, realizations: int, saveat: SaveAt, first_realization: int = 0) -> str:
    """What identifies a piece: the model and the engine that runs it here (whose
    bits it produces), the initial condition (its realizations) and what is saved."""
    first = {} if first_realization == 0 else dict(first_realization=first_realization)
    return json.dumps(dict(model=model.describe(), runtime=model.provenance(), n=n, seed=seed,
                           realizations=realizations, times=list(saveat.times),
                           observables=list(saveat.observables), save_state=saveat.state, **first), sort_keys=True)


def cached_ensemble(output_dir: Path, label: str, model, config: dict, times, observables="all"):
    """Ensemble mean of :func:`ensemble`, reused from ``output_dir`` when an earlier
    experiment of the same run already computed it with the same parameters
    (several figures share the sticky and granular comparison runs)."""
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


class _PiecesPending(Exception):
    """Raised inside an experiment on a cluster when it asks for pieces that the
    current round has not computed yet (caught by :func:`run_experiments_on_cluster`)."""


class _Sweep:
    """The pieces that the experiments of one cluster run ask for: computed ones
    (held in memory unless kept as files) and the ones still to compute."""

    def __init__(self, cluster):
        self.cluster = cluster
        self.pending = {}
        self.computed = {}

    def piece(self, digest: str, job: dict, keep: bool = True):
        """The dataset of ``job`` if this sweep computed it (``keep``: it has no
        file, so it is held here), else note the job and raise :class:`_PiecesPending`."""
        if digest in self.computed:
            return self.computed[digest]
        self.pending[digest] = (job, keep)
        raise _PiecesPending(digest)

    def compute(self) -> int:
        """Compute every pending piece as one set of tasks; returns how many."""
        digests = list(self.pending)
        datasets = simulate_many([self.pending[digest][0] for digest in digests], self.cluster)
        for digest, dataset in zip(digests, datasets):
            if self.pending[digest][1]:
                self.computed[digest] = dataset
        self.pending = {}
        return len(digests)


_SWEEP = contextvars.ContextVar("granjax_sweep", default=None)


def gathered(calls) -> list:
    """The results of ``calls`` (functions without arguments) in order. On a
    cluster every call asks for its pieces before any waits, so that they are
    computed together."""
    results, waiting = [], None
    for call in calls:
        try:
            results.append(call())
        except _PiecesPending as pending:
            waiting = pending
    if waiting is not None:
        raise waiting
    return results


def run_experiments_on_cluster(experiments, mode: str, output_dir: Path, cluster, report=print,
                               realizations: int | None = None) -> list[Path]:
    """Run ``experiments`` (:func:`granjax.paper.experiments.select`) into
    ``output_dir`` with their simulations on a Dask ``cluster``
    (:func:`granjax.distributed.connect`): in rounds, each computing every piece
    that the experiments ask for as one set of tasks (``realizations``:
    :meth:`granjax.paper.experiments.Experiment.config`)."""
    cluster = parse_cluster(cluster)
    experiments = list(experiments)
    for experiment in experiments:
        report(f"== {experiment.name} ({mode}): {experiment.summary}")
        if mode == "full":
            report(f"   expected cost: {experiment.expected_cost}")
    written = []
    start = wallclock.perf_counter()
    with connect(cluster) as connected:
        sweep = _Sweep(connected)
        token = _SWEEP.set(sweep)
        try:
            while experiments:
                waiting = []
                for experiment in experiments:
                    try:
                        paths = experiment.run(mode, output_dir, realizations)
                    except _PiecesPending:
                        waiting.append(experiment)
                        continue
                    report(f"== {experiment.name}: done after {wallclock.perf_counter() - start:.1f} s")
                    written += paths
                    for path in paths:
                        report(f"   wrote {path}")
                if waiting:
                    if not sweep.pending:
                        raise GranjaxError(f"{waiting[0].name} waits for a piece that no one asked for")
                    report(f"== simulating {len(sweep.pending)} piece(s) for {', '.join(e.name for e in waiting)} "
                           "on the cluster")
                    sweep.compute()
                experiments = waiting
        finally:
            _SWEEP.reset(token)
    return written


def write(dataset, output_dir: Path, filename: str, **attrs) -> Path:
    """Write ``dataset`` (with extra attributes, e.g. fitted exponents) as netCDF."""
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
# times 200-1600 (t * delta = 0.2-1.6; here a factor sqrt 2 apart, for local
# slopes in t). Quick mode keeps t * delta with a 4x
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
        granular=dict(length=PAPER_LENGTH, realizations=20,
                      times=(200.0, 283.0, 400.0, 566.0, 800.0, 1131.0, 1600.0), r0=0.5,
                      delta=0.001, sigma=3.0, seed=2),
    ),
)

COMPARISON_COST = (
    "shared sticky run (seconds) and granular run at sigma 3, delta 0.001, L = 20000 to t = 1600: "
    "5.6e8 collisions per realization, 20 realizations ~1.1e10 collisions: 1295 s on 2 cores (native engine, "
    "2026-12-20, shared with another run); computed once per output folder and reused by pmass, epgp, opgp, crho, "
    "dcorr, cvb, iia"
)


def _comparison_cases(config: dict) -> tuple:
    """((sticky model, its config), (granular model, its config)) of a :data:`COMPARISON` entry plus "mode"."""
    sticky_config = {**config["sticky"], "mode": config["mode"]}
    granular_config = {**config["granular"], "mode": config["mode"]}
    granular = granular_gas(granular_config["r0"], granular_config["delta"], granular_config["sigma"])
    return (sticky_gas(), sticky_config), (granular, granular_config)


def comparison_runs(config: dict, output_dir: Path, observables="all"):
    """((sticky raw dataset, its config), (granular raw dataset, its config)): the
    per-realization data of :func:`comparison_ensembles` (for jackknife errors)."""
    return tuple((ensemble(model, case, case["times"], observables, output_dir=output_dir), case)
                 for model, case in _comparison_cases(config))


def comparison_ensembles(config: dict, output_dir: Path, observables="all"):
    """((sticky mean, its config), (granular mean, its config)) of the shared
    comparison runs ``config`` (one of :data:`COMPARISON`, plus "mode"), cached
    in ``output_dir``."""
    cases = _comparison_cases(config)
    means = gathered([
        lambda model=model, case=case, label=label: cached_ensemble(
            output_dir, f"comparison_{config['mode']}_{label}", model, case, case["times"], observables)
        for label, (model, case) in zip(("sticky", "granular"), cases)
    ])
    return tuple((mean, case) for mean, (_, case) in zip(means, cases))


def run_cases(cases: dict, config: dict, times, observables="all", output_dir=None):
    """Ensemble means of several models on the same initial conditions and
    times, stacked along a ``case`` dimension (coordinates ``case`` and the
    models' parameters, NaN where a model has none). ``rho2_per_realization``
    keeps <rho^2> of every realization (for t_1 with an error bar). With
    ``output_dir`` each case is a resumable, shared piece (:func:`ensemble`)."""
    raws = gathered(lambda model=model: ensemble(model, config, times, observables, output_dir=output_dir)
                    for model in cases.values())
    means = [ensemble_mean(raw).assign(rho2_per_realization=raw["rho2"]) for raw in raws]
    stacked = xr.concat(means, dim=xr.Variable("case", list(cases)), combine_attrs="drop_conflicts")
    for key in ("r0", "delta", "sigma", "elastic_velocity"):
        values = [float(model.describe().get(key, np.nan)) for model in cases.values()]
        stacked = stacked.assign_coords({key: ("case", np.asarray(values))})
    return stacked.assign_attrs(combined_attrs(means, list(cases)))


def combined_attrs(datasets, labels) -> dict:
    """Global attributes of datasets stacked along a new dimension: the ones they
    share, plus ``history`` (each input's history, labelled), the summed
    ``wall_time_s`` and ``model`` = "several (see case)" where the models differ."""
    shared = {key: value for key, value in datasets[0].attrs.items()
              if all(key in ds.attrs and _same(ds.attrs[key], value) for ds in datasets[1:])}
    shared["history"] = "\n".join(f"[{label}] {ds.attrs.get('history', '')}" for label, ds in zip(labels, datasets))
    shared["wall_time_s"] = float(sum(float(ds.attrs.get("wall_time_s", 0.0)) for ds in datasets))
    shared.setdefault("model", "several (see case)")
    shared.setdefault("title", "granjax simulations: " + ", ".join(map(str, labels)))
    return shared


def _same(a, b) -> bool:
    return bool(np.array_equal(np.asarray(a), np.asarray(b))) if np.ndim(a) or np.ndim(b) else a == b


def rho2_curves(stacked, label_suffix: dict | None = None) -> list:
    """One :class:`granjax.plot.Curve` of <rho^2>(t) per case of ``stacked``
    (the sticky case dotted and black, as in the paper's figures)."""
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
    middle = math.sqrt(fit_from * times[-1])
    return power_law_guide(times[times >= fit_from / 3], STICKY_RHO2_EXPONENT,
                           (middle, 1.25 * amplitude * middle**exponent), r"$t^{2/3}$")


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
