"""Checkpoints of a long simulation: a sidecar directory of atomic, self-checking ``.npz`` files.

A run is a sequence of work units (one realization chunk advanced to one output
time). After unit u the run writes ``unit-<u>.npz`` (that unit's measurements)
and then ``progress.npz``: the number of completed units, the particle state of
the chunk in progress after its last completed time, its cumulative collision
counts, the wall time so far, and the run's ``parameters`` (model, initial-state
hash, output times, observables, boxes, chunking, versions) with their SHA-256
``fingerprint``. Each file is written to a temporary name, fsynced and renamed,
so a crash at any moment leaves a consistent checkpoint: a unit file newer than
``progress.npz`` is ignored and rewritten. One file per unit keeps the total
checkpoint I/O equal to the size of the results (rewriting everything after
each unit would grow quadratically). :func:`load` refuses a checkpoint whose
parameters differ (numbers compared by value) and names those that differ.

Every file holds, in its ``meta`` entry, the SHA-256 of its arrays (a unit file
also its index, the run's fingerprint and the wall time at its end), so a
truncated or corrupted file is found when the checkpoint is read and is never
used: :func:`load` names it and says what deleting it costs. A missing unit
file (deleted after such a message) sends the run back to the start of that
unit's realization chunk; a missing ``progress.npz`` is rebuilt from the unit
files of the realization chunks that are complete.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import os
import zipfile
import zlib

import numpy as np

from .dataset import atomic_path
from .errors import InputError, ResourceError

FORMAT = 3
READABLE_FORMATS = (2, 3)
"""Format 2 is format 3 without checksums (unit files without ``meta``)."""
PROGRESS = "progress.npz"
_STATE = ("position", "velocity", "time", "collisions")


@dataclasses.dataclass
class Checkpoint:
    """A run's progress. ``done`` counts completed work units in loop order;
    ``position``, ``velocity``, ``time``, ``collisions`` and, for the TC model,
    ``last_collision`` belong to the chunk in progress (empty when ``done`` is at
    the start of a chunk); ``units`` (filled
    by :func:`load`) holds the measurements of units 0 .. done - 1, one
    ``{name: array}`` per unit."""

    parameters: dict
    done: int
    position: np.ndarray
    velocity: np.ndarray
    time: np.ndarray
    collisions: np.ndarray
    wall_time: float
    units: list = dataclasses.field(default_factory=list)
    last_collision: np.ndarray | None = None

    @property
    def fingerprint(self) -> str:
        return fingerprint(self.parameters)


def fingerprint(parameters: dict) -> str:
    """SHA-256 of the canonical JSON form of ``parameters``."""
    return hashlib.sha256(_canonical(parameters).encode()).hexdigest()


def _canonical(parameters: dict) -> str:
    return json.dumps(parameters, sort_keys=True, separators=(",", ":"))


def digest(arrays: dict) -> str:
    """SHA-256 over the names, dtypes, shapes and bytes of ``arrays``."""
    hashed = hashlib.sha256()
    for name in sorted(arrays):
        array = np.ascontiguousarray(arrays[name])
        hashed.update(json.dumps([name, array.dtype.str, list(array.shape)]).encode())
        hashed.update(array.tobytes())
    return hashed.hexdigest()


def _unit_file(path: str, unit: int) -> str:
    return os.path.join(path, f"unit-{unit:06d}.npz")


def _write_npz(path: str, **arrays) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)


def _meta(**fields) -> np.ndarray:
    return np.array(json.dumps(dict(format=FORMAT, **fields)))


def save(path, checkpoint: Checkpoint, values: dict) -> None:
    """Record that unit ``checkpoint.done - 1`` finished with measurements
    ``values``. A write that fails (disk full, file-size limit, I/O error) is a
    :class:`ResourceError`; the units completed before stay in the checkpoint."""
    path = os.fspath(path)
    unit = checkpoint.done - 1
    state = dict(position=checkpoint.position, velocity=checkpoint.velocity, time=checkpoint.time,
                 collisions=checkpoint.collisions)
    if checkpoint.last_collision is not None:
        state["last_collision"] = checkpoint.last_collision
    try:
        os.makedirs(path, exist_ok=True)
        _write_npz(_unit_file(path, unit), **values, meta=_meta(
            unit=unit, fingerprint=checkpoint.fingerprint, wall_time=float(checkpoint.wall_time),
            sha256=digest(values)))
        _write_npz(os.path.join(path, PROGRESS), **state, meta=_meta(
            parameters=checkpoint.parameters, fingerprint=checkpoint.fingerprint, done=int(checkpoint.done),
            wall_time=float(checkpoint.wall_time), sha256=digest(state)))
    except (ResourceError, OSError) as error:
        raise ResourceError(
            f"checkpoint {path}: {error}; the {unit} units completed before this one are kept: once the cause "
            "is fixed, resume (resume=True, --resume) continues from there") from error


class _Damaged(Exception):
    """A checkpoint file that cannot be used; the message says why."""


def _read(file: str, checked: bool) -> tuple[dict, dict]:
    """The ``meta`` dict and the arrays of one checkpoint file; ``checked``: it
    must carry its checksum. Raises :class:`_Damaged`."""
    try:
        with open(file, "rb") as handle:
            content = handle.read()
        with np.load(io.BytesIO(content), allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as error:
        raise _Damaged(f"{type(error).__name__}: {error}" if str(error) else type(error).__name__) from None
    if "meta" not in arrays:
        if checked:
            raise _Damaged("it has no meta entry")
        return {}, arrays
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except ValueError:
        raise _Damaged("its meta entry is not JSON") from None
    if not isinstance(meta, dict):
        raise _Damaged("its meta entry is not a JSON object")
    if "sha256" in meta and meta["sha256"] != digest(arrays):
        raise _Damaged("its checksum does not match its contents")
    if checked and "sha256" not in meta:
        raise _Damaged("it has no checksum")
    return meta, arrays


def load(path, parameters: dict) -> Checkpoint | None:
    """Read the checkpoint at ``path`` for a run with ``parameters``; raise
    :class:`InputError` if it is unreadable, damaged or belongs to a different
    run. None when nothing is left to resume (the run died before its first
    complete chunk or ``progress.npz``, or every kept unit is gone)."""
    path = os.fspath(path)
    if not os.path.isdir(path):
        raise InputError(f"{path}: not a readable granjax checkpoint (a file, not a checkpoint directory); "
                         "delete it or give another checkpoint path")
    expected = json.loads(_canonical(parameters))
    progress = os.path.join(path, PROGRESS)
    if not os.path.exists(progress):
        if not all(_ours(name) for name in os.listdir(path)):
            raise InputError(f"{path}: not a granjax checkpoint (no {PROGRESS}, and files granjax does not "
                             "write); give another checkpoint path")
        return _rebuild(path, expected)
    try:
        meta, state = _read(progress, checked=False)
        if meta.get("format") in READABLE_FORMATS and (
                (meta["format"] == FORMAT and "sha256" not in meta) or set(_STATE) - set(state)):
            raise _Damaged("it lacks its checksum or part of the state")
        done = int(meta.get("done", 0))
    except (_Damaged, TypeError, ValueError) as error:
        raise InputError(
            f"{progress}: damaged ({error}); delete it and resume again: the progress is rebuilt from the unit "
            f"files of the complete realization chunks (or delete {path} to start afresh)") from None
    if meta.get("format") not in READABLE_FORMATS:
        raise InputError(f"{path}: checkpoint format {meta.get('format')}, expected {FORMAT}; delete it to "
                         "start afresh")
    _refuse_other_run(path, meta.get("parameters"), meta.get("fingerprint"), expected)
    times = len(expected["times"])
    units = []
    for unit in range(done):
        file = _unit_file(path, unit)
        if not os.path.exists(file):
            return _back_to_chunk_start(expected, units, unit, times)
        try:
            unit_meta, values = _read(file, checked=meta["format"] == FORMAT)
            if unit_meta and (unit_meta.get("unit") != unit or unit_meta.get("fingerprint") != meta["fingerprint"]):
                raise _Damaged("it is the unit file of another unit or run")
        except _Damaged as error:
            start = unit // times * times
            raise InputError(
                f"{file}: damaged ({error}); delete it and resume again: the run goes back to unit {start}, the "
                f"start of its realization chunk, and keeps the {start} units before (or delete {path} to start "
                "afresh)") from None
        units.append((unit_meta, values))
    chunk, total = expected["realization_chunk"], expected["realizations"]
    rows = min(chunk, total - done // times * chunk)
    if done % times and any(np.shape(state[name])[:1] != (rows,) for name in _STATE):
        raise InputError(f"{progress}: damaged (its state is not that of a chunk of {rows} realizations); delete "
                         f"it and resume again (or delete {path} to start afresh)")
    return Checkpoint(parameters=meta["parameters"], done=done, wall_time=float(meta.get("wall_time", 0.0)),
                      units=[values for _, values in units], **state)


def _same(a, b) -> bool:
    """Equal as run parameters: numbers by value (a patience written as 5 or 5.0
    is one run), flags, strings and None by type and value, containers entry by entry."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[key], b[key]) for key in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool) and not isinstance(b, bool):
        return a == b
    return type(a) is type(b) and a == b


def _refuse_other_run(path: str, stored: dict | None, stored_fingerprint: str | None, expected: dict) -> None:
    if stored_fingerprint == fingerprint(stored) and _same(stored, expected):
        return
    stored = stored if isinstance(stored, dict) else {}
    differ = sorted(key for key in set(expected) | set(stored) if not _same(expected.get(key), stored.get(key)))
    raise InputError(
        f"{path}: checkpoint belongs to a different run (differs in: {', '.join(differ) or 'fingerprint'}); "
        "delete it or rerun with the original parameters")


def _start_of_chunk(parameters: dict, done: int, wall_time: float, units: list) -> Checkpoint | None:
    """A checkpoint at the start of a realization chunk (no state in progress)."""
    if done == 0:
        return None
    empty = np.zeros((0, parameters["n"]))
    return Checkpoint(parameters, done, empty, empty, np.zeros(0), np.zeros(0, np.int64), wall_time, units)


def _back_to_chunk_start(parameters: dict, units: list, missing: int, times: int) -> Checkpoint | None:
    """The checkpoint without unit ``missing`` and the rest of its chunk."""
    start = missing // times * times
    kept = units[:start]
    wall_time = float(kept[-1][0].get("wall_time", 0.0)) if kept else 0.0
    return _start_of_chunk(parameters, start, wall_time, [values for _, values in kept])


def _rebuild(path: str, expected: dict) -> Checkpoint | None:
    """The progress of a checkpoint without ``progress.npz``: the intact unit
    files of this run from unit 0 on, cut to whole realization chunks."""
    wanted = fingerprint(expected)
    units = []
    while os.path.exists(_unit_file(path, len(units))):
        try:
            meta, values = _read(_unit_file(path, len(units)), checked=True)
        except _Damaged:
            break
        if meta.get("fingerprint") != wanted:
            if not units:
                raise InputError(f"{path}: checkpoint belongs to a different run (its unit files have another "
                                 "fingerprint); delete it or rerun with the original parameters")
            break
        if meta.get("unit") != len(units):
            break
        units.append((meta, values))
    return _back_to_chunk_start(expected, units, len(units), len(expected["times"]))


def remove(path) -> None:
    """Delete the checkpoint at ``path``: only the files granjax wrote, then the
    directory if it is empty (anything else in it is left alone)."""
    path = os.fspath(path)
    if not os.path.isdir(path):
        return
    for name in filter(_ours, os.listdir(path)):
        os.remove(os.path.join(path, name))
    with contextlib.suppress(OSError):
        os.rmdir(path)


def _ours(name: str) -> bool:
    """Files that :func:`save` writes, including the temporaries of a killed write."""
    stem = name[1:].split(".npz.")[0] + ".npz" if name.startswith(".") and name.endswith(".tmp") else name
    return stem == PROGRESS or (stem.startswith("unit-") and stem.endswith(".npz"))
