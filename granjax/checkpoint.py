"""Checkpoints of a long simulation: one atomic ``.npz`` sidecar file.

A checkpoint holds everything needed to continue a run bit for bit: the measured
results so far, the particle state of the realization chunk in progress (after
its last completed output time), its cumulative collision counts, and the run's
``parameters`` (model, initial-state hash, output times, observables, boxes,
chunking, versions) with their SHA-256 ``fingerprint``. :func:`load` refuses a
checkpoint whose fingerprint differs and names the parameters that differ.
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

FORMAT = 1
_RESULT = "result."


@dataclasses.dataclass
class Checkpoint:
    """A run's progress. ``done`` counts completed work units (one realization
    chunk advanced to one output time) in loop order; ``results`` are the full
    (R, T, ...) host arrays, valid for the completed units; ``position``,
    ``velocity``, ``time`` and ``collisions`` belong to the chunk in progress."""

    parameters: dict
    done: int
    results: dict
    position: np.ndarray
    velocity: np.ndarray
    time: np.ndarray
    collisions: np.ndarray
    wall_time: float

    @property
    def fingerprint(self) -> str:
        return fingerprint(self.parameters)


def fingerprint(parameters: dict) -> str:
    """SHA-256 of the canonical JSON form of ``parameters``."""
    return hashlib.sha256(_canonical(parameters).encode()).hexdigest()


def _canonical(parameters: dict) -> str:
    return json.dumps(parameters, sort_keys=True, separators=(",", ":"))


def save(path, checkpoint: Checkpoint) -> None:
    """Write ``checkpoint`` to ``path`` atomically (the previous one survives a crash)."""
    meta = dict(
        format=FORMAT, parameters=checkpoint.parameters, fingerprint=checkpoint.fingerprint,
        done=int(checkpoint.done), wall_time=float(checkpoint.wall_time),
    )
    arrays = {_RESULT + name: value for name, value in checkpoint.results.items()}
    with atomic_path(os.fspath(path)) as tmp:
        with open(tmp, "wb") as handle:
            np.savez(
                handle, meta=np.array(json.dumps(meta)), position=checkpoint.position,
                velocity=checkpoint.velocity, time=checkpoint.time,
                collisions=checkpoint.collisions, **arrays,
            )


def load(path, parameters: dict) -> Checkpoint:
    """Read the checkpoint at ``path`` for a run with ``parameters``; raise
    :class:`InputError` if it is unreadable or belongs to a different run."""
    path = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {key: data[key] for key in data.files if key != "meta"}
    except FileNotFoundError:
        raise InputError(f"{path}: no such checkpoint") from None
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as error:
        raise InputError(f"{path}: not a readable granjax checkpoint ({error})") from None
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
    return Checkpoint(
        parameters=meta["parameters"], done=meta["done"],
        results={key[len(_RESULT):]: value for key, value in arrays.items() if key.startswith(_RESULT)},
        position=arrays["position"], velocity=arrays["velocity"], time=arrays["time"],
        collisions=arrays["collisions"], wall_time=meta["wall_time"],
    )


def remove(path) -> None:
    """Delete the checkpoint at ``path`` if there is one."""
    with contextlib.suppress(FileNotFoundError):
        os.remove(os.fspath(path))
