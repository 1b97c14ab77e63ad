"""A run cut into work units, as :func:`granjax.simulate` runs it on this
process and :mod:`granjax.distributed` on a cluster's workers.

A :class:`Plan` is a validated run (model, initial state, what to save, the
realization chunks and the dataset schema); its :class:`Work` is what one unit
needs (a worker gets this, not the whole initial state): one realization chunk
advanced to one output time and measured. :class:`ChunkState` is a chunk's
state on the host between units (what crosses processes), and
:class:`PreparedRun` a plan with its attributes and output, which assembles and
writes the dataset once every unit is in.
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr

from . import checkpoint as _checkpoint
from . import dataset
from . import observables as _observables
from . import validate
from ._version import __version__
from .errors import InelasticCollapseError, InputError, ResourceError
from .state import State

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


@dataclasses.dataclass
class PreparedRun:
    """A validated :func:`granjax.simulate` call: the plan, extra attributes and
    where its results go (a :class:`granjax.Output`, or None)."""

    plan: Plan
    attrs: dict
    output: Any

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


@dataclasses.dataclass(frozen=True)
class Work:
    """What advancing and measuring a chunk needs (a cluster worker gets this,
    not the whole initial state): the model, what to save (a
    :class:`granjax.SaveAt`), the box count and ``first_realization``, the
    global index of row 0."""

    model: object
    saveat: Any
    boxes: int
    first_realization: int = 0

    def unit(self, state: State, rows: slice, t: float, counts: np.ndarray):
        """One work unit: the chunk ``state`` (rows ``rows``) advanced to ``t``
        and measured. Returns the new state, the cumulative collisions and the
        measurements (``collisions`` included)."""
        state, collisions = _evolve_chunk(self, state, rows, t)
        counts = counts + np.asarray(collisions).astype(np.int64)
        measured = _measure(self, state)
        measured["collisions"] = counts
        return state, counts, measured


@dataclasses.dataclass(frozen=True)
class Plan:
    """A validated run: model, initial state, what to save (a
    :class:`granjax.SaveAt`), chunking, schema."""

    model: object
    state: State
    saveat: Any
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
    def work(self) -> Work:
        return Work(self.model, self.saveat, self.boxes, self.first_realization)

    @property
    def units(self) -> int:
        return self.chunks * len(self.saveat.times)

    @property
    def chunks(self) -> int:
        return -(-self.state.realizations // self.chunk)

    def rows(self, c: int) -> slice:
        return slice(c * self.chunk, min(self.state.realizations, (c + 1) * self.chunk))

    def initial_chunk(self, c: int) -> State:
        """The initial state of chunk ``c``."""
        return _rows(self.state, self.rows(c))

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
    """SHA-256 over the initial positions, velocities, times, the ring length
    and, where the state carries it, each particle's last collision time."""
    digest = hashlib.sha256(np.float64(state.length).tobytes())
    arrays = (state.position, state.velocity, state.time)
    if state.last_collision is not None:
        arrays += (np.frombuffer(b"last_collision", np.uint8), state.last_collision)
    for array in arrays:
        digest.update(np.ascontiguousarray(np.asarray(array, np.float64)).tobytes())
    return digest.hexdigest()


def _evolve_chunk(work: Work, state: State, rows: slice, t: float):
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


def _measure(work: Work, state: State) -> dict:
    """Observables (and the wrapped state) of one chunk at one time, on the host.

    Each realization is measured alone, by one executable for shape (1, N): XLA's
    batched FFTs and fusions round differently with the batch size and the row's
    place in it (docs/performance.md), and this keeps every result independent of
    the realization chunking."""
    saveat = work.saveat
    rows = [saveat.measure(_rows(state, slice(r, r + 1)), work.boxes) for r in range(state.realizations)]
    rows = jax.device_get(rows)
    values = {name: np.concatenate([row[name] for row in rows]) for name in saveat.observables}
    if saveat.state:
        values.update(jax.device_get(dict(position=state.wrapped_position(), velocity=state.velocity)))
        if state.last_collision is not None:
            values["last_collision"] = np.asarray(state.last_collision)
    return values


def _dataset(plan: Plan, results: dict, attrs: dict, wall_time: float, resumed: bool) -> xr.Dataset:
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


@dataclasses.dataclass(frozen=True)
class ChunkState:
    """A chunk's state after its last completed unit (host arrays) and its cumulative collisions."""

    position: np.ndarray
    velocity: np.ndarray
    time: np.ndarray
    collisions: np.ndarray
    last_collision: np.ndarray | None = None

    @classmethod
    def of(cls, state: State, collisions) -> "ChunkState":
        position, velocity, time, last = state.to_host()
        return cls(position, velocity, time, np.asarray(collisions), last)

    @classmethod
    def of_checkpoint(cls, saved: _checkpoint.Checkpoint) -> "ChunkState":
        """The chunk state a checkpoint holds."""
        return cls(saved.position, saved.velocity, saved.time, saved.collisions, saved.last_collision)

    def state(self, length: float) -> State:
        last = None if self.last_collision is None else jnp.asarray(self.last_collision)
        return State(jnp.asarray(self.position), jnp.asarray(self.velocity), jnp.asarray(self.time), length, last)
