"""Simulation results as CF-style xarray datasets with provenance, on disk as netCDF.

Global attributes follow CF-1.10 (``Conventions``, ``title``, ``source``,
``history``, ``references``) and carry every model and run parameter as an
attribute, plus the software versions, the device and the wall time, so a file
alone says how to reproduce it. The schema is described in docs/datasets.md.
:func:`merge_runs` joins blocks of realizations of one run (the jobs of a job
array) into the dataset of one run.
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


# Blocks of realizations of one run (job arrays), merged.

_BLOCK_ATTRS = frozenset({
    "history", "wall_time_s", "realizations", "first_realization", "initial_state_sha256", "resumed", "device",
    "cluster", "realization_chunk", "threads", "initial_condition",
})
"""Global attributes that describe one block (or only how it ran, not its bits)."""


def _kind_of_initial_condition(ds: xr.Dataset) -> str:
    """"random" or "file" (the attribute reads "random (seed S)" or "file PATH")."""
    return str(ds.attrs.get("initial_condition", "none")).split(" ", 1)[0]


def _short(value) -> str:
    text = str(value.tolist() if isinstance(value, np.ndarray) else value)
    return text if len(text) <= 40 else text[:37] + "..."


def _same_value(a, b) -> bool:
    return bool(np.array_equal(np.asarray(a), np.asarray(b)))


def _run_differences(a: xr.Dataset, b: xr.Dataset) -> list[str]:
    """What makes ``a`` and ``b`` different runs (not blocks of one)."""
    differ = []
    for key in sorted((set(a.attrs) | set(b.attrs)) - _BLOCK_ATTRS):
        if key not in a.attrs or key not in b.attrs:
            differ.append(f"{key} (only in one)")
        elif not _same_value(a.attrs[key], b.attrs[key]):
            differ.append(f"{key} ({_short(a.attrs[key])} vs {_short(b.attrs[key])})")
    if _kind_of_initial_condition(a) != _kind_of_initial_condition(b):
        differ.append(f"initial condition ({a.attrs.get('initial_condition')} vs {b.attrs.get('initial_condition')})")
    if set(a.data_vars) != set(b.data_vars):
        differ.append(f"variables ({', '.join(sorted(set(a.data_vars) ^ set(b.data_vars)))} in only one)")
    for name in sorted(set(a.coords) & set(b.coords) - {"realization"}):
        if a[name].dims != b[name].dims or not _same_value(a[name].values, b[name].values):
            differ.append(f"coordinate {name}")
    for name in sorted(set(a.data_vars) & set(b.data_vars)):
        if a[name].dims != b[name].dims or a[name].dtype != b[name].dtype:
            differ.append(f"variable {name} (dims or dtype)")
    return differ


def _ranges(values) -> str:
    """1, 2, 3, 7 -> "1-3, 7"."""
    values = sorted(int(v) for v in values)
    spans, start = [], values[0]
    for previous, value in zip(values, values[1:] + [None]):
        if value != previous + 1:
            spans.append(f"{start}" if start == previous else f"{start}-{previous}")
            start = value
    return ", ".join(spans)


def merge_runs(datasets, names=None, *, allow_gaps: bool = False, command: str | None = None) -> xr.Dataset:
    """One dataset from blocks of realizations of the same run (e.g. the jobs of
    a job array, each with its own ``first_realization``): equal, bit for bit, to
    one run of all the realizations. The blocks must agree in everything but
    their realizations (model, engine, times, observables, boxes, seed, kind of
    initial condition, versions); their realizations must be disjoint and, unless
    ``allow_gaps``, leave none out between the first and the last. ``names``
    label the blocks in messages and in the merged ``history``."""
    datasets = list(datasets)
    names = [f"block {index}" for index in range(len(datasets))] if names is None else [str(n) for n in names]
    if not datasets or len(names) != len(datasets):
        raise InputError("merge needs one or more datasets (and one name for each)")
    for ds, name in zip(datasets, names):
        if "realization" not in ds.dims or "first_realization" not in ds.attrs:
            raise InputError(f"{name}: not a dataset of granjax simulate (no realization dimension and run "
                             "attributes); merge the files that granjax simulate wrote")
    reference = datasets[0]
    for ds, name in zip(datasets[1:], names[1:]):
        differ = _run_differences(reference, ds)
        if differ:
            raise InputError(f"{names[0]} and {name} are not blocks of the same run: they differ in "
                             f"{'; '.join(differ)}")
    owner = {}
    for ds, name in zip(datasets, names):
        for realization in ds["realization"].values.tolist():
            if realization in owner:
                clash = [r for r in ds["realization"].values.tolist() if owner.get(r) == owner[realization]]
                raise InputError(f"{owner[realization]} and {name} both hold realizations {_ranges(clash)}; each "
                                 "realization must come from one file")
            owner[realization] = name
    everything = sorted(owner)
    missing = sorted(set(range(everything[0], everything[-1] + 1)) - set(everything))
    if missing and not allow_gaps:
        raise InputError(f"realizations {_ranges(missing)} are missing between {everything[0]} and "
                         f"{everything[-1]}; merge every block (or allow gaps, --allow-gaps, to merge a subset)")
    order = sorted(range(len(datasets)), key=lambda index: int(datasets[index]["realization"].min()))
    merged = xr.concat([datasets[index] for index in order], dim="realization", data_vars="minimal",
                       coords="minimal", compat="equals", join="exact", combine_attrs="override")
    merged = merged.sortby("realization")
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    attrs = dict(reference.attrs)
    attrs.pop("initial_state_sha256", None)
    attrs.update(
        history="\n".join([f"{stamp}: {command or 'granjax.merge_runs'}"]
                          + [f"[{names[index]}] {datasets[index].attrs.get('history', '')}" for index in order]),
        realizations=np.int64(len(everything)), first_realization=np.int64(everything[0]),
        wall_time_s=np.float64(sum(float(ds.attrs.get("wall_time_s", 0.0)) for ds in datasets)),
        resumed="true" if any(ds.attrs.get("resumed") == "true" for ds in datasets) else "false",
        merged_from=", ".join(names[index] for index in order),
        initial_state_sha256_per_block=", ".join(str(datasets[index].attrs.get("initial_state_sha256", "none"))
                                                 for index in order),
    )
    merged.attrs = attrs
    return merged


