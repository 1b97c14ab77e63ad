"""Checkpoints of a long simulation: a sidecar directory of atomic ``.npz`` files.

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
fingerprint differs and names the parameters that differ.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import zipfile

import numpy as np

from .dataset import atomic_path
from .errors import InputError

FORMAT = 2
PROGRESS = "progress.npz"


@dataclasses.dataclass
class Checkpoint:
    """A run's progress. ``done`` counts completed work units in loop order;
    ``position``, ``velocity``, ``time`` and ``collisions`` belong to the chunk in
    progress; ``units`` (filled by :func:`load`) holds the measurements of units
    0 .. done - 1, one ``{name: array}`` per unit."""

    parameters: dict
    done: int
    position: np.ndarray
    velocity: np.ndarray
    time: np.ndarray
    collisions: np.ndarray
    wall_time: float
    units: list = dataclasses.field(default_factory=list)

    @property
    def fingerprint(self) -> str:
        return fingerprint(self.parameters)


def fingerprint(parameters: dict) -> str:
    """SHA-256 of the canonical JSON form of ``parameters``."""
    return hashlib.sha256(_canonical(parameters).encode()).hexdigest()


def _canonical(parameters: dict) -> str:
    return json.dumps(parameters, sort_keys=True, separators=(",", ":"))


def _unit_file(path: str, unit: int) -> str:
    return os.path.join(path, f"unit-{unit:06d}.npz")


def _write_npz(path: str, **arrays) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(handle, **arrays)


def save(path, checkpoint: Checkpoint, values: dict) -> None:
    """Record that unit ``checkpoint.done - 1`` finished with measurements ``values``."""
    path = os.fspath(path)
    os.makedirs(path, exist_ok=True)
    _write_npz(_unit_file(path, checkpoint.done - 1), **values)
    meta = dict(
        format=FORMAT, parameters=checkpoint.parameters, fingerprint=checkpoint.fingerprint,
        done=int(checkpoint.done), wall_time=float(checkpoint.wall_time),
    )
    _write_npz(
        os.path.join(path, PROGRESS), meta=np.array(json.dumps(meta)), position=checkpoint.position,
        velocity=checkpoint.velocity, time=checkpoint.time, collisions=checkpoint.collisions,
    )


def load(path, parameters: dict) -> Checkpoint | None:
    """Read the checkpoint at ``path`` for a run with ``parameters``; raise
    :class:`InputError` if it is unreadable or belongs to a different run. None
    when the run died before its first ``progress.npz`` (nothing to resume)."""
    path = os.fspath(path)
    if os.path.isdir(path) and not os.path.exists(os.path.join(path, PROGRESS)):
        if all(_ours(name) for name in os.listdir(path)):
            return None
    meta, arrays = _read(path, os.path.join(path, PROGRESS))
    if meta.get("format") != FORMAT:
        raise InputError(f"{path}: checkpoint format {meta.get('format')}, expected {FORMAT}")
    expected = json.loads(_canonical(parameters))
    if meta["fingerprint"] != fingerprint(expected) or meta["parameters"] != expected:
        differ = sorted(
            key for key in set(expected) | set(meta["parameters"])
            if expected.get(key) != meta["parameters"].get(key)
        )
        raise InputError(
            f"{path}: checkpoint belongs to a different run (differs in: {', '.join(differ)}); "
            "delete it or rerun with the original parameters"
        )
    units = [_read(path, _unit_file(path, unit))[1] for unit in range(meta["done"])]
    return Checkpoint(
        parameters=meta["parameters"], done=meta["done"], position=arrays["position"],
        velocity=arrays["velocity"], time=arrays["time"], collisions=arrays["collisions"],
        wall_time=meta["wall_time"], units=units,
    )


def _read(path: str, file: str) -> tuple[dict, dict]:
    try:
        with np.load(file, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
        meta = json.loads(str(arrays.pop("meta"))) if "meta" in arrays else {}
    except FileNotFoundError:
        raise InputError(f"{path}: not a granjax checkpoint (no {os.path.relpath(file, path)})") from None
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise InputError(f"{path}: not a readable granjax checkpoint ({error})") from None
    return meta, arrays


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
