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
import os
import time as _clock

import numpy as np
import xarray as xr

from . import dataset
from . import observables as _observables
from . import checkpoint as _checkpoint
from . import locks, resources, validate
from ._progress import progress_bar
from ._plan import MAX_BOXES_PER_PARTICLE, ChunkState, Plan, PreparedRun, state_hash
from .distributed import parse_cluster, refuse_cluster_checkpoint, run_on_cluster
from .errors import InputError
from .model import Model, check_model
from .state import State
from .x64 import require_x64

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


def _prepare(model, state, saveat, realization_chunk, first_realization, attrs, output) -> PreparedRun:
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
    plan = Plan.build(model, state, saveat, realization_chunk, first_realization)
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
    return PreparedRun(plan, dict(attrs or {}), output)


def _run(plan: Plan, resumed, checkpoint, progress):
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
                current, counts = plan.initial_chunk(c), np.zeros(rows.stop - rows.start, np.int64)
            elif current is None:
                chunk = ChunkState.of_checkpoint(resumed)
                current, counts = chunk.state(plan.state.length), chunk.collisions
            current, counts, measured = plan.work.unit(current, rows, times[j], counts)
            plan.store(results, unit, measured)
            bar.set_postfix_str(f"t={times[j]:g}, realizations {rows.start}-{rows.stop - 1}", refresh=False)
            if checkpoint is not None:
                plan.save_unit(checkpoint, unit + 1, current, counts, previous + _clock.perf_counter() - started,
                               measured)
            bar.update()
    return results, previous + _clock.perf_counter() - started


__all__ = ["MAX_BOXES_PER_PARTICLE", "Output", "SaveAt", "simulate", "simulate_many", "state_hash"]
