"""Run a model through a list of output times and collect the paper's statistics.

:class:`SaveAt` says what to save (output times, observables, number of boxes,
the particle state); :func:`simulate` advances every realization exactly to each
output time (``model.evolve``), measures on the device, moves the
results to the host and returns them as an :class:`xarray.Dataset` with dims
``(realization, time, ...)`` and provenance attributes (docs/datasets.md).

Long runs are cut into work units, one realization chunk advanced to one output
time, in the order chunk-major, time-minor. The progress bar advances and the
optional checkpoint (:mod:`granjax.checkpoint`) is written between units, never
inside a compiled call; a killed run loses at most the unit in progress and
``resume=True`` continues it to bits identical to an uninterrupted run (the
engines are deterministic in (state, t), and realization r's initial condition
does not depend on the chunking). With ``cluster`` the same units run on a Dask
cluster (:mod:`granjax.distributed`), every chunk at once.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import time as _clock

import jax
import numpy as np
import xarray as xr

from . import dataset
from ._version import __version__
from . import observables as _observables
from . import checkpoint as _checkpoint
from . import locks, resources, validate
from ._progress import progress_bar
from .distributed import parse_cluster, refuse_cluster_checkpoint, run_on_cluster
from .errors import InelasticCollapseError, InputError, ResourceError
from .model import Model, check_model
from .state import State
from .x64 import require_x64

MAX_BOXES_PER_PARTICLE = 16
"""Box-count cap: at most 16 boxes per particle (M <= 16 N). Finer boxes hold
almost only 0 or 1 particles and cost memory (R x M per correlation)."""

_VARIABLE_ATTRS = dict(
    collisions=dict(
        long_name="cumulative number of collisions since the initial state (sticky gas: merges)",
        units="1",
    ),
    position=dict(long_name="particle position wrapped into [0, L)", units="l0"),
    velocity=dict(long_name="particle velocity", units="v0"),
    last_collision=dict(long_name="time of the particle's last collision (-inf: none yet), the TC model's memory",
                        units="t0"),
)
# fingerprint entries that provenance() records itself (versions, model.describe())
_NOT_RUN_ATTRS = ("granjax_version", "jax_version", "model", "runtime")
_COORDINATE_ATTRS = dict(
    _observables.COORDINATE_ATTRS,
    realization=dict(long_name="global realization index (random initial condition: drawn from "
                               "fold_in(PRNGKey(seed), realization))", units="1"),
    time=dict(long_name="time", units="t0", axis="T"),
    particle=dict(long_name="particle label (ring order at the initial time)", units="1"),
)


@dataclasses.dataclass(frozen=True)
class SaveAt:
    """What to save. ``times``: output times, finite and strictly increasing;
    ``observables``: "all", "a,b" or a list of names (:data:`observables.ALL`);
    ``boxes``: number M of equal boxes the ring is cut into (None: M = N);
    ``state``: also save wrapped positions and velocities; ``rho_max``: largest
    box occupation in P(rho) (None: the observables' default);
    ``velocity_max``, ``velocity_bins``: the grid of ``velocity_histogram``
    (bins of width 2 velocity_max / velocity_bins on [-velocity_max, velocity_max])."""

    times: tuple
    observables: tuple = "all"
    boxes: int | None = None
    state: bool = False
    rho_max: int | None = None
    velocity_max: float = _observables.DEFAULT_VELOCITY_MAX
    velocity_bins: int = _observables.DEFAULT_VELOCITY_BINS

    def __post_init__(self):
        object.__setattr__(self, "times", tuple(float(t) for t in validate.output_times(self.times)))
        object.__setattr__(self, "observables", _observables.resolve_names(self.observables))
        object.__setattr__(self, "boxes", validate.optional_integer("boxes", self.boxes, 1))
        object.__setattr__(self, "state", validate.flag("state", self.state))
        object.__setattr__(self, "rho_max", validate.optional_integer("rho_max", self.rho_max, 0))
        object.__setattr__(self, "velocity_max", validate.positive_number("velocity_max", self.velocity_max))
        object.__setattr__(self, "velocity_bins", validate.integer("velocity_bins", self.velocity_bins, 1))

    def measure(self, state: State, boxes: int) -> dict:
        """The observables of ``state`` (on the device), with this object's options."""
        return _observables.measure(state, self.observables, boxes, self.rho_max, self.velocity_max,
                                    self.velocity_bins)


@dataclasses.dataclass(frozen=True)
class Output:
    """Where a run goes on disk. ``path``: write the netCDF file there
    (atomically; ``overwrite`` to replace an existing one); ``checkpoint``: path of
    a sidecar written after every work unit (an existing one is an error unless
    ``resume``, which continues it; a missing one starts afresh). Once ``path`` is
    written the checkpoint is deleted."""

    path: str | os.PathLike | None = None
    checkpoint: str | os.PathLike | None = None
    resume: bool = False
    overwrite: bool = False

    def __post_init__(self):
        for name in ("path", "checkpoint"):
            value = getattr(self, name)
            object.__setattr__(self, name, None if value is None else os.fspath(value))
        validate.flag("resume", self.resume)
        validate.flag("overwrite", self.overwrite)
        if self.path is None and self.checkpoint is None:
            raise InputError("Output needs a path, a checkpoint or both")
        if (self.path is not None and self.checkpoint is not None
                and os.path.abspath(self.checkpoint) == os.path.abspath(self.path)):
            raise InputError(f"{self.checkpoint}: the checkpoint and the output must be different paths")


def simulate(model: Model, state: State, saveat: SaveAt, *, realization_chunk: int | None = None,
             first_realization: int = 0, progress: bool | None = None, attrs: dict | None = None,
             output: Output | None = None, cluster=None) -> xr.Dataset:
    """Evolve ``state`` under ``model`` to each output time of ``saveat`` and measure.

    Science: ``model`` (:class:`granjax.StickyGas`, :class:`granjax.GranularGas`),
    the initial ``state`` and what to save, :class:`SaveAt`.
    Execution: ``realization_chunk``: at most this many realizations at a time
    (None: all; the results do not depend on it); ``first_realization``: global
    index of row 0 of ``state`` (the ``realization`` coordinate), for runs that
    split one ensemble over several processes; ``progress``: True/False, None for
    a bar on a terminal only; ``attrs``: extra global attributes (seed, the
    command line in ``command``, ...).
    Files: ``output`` (:class:`Output`): the netCDF file and the checkpoint.
    Scale-out: ``cluster``: None (this process), ``"local"``, ``"local:W"`` (W
    worker processes on this machine), a scheduler address ``"tcp://HOST:PORT"``,
    a scheduler file, or a ``dask.distributed.Client``; the result is the same,
    bit for bit (:mod:`granjax.distributed`, docs/scaling.md).
    All input is validated before any computation and before any file is touched.
    """
    if cluster is not None:
        job = dict(model=model, state=state, saveat=saveat, realization_chunk=realization_chunk,
                   first_realization=first_realization, attrs=attrs, output=output)
        return simulate_many([job], cluster, progress=progress)[0]
    run = _prepare(model, state, saveat, realization_chunk, first_realization, attrs, output)
    resources.check_run(model, state, saveat, run.plan.chunk, output)
    with locks.hold(*run.paths):
        resumed = None
        if run.checkpoint is not None and os.path.exists(run.checkpoint):
            refuse_cluster_checkpoint(run.checkpoint)
            resumed = _checkpoint.load(run.checkpoint, run.plan.parameters)
        results, wall_time = _run(run.plan, resumed, run.checkpoint, progress)
        return run.finish(results, wall_time, resumed is not None, _checkpoint.remove)


SIMULATE_ARGUMENTS = ("model", "state", "saveat", "realization_chunk", "first_realization", "attrs", "output")


def simulate_many(jobs, cluster, *, progress: bool | None = None) -> list[xr.Dataset]:
    """Run several simulations at once on a Dask ``cluster`` (as in
    :func:`simulate`, or a connected :class:`granjax.distributed.Cluster`): one
    set of tasks, every chunk of every job, for the whole cluster (a parameter
    sweep). Each job is a dict of :func:`simulate` arguments: ``model``,
    ``state``, ``saveat`` and optionally ``realization_chunk`` (None on a cluster:
    a worker's engine threads, 1 for ``local``), ``first_realization``, ``attrs``,
    ``output``. Every job is validated before anything runs; each job's file is
    written when its last unit returns. Returns the datasets in job order."""
    spec = parse_cluster(cluster)
    runs = []
    for job in jobs:
        unknown = sorted(set(job) - set(SIMULATE_ARGUMENTS))
        missing = [name for name in SIMULATE_ARGUMENTS[:3] if name not in job]
        if unknown or missing:
            raise InputError(f"a job is a dict of simulate() arguments; unknown: {', '.join(unknown) or 'none'}, "
                             f"missing: {', '.join(missing) or 'none'}")
        chunk = job.get("realization_chunk")
        runs.append(_prepare(job["model"], job["state"], job["saveat"], spec.default_chunk if chunk is None else chunk,
                             job.get("first_realization", 0), job.get("attrs"), job.get("output")))
        resources.check_run(job["model"], job["state"], job["saveat"], runs[-1].plan.chunk, job.get("output"),
                            remote=True)
    with locks.hold(*(path for run in runs for path in run.paths)):
        return run_on_cluster(runs, spec, progress)


@dataclasses.dataclass
class _Run:
    """A validated :func:`simulate` call: the plan and where its results go."""

    plan: _Plan
    attrs: dict
    output: Output | None

    @property
    def checkpoint(self) -> str | None:
        return None if self.output is None else self.output.checkpoint

    @property
    def paths(self) -> tuple:
        """The files this run writes (one writer each: :func:`granjax.locks.hold`)."""
        return () if self.output is None else (self.output.path, self.output.checkpoint)

    def finish(self, results: dict, wall_time: float, resumed: bool, remove_checkpoint) -> xr.Dataset:
        """The dataset of the completed run, written to its output (then
        ``remove_checkpoint`` deletes its checkpoint)."""
        ds = _dataset(self.plan, results, self.attrs, wall_time, resumed)
        output = self.output
        if output is not None and output.path is not None:
            try:
                dataset.write_netcdf(ds, output.path, output.overwrite)
            except ResourceError as error:
                kept = ("no checkpoint was kept, so the run must be repeated" if output.checkpoint is None else
                        f"every completed unit is kept in the checkpoint {output.checkpoint}: the same run with "
                        "resume=True (--resume) writes it without computing again")
                raise ResourceError(f"{error}; {kept}") from error
            if output.checkpoint is not None:
                remove_checkpoint(output.checkpoint)
        return ds


def _prepare(model, state, saveat, realization_chunk, first_realization, attrs, output) -> _Run:
    """Validate a :func:`simulate` call; an existing checkpoint must come with ``resume``."""
    require_x64()
    check_model(model)
    if not isinstance(state, State):
        raise InputError(f"state must be a granjax State; got {type(state).__name__}")
    if not isinstance(saveat, SaveAt):
        raise InputError(f"saveat must be a granjax.SaveAt (e.g. SaveAt(times=(1.0, 10.0))); got "
                         f"{type(saveat).__name__}")
    if output is not None and not isinstance(output, Output):
        raise InputError(f"output must be a granjax.Output; got {type(output).__name__}")
    first_realization = validate.integer("first_realization", first_realization, 0)
    plan = _Plan.build(model, state, saveat, realization_chunk, first_realization)
    if output is not None and output.path is not None:
        dataset.check_output_path(output.path, output.overwrite)
    checkpoint = None if output is None else output.checkpoint
    if checkpoint is not None:
        if os.path.exists(checkpoint):
            if not output.resume:
                locks.refuse_if_held(checkpoint)
                raise InputError(
                    f"{checkpoint}: a checkpoint exists; resume it (resume=True, --resume) or delete it"
                )
        else:
            dataset.check_output_path(checkpoint)
    return _Run(plan, dict(attrs or {}), output)


@dataclasses.dataclass(frozen=True)
class _Work:
    """What advancing and measuring a chunk needs (a cluster worker gets this,
    not the whole initial state). ``first_realization``: global index of row 0."""

    model: object
    saveat: SaveAt
    boxes: int
    first_realization: int = 0

    def unit(self, state: State, rows: slice, t: float, counts: np.ndarray):
        """One work unit: the chunk ``state`` (rows ``rows``) advanced to ``t``
        and measured. Returns the new state, the cumulative collisions and the
        measurements (``collisions`` included)."""
        state, collisions = _advance(self, state, rows, t)
        counts = counts + np.asarray(collisions).astype(np.int64)
        measured = _measure(self, state)
        measured["collisions"] = counts
        return state, counts, measured


@dataclasses.dataclass(frozen=True)
class _Plan:
    """A validated run: model, initial state, what to save, chunking, schema."""

    model: object
    state: State
    saveat: SaveAt
    boxes: int
    chunk: int
    specs: dict
    parameters: dict
    first_realization: int = 0

    @classmethod
    def build(cls, model, state, saveat, realization_chunk, first_realization: int = 0):
        n, r = state.particles, state.realizations
        start = float(np.max(np.asarray(state.time)))
        if saveat.times[0] < start:
            raise InputError(f"output times must be >= the initial time {start:g}; got {saveat.times[0]:g}")
        boxes = n if saveat.boxes is None else saveat.boxes
        if boxes > MAX_BOXES_PER_PARTICLE * n:
            raise InputError(f"boxes must be <= {MAX_BOXES_PER_PARTICLE} N = {MAX_BOXES_PER_PARTICLE * n}; got {boxes}")
        chunk = r if realization_chunk is None else min(validate.integer("realization_chunk", realization_chunk, 1), r)
        specs = _observables.schema(saveat.observables, n, state.length, boxes, saveat.rho_max,
                                    saveat.velocity_max, saveat.velocity_bins)
        parameters = dict(
            granjax_version=__version__, jax_version=jax.__version__, model=model.describe(),
            runtime=model.provenance(),
            n=n, length=float(state.length), realizations=r, initial_state_sha256=state_hash(state),
            times=list(saveat.times), observables=list(saveat.observables), boxes=boxes,
            rho_max=saveat.rho_max, velocity_max=saveat.velocity_max, velocity_bins=saveat.velocity_bins,
            save_state=saveat.state, realization_chunk=chunk,
        )
        return cls(model, state, saveat, boxes, chunk, specs, parameters, first_realization)

    @property
    def work(self) -> _Work:
        return _Work(self.model, self.saveat, self.boxes, self.first_realization)

    @property
    def units(self) -> int:
        return self.chunks * len(self.saveat.times)

    @property
    def chunks(self) -> int:
        return -(-self.state.realizations // self.chunk)

    def rows(self, c: int) -> slice:
        return slice(c * self.chunk, min(self.state.realizations, (c + 1) * self.chunk))

    def store(self, results: dict, unit: int, measured: dict) -> None:
        """Put one unit's measurements into the (R, T, ...) host arrays ``results``."""
        c, j = divmod(unit, len(self.saveat.times))
        for name, value in measured.items():
            if name not in results:
                results[name] = np.zeros((self.state.realizations, len(self.saveat.times)) + value.shape[1:],
                                         value.dtype)
            results[name][self.rows(c), j] = value

    def save_unit(self, path, done: int, state: State, counts, wall_time: float, measured: dict,
                  parameters: dict | None = None) -> None:
        """Checkpoint at ``path`` that ``done`` units are complete: the last one's
        measurements, the state and cumulative collisions of its chunk, the wall
        time so far, under ``parameters`` (default: the run's)."""
        position, velocity, time, last = state.to_host()
        _checkpoint.save(path, _checkpoint.Checkpoint(
            self.parameters if parameters is None else parameters, done, position, velocity, time, counts,
            wall_time, last_collision=last,
        ), measured)


def state_hash(state: State) -> str:
    """SHA-256 over the initial positions, velocities, times and the ring length."""
    digest = hashlib.sha256(np.float64(state.length).tobytes())
    for array in (state.position, state.velocity, state.time):
        digest.update(np.ascontiguousarray(np.asarray(array, np.float64)).tobytes())
    return digest.hexdigest()


def _run(plan: _Plan, resumed, checkpoint, progress):
    """The work-unit loop; returns the host results and the total wall time."""
    times = plan.saveat.times
    results = {}
    done = resumed.done if resumed is not None else 0
    previous = resumed.wall_time if resumed is not None else 0.0
    started = _clock.perf_counter()
    for unit, measured in enumerate(resumed.units if resumed is not None else ()):
        plan.store(results, unit, measured)
    current = counts = None
    with progress_bar(plan.units, done, progress) as bar:
        for unit in range(done, plan.units):
            c, j = divmod(unit, len(times))
            rows = plan.rows(c)
            if j == 0:
                current = _rows(plan.state, rows)
                counts = np.zeros(rows.stop - rows.start, np.int64)
            elif current is None:
                current = State.of_arrays(resumed.position, resumed.velocity, resumed.time, plan.state.length,
                                          resumed.last_collision)
                counts = resumed.collisions
            current, counts, measured = plan.work.unit(current, rows, times[j], counts)
            plan.store(results, unit, measured)
            bar.set_postfix_str(f"t={times[j]:g}, realizations {rows.start}-{rows.stop - 1}", refresh=False)
            if checkpoint is not None:
                plan.save_unit(checkpoint, unit + 1, current, counts, previous + _clock.perf_counter() - started,
                               measured)
            bar.update()
    return results, previous + _clock.perf_counter() - started


def _advance(work: _Work, state: State, rows: slice, t: float):
    """``evolve`` one chunk to ``t``; a collapse is reported with the global realization index."""
    try:
        return work.model.evolve(state, t)
    except InelasticCollapseError as error:
        realization = work.first_realization + rows.start + error.realization
        raise InelasticCollapseError(
            f"{error} (global realization {realization}, on the way to output time {t:g}; "
            "results up to the previous output time are in the checkpoint, if any)",
            realization, error.time, error.collisions,
        ) from error


def _rows(state: State, rows: slice) -> State:
    if rows == slice(0, state.realizations):
        return state
    return state.rows(rows)


def _measure(work: _Work, state: State) -> dict:
    """Observables (and the wrapped state) of one chunk at one time, on the host.

    Each realization is measured alone, by one executable for shape (1, N): XLA's
    batched FFTs and fusions round differently with the batch size and the row's
    place in it (1 ulp in C_rhorho and S_rhorho seen on CPU), and this keeps every
    result independent of the realization chunking."""
    saveat = work.saveat
    rows = [saveat.measure(_rows(state, slice(r, r + 1)), work.boxes) for r in range(state.realizations)]
    rows = jax.device_get(rows)
    values = {name: np.concatenate([row[name] for row in rows]) for name in saveat.observables}
    if saveat.state:
        values.update(jax.device_get(dict(position=state.wrapped_position(), velocity=state.velocity)))
        if state.last_collision is not None:
            values["last_collision"] = np.asarray(state.last_collision)
    return values


def _dataset(plan: _Plan, results: dict, attrs: dict, wall_time: float, resumed: bool) -> xr.Dataset:
    """Assemble the CF-style dataset: dims (realization, time, ...), every
    dimension with a coordinate, provenance in the global attributes."""
    state, saveat, first_realization = plan.state, plan.saveat, plan.first_realization
    attrs = dict(attrs)
    coords = dict(
        realization=("realization", first_realization + np.arange(state.realizations, dtype=np.int64),
                     _COORDINATE_ATTRS["realization"]),
        time=("time", np.asarray(saveat.times, np.float64), _COORDINATE_ATTRS["time"]),
    )
    variables = {}
    for name, spec in plan.specs.items():
        for dim, values in spec.coords.items():
            coords.setdefault(dim, (dim, np.asarray(values), _COORDINATE_ATTRS[dim]))
        variables[name] = (("realization", "time", *spec.dims), results[name], dict(spec.attrs))
    variables["collisions"] = (("realization", "time"), results["collisions"], _VARIABLE_ATTRS["collisions"])
    if saveat.state:
        coords["particle"] = ("particle", np.arange(state.particles, dtype=np.int64), _COORDINATE_ATTRS["particle"])
        for name in ("position", "velocity", "last_collision"):
            if name in results:
                variables[name] = (("realization", "time", "particle"), results[name], _VARIABLE_ATTRS[name])
    command = attrs.pop("command", None)
    title = attrs.pop("title", None)
    parameters = {key: value for key, value in plan.parameters.items() if key not in _NOT_RUN_ATTRS}
    parameters.update(observables=",".join(saveat.observables), times=np.asarray(saveat.times),
                      first_realization=first_realization, resumed=resumed, **attrs)
    ds = xr.Dataset(variables, coords=coords)
    ds.attrs = dataset.provenance(plan.model, title=title, command=command, wall_time=wall_time, **parameters)
    return ds


__all__ = ["Output", "SaveAt", "simulate", "simulate_many", "state_hash"]
