"""Simulation results as CF-style xarray datasets with provenance, on disk as netCDF.

Global attributes follow CF-1.10 (``Conventions``, ``title``, ``source``,
``history``, ``references``) and carry every model and run parameter as an
attribute, plus the software versions, the device and the wall time, so a file
alone says how to reproduce it. The schema is described in docs/datasets.md.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import glob
import os
import shutil
import tempfile

import jax
import jaxlib
import numpy as np
import xarray as xr

from ._version import __version__
from .errors import InputError, ResourceError
from .resources import file_size_limit, format_bytes

REFERENCES = (
    'M. Shinde, D. Das, R. Rajesh, "On the equivalence of the freely cooling '
    'granular gas to the sticky gas", Phys. Rev. E 79, 021303 (2009)'
)

UNITS_COMMENT = (
    "Units: l0 = the unit of the ring length L (the mean initial spacing when N = L, "
    "as in the paper), v0 = the initial r.m.s. velocity, t0 = l0 / v0, m = the "
    "particle mass; box = L / M, the box length; 1 = a pure number."
)


def attribute_value(value):
    """A netCDF-storable form of one attribute: numbers and strings as they are,
    booleans as "true"/"false", None as "none", sequences as 1-D arrays."""
    if value is None:
        return "none"
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return np.int64(value)
    if isinstance(value, (float, np.floating)):
        return np.float64(value)
    if isinstance(value, str):
        return value
    array = np.asarray(value)
    if array.ndim == 1 and np.issubdtype(array.dtype, np.number):
        return array
    return str(value)


def provenance(model, *, title: str | None = None, command: str | None = None,
               wall_time: float | None = None, **parameters) -> dict:
    """Global attributes of a run: CF fields, ``model.describe()`` and
    ``model.provenance()``, ``parameters`` (n, length, realizations, boxes, seed,
    times, ...), versions, device, x64 state and the wall time in seconds.
    ``command`` goes into ``history``."""
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    devices = jax.devices()
    attrs = dict(
        Conventions="CF-1.10",
        title=title or f"granjax simulation of the {model.describe()['model']} gas on a ring",
        source=f"granjax {__version__} (exact event-driven / ballistic-aggregation simulation)",
        history=f"{stamp}: {command or 'granjax.simulate'}",
        references=REFERENCES,
        comment=UNITS_COMMENT,
        granjax_version=__version__,
        jax_version=jax.__version__,
        jaxlib_version=jaxlib.__version__,
        device=f"{jax.default_backend()}: {len(devices)} x {devices[0].device_kind}",
        x64=bool(jax.config.read("jax_enable_x64")),
        wall_time_s=wall_time,
    )
    attrs.update(model.describe())
    attrs.update(model.provenance())
    attrs.update(parameters)
    return {key: attribute_value(value) for key, value in attrs.items()}


def check_output_path(path, overwrite: bool = False) -> str:
    """Raise :class:`InputError` unless ``path`` can be written: its directory
    exists and it does not exist yet (or ``overwrite``). Touches nothing."""
    path = os.fspath(path)
    if os.path.isdir(path):
        raise InputError(f"{path}: is a directory")
    if os.path.exists(path) and not overwrite:
        raise InputError(f"{path}: exists (pass overwrite=True / --overwrite to replace it)")
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise InputError(f"{path}: directory {directory} does not exist")
    if not os.access(directory, os.W_OK):
        raise InputError(f"{path}: directory {directory} is not writable")
    return path


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path``; on normal exit fsync it and move
    it onto ``path`` with :func:`os.replace`, on an exception delete it. A crash
    at any point leaves either the old file or the complete new one (a process
    killed outright leaves its hidden temporary, removed by the next write).
    A write that fails because the disk is full or the file-size limit is
    reached is a :class:`ResourceError` that says so; ``path`` is unchanged."""
    directory = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=directory)
    except OSError as error:
        raise _write_error(path, None, error) from error
    os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode of a new file
    os.close(fd)
    try:
        yield tmp
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
        _remove_stale_temporaries(path)
    except BaseException as error:
        failure = _write_error(path, tmp, error) if isinstance(error, (OSError, RuntimeError)) else None
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        if failure is not None:
            raise failure from error
        raise
    with contextlib.suppress(OSError):
        dir_fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


_FULL = (errno.ENOSPC, errno.EDQUOT)


def _write_error(path, tmp, error: BaseException) -> ResourceError | None:
    """A :class:`ResourceError` for a write of ``path`` (through ``tmp``) that
    failed with ``error``: the disk is full, the file-size limit was reached, or
    another refusal of the operating system (an ``OSError``); None for other
    errors. Libraries that hide errno (netCDF: "HDF error") are judged by the
    file-size limit and the free space left."""
    directory = os.path.dirname(os.path.abspath(path))
    code = getattr(error, "errno", None)
    written = os.path.getsize(tmp) if tmp is not None and os.path.exists(tmp) else 0
    limit = file_size_limit()
    try:
        free = shutil.disk_usage(directory).free
    except OSError:
        free = None
    if code == errno.EFBIG or (code is None and limit is not None):
        cause = ("the file is larger than this file system allows" if limit is None else
                 f"this process may write files of at most {format_bytes(limit)} (ulimit -f)")
        fix = "write it elsewhere" if limit is None else "raise the limit"
    elif code in _FULL or (code is None and free is not None and free < max(1 << 20, written // 8)):
        cause = f"the disk holding {directory} is full ({format_bytes(free or 0)} free)"
        fix = "free space"
    elif code is not None:
        cause = "the operating system refused the write"
        fix = "fix the cause"
    else:
        return None
    return ResourceError(f"{path}: writing failed after {format_bytes(written)}: {cause} ({error}); "
                         f"{path} is unchanged; {fix} and write it again")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _remove_stale_temporaries(path: str) -> None:
    """Delete the hidden temporaries of earlier writes to ``path`` that were killed."""
    pattern = os.path.join(glob.escape(os.path.dirname(os.path.abspath(path))),
                           f".{glob.escape(os.path.basename(path))}.*.tmp")
    for stale in glob.glob(pattern):
        with contextlib.suppress(FileNotFoundError):
            os.remove(stale)


def write_netcdf(ds: xr.Dataset, path, overwrite: bool = False, encoding: dict | None = None) -> str:
    """Write ``ds`` to ``path`` (netCDF4) atomically; an existing ``path`` without
    ``overwrite`` raises :class:`InputError` and is left untouched. ``encoding``:
    per-variable netCDF settings (e.g. ``dict(zlib=True)``), as for xarray."""
    path = check_output_path(path, overwrite)
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=encoding)
    return path


def open_dataset(path) -> xr.Dataset:
    """Read a granjax netCDF file fully into memory (the file is closed again)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file")
    try:
        with xr.open_dataset(path, engine="netcdf4") as ds:
            return ds.load()
    except (OSError, ValueError) as error:
        raise InputError(f"{path}: not a readable netCDF file ({error})") from None

