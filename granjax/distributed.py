"""One ensemble over many processes: on a Dask cluster, or as separate jobs merged afterwards.

A cluster run (``simulate(..., cluster=SPEC)``, ``granjax simulate --cluster SPEC``)
is cut into the checkpoint's work units, one realization chunk advanced to one
output time. The client submits the next unit of each chunk as soon as the
previous one returns the chunk's state, so every chunk advances at once on the
cluster. A unit's inputs are plain arrays inside its task: a worker that dies
(killed, out of memory) loses only the unit it was running, and Dask runs that
unit again elsewhere from the same inputs. The engines are deterministic in
(state, t) and each realization is measured alone, so the result is the
single-process result, bit for bit.

The client keeps the checkpoint: a directory with one standard checkpoint
(:mod:`granjax.checkpoint`) per realization chunk, ``chunk-<c>``, written after
each unit of that chunk; a killed client resumes with ``resume=True`` and runs
only the missing units. :func:`granjax.simulate_many` runs several simulations
as one set of tasks (a parameter sweep).

Job arrays without Dask: blocks of one ensemble (``first_realization``) run
anywhere and are joined by :func:`granjax.merge_runs` (``granjax merge``).

Dask is the optional extra ``granjax[distributed]``; it is imported only here,
and only when a cluster is asked for.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import importlib
import importlib.util
import os
import pickle
import re
import sys
import time as _clock
import uuid

import numpy as np
import xarray as xr

from . import checkpoint as _checkpoint
from . import validate
from .errors import GranjaxError, InelasticCollapseError, InputError, ResourceError
from ._progress import progress_bar
from .resources import available_cores
from ._plan import ChunkState
from .x64 import enable_x64

INSTALL_HINT = "pip install 'granjax[distributed]'"
CHUNK_PREFIX = "chunk-"


def _dask():
    """The ``distributed`` package, or one :class:`InputError` that says what to install."""
    try:
        return importlib.import_module("distributed")
    except ImportError:
        raise InputError(f"a cluster needs Dask (dask.distributed), which is not installed: {INSTALL_HINT}") from None


# -- cluster specifications --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Cluster:
    """A cluster to run on: ``workers`` processes of an embedded LocalCluster, a
    scheduler ``address`` or a ``scheduler_file``; ``client``, once connected
    (:func:`connect`), the ``dask.distributed.Client`` (pass this object as
    ``cluster`` to run many simulations on one connection)."""

    text: str
    workers: int | None = None
    address: str | None = None
    scheduler_file: str | None = None
    client: object = None

    @property
    def engine_threads(self) -> int | None:
        """Native-engine threads per unit: a local worker's share of this machine's
        cores; None: each worker's share of its host (:func:`_host_share`)."""
        return None if self.workers is None else max(1, available_cores() // self.workers)

    @property
    def default_chunk(self) -> int:
        """Realizations per chunk when none is given: enough for one unit to keep
        a worker's engine threads busy."""
        return self.engine_threads or 1


def parse_cluster(cluster) -> Cluster:
    """``"local"``, ``"local:W"``, ``"tcp://HOST:PORT"`` (any ``scheme://``), the
    path of a scheduler file, a ``dask.distributed.Client`` or a :class:`Cluster`."""
    dask_distributed = _dask()
    if isinstance(cluster, Cluster):
        return cluster
    if isinstance(cluster, dask_distributed.Client):
        return Cluster(f"client of {cluster.scheduler.address}", client=cluster)
    if not isinstance(cluster, str):
        raise InputError(f"cluster must be a string (local, local:W, tcp://HOST:PORT, a scheduler file) or a "
                         f"dask.distributed.Client; got {type(cluster).__name__}")
    text = cluster.strip()
    if text == "local":
        return Cluster(text, workers=available_cores())
    if text.startswith("local:"):
        count = text.split(":", 1)[1]
        if not count.isdigit():
            raise InputError(f"cluster local:W needs a whole number of workers W >= 1; got {text!r}")
        return Cluster(text, workers=validate.integer("the number of workers", int(count), 1))
    if "://" in text:
        return Cluster(text, address=text)
    if os.path.isfile(text):
        return Cluster(text, scheduler_file=text)
    raise InputError(f"cluster must be local, local:W, a scheduler address tcp://HOST:PORT or an existing "
                     f"scheduler file; got {text!r}")


def _worker_environment(threads: int) -> dict:
    """Environment of a local worker: as many XLA host devices as its engine threads."""
    flags = re.sub(r"--xla_force_host_platform_device_count=\S*", "", os.environ.get("XLA_FLAGS", ""))
    return dict(XLA_FLAGS=f"{flags} --xla_force_host_platform_device_count={threads}".strip())


@contextlib.contextmanager
def connect(cluster):
    """The connected :class:`Cluster` for ``cluster`` (:func:`parse_cluster`;
    its ``client`` is the ``dask.distributed.Client``). An embedded LocalCluster
    (``local``, ``local:W``: W worker processes of one task slot each) starts
    here and shuts down on exit; a connected cluster or a Client passed in is
    used as it is and stays open."""
    spec = parse_cluster(cluster)
    if spec.client is not None:
        yield spec
        return
    dask_distributed = _dask()
    if spec.workers is not None:
        local = dask_distributed.LocalCluster(n_workers=spec.workers, threads_per_worker=1, processes=True,
                                              dashboard_address=":0", env=_worker_environment(spec.engine_threads))
        with local, dask_distributed.Client(local, set_as_default=False) as client:
            yield dataclasses.replace(spec, client=client)
        return
    target = dict(address=spec.address) if spec.address else dict(scheduler_file=spec.scheduler_file)
    try:
        client = dask_distributed.Client(**target, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as error:
        raise InputError(f"cannot reach the Dask scheduler {spec.text}: {error} (is it running? is the address "
                         "right?)") from None
    with client:
        yield dataclasses.replace(spec, client=client)


def _describe(client, spec: Cluster) -> str:
    """The cluster as a provenance attribute."""
    info = client.scheduler_info()
    workers = info.get("workers", {})
    slots = sum(int(worker.get("nthreads", 1)) for worker in workers.values())
    kind = "LocalCluster" if spec.workers is not None else "scheduler"
    threads = (f"{spec.engine_threads} engine thread(s) per unit" if spec.engine_threads is not None
               else "engine threads per unit: a host's cores over its task slots")
    return f"dask.distributed {kind} {info.get('address', '?')}: {len(workers)} workers, {slots} task slots, {threads}"


def _announce_dashboard(client, spec: Cluster) -> None:
    """Print the dashboard's address (an embedded cluster has one only with bokeh installed)."""
    if spec.workers is not None and importlib.util.find_spec("bokeh") is None:
        return
    if "dashboard" in client.scheduler_info().get("services", {}):
        print(f"granjax: Dask dashboard at {client.dashboard_link}", file=sys.stderr)


# -- what runs on a worker ---------------------------------------------------------------------------------------


def _host_share() -> int:
    """Native-engine threads for one task slot of this worker: its host's cores
    over the task slots of all workers on the host (dask-jobqueue, for one,
    starts one worker process per core)."""
    dask_distributed = _dask()
    worker = dask_distributed.get_worker()
    workers = dask_distributed.get_client().scheduler_info()["workers"].values()
    slots = sum(int(info["nthreads"]) for info in workers if info["host"] == worker.ip)
    return max(1, available_cores() // max(1, slots, worker.state.nthreads))


def _on_this_worker(model, threads: int | None):
    """``model`` on ``threads`` threads where it runs threads of its own and
    leaves their number to the machine (None: this worker's share of its host,
    :func:`_host_share`); the model adapts itself (``with_threads``)."""
    if not model.own_threads:
        return model
    return model.with_threads(_host_share() if threads is None else threads)


@dataclasses.dataclass(frozen=True)
class _Failure:
    """A granjax error raised on a worker, in a form that crosses processes
    (exceptions with extra constructor arguments do not unpickle)."""

    kind: type
    message: str
    details: tuple = ()

    @classmethod
    def of(cls, error: GranjaxError) -> _Failure:
        details = (error.realization, error.time, error.collisions) if isinstance(error, InelasticCollapseError) else ()
        return cls(type(error), str(error), details)

    def error(self) -> GranjaxError:
        return self.kind(self.message, *self.details)


def _unit_task(work: bytes, chunk: ChunkState, length: float, rows: slice, t: float, threads: int | None):
    """One work unit on a worker: ``chunk`` advanced to ``t`` and measured by
    ``work`` (a pickled ``granjax.simulate`` work description, unpickled only
    after float64 is on: its model holds float64 JAX arrays). Returns (the chunk
    after the unit, the measurements) or a :class:`_Failure`."""
    enable_x64()
    work = pickle.loads(work)
    work = dataclasses.replace(work, model=_on_this_worker(work.model, threads))
    state = chunk.state(length)
    try:
        state, counts, measured = work.unit(state, rows, t, chunk.collisions)
    except GranjaxError as error:
        return _Failure.of(error)
    return ChunkState.of(state, counts), measured


# -- the client side ---------------------------------------------------------------------------------------------


def refuse_cluster_checkpoint(path) -> None:
    """:class:`InputError` when ``path`` is the checkpoint of a cluster run (a
    single-process run cannot continue it)."""
    if os.path.isdir(path) and any(name.startswith(CHUNK_PREFIX) for name in os.listdir(path)):
        raise InputError(f"{path}: the checkpoint of a cluster run; resume it on a cluster (cluster=..., "
                         "--cluster SPEC, any cluster) or delete it")


def _remove_checkpoint(path) -> None:
    """Delete a cluster checkpoint: each chunk's files, then the directory if empty."""
    if not os.path.isdir(path):
        return
    for name in os.listdir(path):
        if name.startswith(CHUNK_PREFIX):
            _checkpoint.remove(os.path.join(path, name))
    with contextlib.suppress(OSError):
        os.rmdir(path)


class _ClusterRun:
    """One validated :func:`granjax.simulate` call (``run``: its plan, attributes
    and output) on a cluster: the next unit of each chunk, the chunk
    checkpoints and the host results."""

    def __init__(self, run):
        self.run = run
        self.plan = plan = run.plan
        self.work = pickle.dumps(dataclasses.replace(plan.work, model=plan.model.resolved()))
        self.results = {}
        self.done = [0] * plan.chunks
        self.chunks = {}
        self.previous_wall_time = 0.0
        self.resumed = False
        self.dataset = None
        self.key = uuid.uuid4().hex[:8]
        self._resume()

    @property
    def times(self):
        return self.plan.saveat.times

    @property
    def completed(self) -> int:
        return sum(self.done)

    @property
    def finished(self) -> bool:
        return self.completed == self.plan.units

    def _chunk_checkpoint(self, c: int) -> str:
        return os.path.join(self.run.checkpoint, f"{CHUNK_PREFIX}{c:06d}")

    def _parameters(self, c: int) -> dict:
        return dict(self.plan.parameters, chunk=c)

    def _resume(self) -> None:
        path = self.run.checkpoint
        if path is None or not os.path.exists(path):
            return
        if not os.path.isdir(path) or os.path.exists(os.path.join(path, _checkpoint.PROGRESS)):
            raise InputError(f"{path}: the checkpoint of a single-process run; resume it without a cluster or "
                             "delete it")
        expected = {os.path.basename(self._chunk_checkpoint(c)) for c in range(self.plan.chunks)}
        strangers = sorted(set(os.listdir(path)) - expected)
        if strangers:
            raise InputError(f"{path}: {strangers[0]} is not part of a cluster checkpoint of this run "
                             "(another chunking?); delete the checkpoint or rerun with the original parameters")
        for c in range(self.plan.chunks):
            if not os.path.exists(self._chunk_checkpoint(c)):
                continue
            saved = _checkpoint.load(self._chunk_checkpoint(c), self._parameters(c))
            if saved is None:
                continue
            for j, measured in enumerate(saved.units):
                self.plan.store(self.results, c * len(self.times) + j, measured)
            self.done[c] = saved.done
            self.chunks[c] = ChunkState.of_checkpoint(saved)
            self.previous_wall_time = max(self.previous_wall_time, saved.wall_time)
            self.resumed = True

    def next_unit(self, c: int):
        """(time index, task arguments) of chunk ``c``'s next unit, or None when it is done."""
        j = self.done[c]
        if j == len(self.times):
            self.chunks.pop(c, None)
            return None
        rows = self.plan.rows(c)
        if j == 0:
            self.chunks[c] = ChunkState.of(self.plan.initial_chunk(c), np.zeros(rows.stop - rows.start, np.int64))
        return j, (self.work, self.chunks[c], self.plan.state.length, rows, self.times[j])

    def record(self, c: int, j: int, chunk: ChunkState, measured: dict, wall_time: float) -> None:
        """Unit (c, j) came back: store it, checkpoint it, remember the chunk's state."""
        self.plan.store(self.results, c * len(self.times) + j, measured)
        self.done[c] = j + 1
        self.chunks[c] = chunk
        if self.run.checkpoint is not None:
            self.plan.save_unit(self._chunk_checkpoint(c), j + 1, chunk.state(self.plan.state.length),
                                chunk.collisions, self.previous_wall_time + wall_time, measured, self._parameters(c))

    def finish(self, wall_time: float, cluster: str) -> None:
        self.run.attrs.setdefault("cluster", cluster)
        self.dataset = self.run.finish(self.results, self.previous_wall_time + wall_time, self.resumed,
                                       _remove_checkpoint)
        self.results = {}


def _unit_result(future, run: _ClusterRun, c: int, j: int):
    """The result of a unit's future; a granjax error on the worker is raised as
    itself, a worker that died too often as a :class:`ResourceError`."""
    dask_distributed = _dask()
    rows = run.plan.rows(c)
    where = (f"realizations {run.plan.first_realization + rows.start}-{run.plan.first_realization + rows.stop - 1} "
             f"to t = {run.times[j]:g}")
    try:
        result = future.result()
    except dask_distributed.KilledWorker:
        raise ResourceError(
            f"Dask workers died again and again running {where} (killed, or out of memory?); give the workers "
            "more memory or use a smaller realization chunk; the checkpoint keeps the completed units") from None
    except (concurrent.futures.CancelledError, OSError) as error:
        raise ResourceError(f"lost the Dask cluster running {where} ({error}); the checkpoint keeps the completed "
                            "units: rerun with resume (--resume)") from None
    if isinstance(result, _Failure):
        raise result.error()
    return result


def _drive(spec: Cluster, runs: list[_ClusterRun], progress) -> None:
    """Run every unit of ``runs`` on the connected cluster ``spec``, each chunk's
    units in order, all chunks of all runs at once; a run is finished (its file
    written) when its last unit returns."""
    dask_distributed = _dask()
    client = spec.client
    cluster = _describe(client, spec)
    _announce_dashboard(client, spec)
    started = _clock.perf_counter()
    pending = {}

    def submit(run: _ClusterRun, c: int):
        unit = run.next_unit(c)
        if unit is None:
            return None
        j, arguments = unit
        future = client.submit(_unit_task, *arguments, spec.engine_threads, key=f"granjax-{run.key}-{c}-{j}",
                               priority=-c, pure=False)
        pending[future] = (run, c, j)
        return future

    for run in runs:
        for c in range(run.plan.chunks):
            submit(run, c)
    total = sum(run.plan.units for run in runs)
    try:
        with progress_bar(total, sum(run.completed for run in runs), progress) as bar:
            for run in runs:
                if run.finished:
                    run.finish(0.0, cluster)
            futures = dask_distributed.as_completed(list(pending), loop=client.loop)
            for future in futures:
                run, c, j = pending.pop(future)
                chunk, measured = _unit_result(future, run, c, j)
                run.record(c, j, chunk, measured, _clock.perf_counter() - started)
                bar.set_postfix_str(f"t={run.times[j]:g}, chunk {c}", refresh=False)
                bar.update()
                following = submit(run, c)
                if following is not None:
                    futures.add(following)
                elif run.finished:
                    run.finish(_clock.perf_counter() - started, cluster)
    finally:
        if pending:
            with contextlib.suppress(Exception):  # the cluster may be gone already
                client.cancel(list(pending))


def run_on_cluster(runs, cluster, progress=None) -> list[xr.Dataset]:
    """Run validated :func:`granjax.simulate` calls (``runs``) together on
    ``cluster``; their checkpoints are read before the cluster starts. Returns
    their datasets in order."""
    spec = parse_cluster(cluster)
    cluster_runs = [_ClusterRun(run) for run in runs]
    with connect(spec) as connected:
        _drive(connected, cluster_runs, progress)
    return [run.dataset for run in cluster_runs]


__all__ = ["Cluster", "connect", "parse_cluster", "refuse_cluster_checkpoint", "run_on_cluster"]
