"""Memory and disk a run needs, checked against what the machine has before any work starts.

:func:`estimate` adds up the largest arrays a :func:`granjax.simulate` run
holds at once: the initial state, the chunk in progress with the model's work
space (the model says how much: ``model.work_bytes``), one realization's
measurement, the results of every unit and the saved states. :func:`check_memory` refuses a run that does
not fit with one :class:`ResourceError` that says how much is needed, how much
there is, and which change would make it fit; :func:`check_disk` refuses one
whose files cannot fit on the disk or under the file-size limit.

Sizes are in bytes. ``GRANJAX_MEMORY_LIMIT`` (e.g. ``8G``, ``512M``) replaces the
measured free memory, ``GRANJAX_MEMORY_LIMIT=off`` switches the memory check off.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import shutil
from typing import Any

from .errors import InputError, ResourceError

RUNTIME_BYTES = 256 << 20
"""Headroom for compiling and running the kernels and for the Python objects around them."""

MEASURE_BYTES_PER_PARTICLE = 16
MEASURE_BYTES_PER_BOX = 64
"""One realization's measurement: box indices per particle, box fields, FFTs
and run lengths per box (16 per box for scalar observables only); above XLA's
memory analysis of the measurement (docs/reliability.md); a test keeps it so."""

ENVIRONMENT = "GRANJAX_MEMORY_LIMIT"
_SUFFIXES = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


def available_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def format_bytes(count: float) -> str:
    """``count`` bytes with a binary unit, e.g. "1.5 GiB"."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(count) < 1024 or unit == "TiB":
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.3g} {unit}"
        count /= 1024
    raise AssertionError("unreachable")


@dataclasses.dataclass(frozen=True)
class Run:
    """What a run holds: N particles, R realizations of which ``chunk`` run at
    once under ``model`` (its ``work_bytes`` and ``device_memory``); M ``boxes`` and
    ``times`` output times; per realization and output time ``fixed_values``
    stored numbers that do not depend on M (scalars, P_rho, the velocity
    histogram, collisions) and one array per entry of ``box_dims`` ("x" and
    "run_length": M values, "k": M // 2 + 1); saved states or not;
    ``initial_state``: the initial state is not allocated yet (the command line
    checks before drawing it); ``resume``: a checkpoint is read back;
    ``remote``: the chunks run in other processes (a cluster's workers), so only
    the initial state and the results are held here; ``memory``: the state
    carries each particle's last collision time (the TC model)."""

    n: int
    realizations: int
    chunk: int
    model: Any
    boxes: int
    times: int
    fixed_values: int
    box_dims: tuple = ()
    save_state: bool = False
    initial_state: bool = False
    resume: bool = False
    remote: bool = False
    memory: bool = False

    @property
    def state_bytes(self) -> int:
        """Bytes per particle of one state: position and velocity (and the last collision time)."""
        return 24 if self.memory else 16

    @property
    def values_per_time(self) -> int:
        """Numbers stored per realization and output time."""
        return self.fixed_values + sum(self.boxes // 2 + 1 if dim == "k" else self.boxes for dim in self.box_dims)

    def with_changes(self, **changes) -> "Run":
        return dataclasses.replace(self, **changes)


def describe_run(model, n: int, realizations: int, saveat=None, chunk: int | None = None, *,
                 initial_state: bool = False, resume: bool = False, remote: bool = False) -> Run:
    """The :class:`Run` of ``model`` on N particles and R realizations saving
    ``saveat`` (None: one ``evolve`` to one time) in chunks of ``chunk``."""
    from . import observables

    chunk = realizations if chunk is None else max(1, min(int(chunk), realizations))
    model = model.resolved()
    common = dict(initial_state=initial_state, resume=resume, remote=remote, memory=model.remembers)
    if saveat is None:  # one evolve: the final state is the output
        return Run(n, realizations, chunk, model, boxes=0, times=0, fixed_values=0, **common)
    boxes = n if saveat.boxes is None else saveat.boxes
    # the dims of each observable, from a tiny schema (a real one holds coordinates of length M)
    specs = observables.schema(saveat.observables, 3, 3.0, 3, 0, saveat.velocity_max, saveat.velocity_bins)
    rho_max = min(n, observables.DEFAULT_RHO_MAX) if saveat.rho_max is None else saveat.rho_max
    sizes = dict(rho=rho_max + 1, velocity_bin=saveat.velocity_bins)
    box_dims = tuple(dim for spec in specs.values() for dim in spec.dims if dim not in sizes)
    fixed = 1 + sum(math.prod(sizes[dim] for dim in spec.dims) for spec in specs.values()
                    if all(dim in sizes for dim in spec.dims))
    return Run(n, realizations, chunk, model, boxes, len(saveat.times), fixed, box_dims, saveat.state, **common)


def estimate(run: Run) -> dict[str, int]:
    """Bytes of each part of ``run`` that can be held at once, by name."""
    n, c = run.n, run.chunk
    parts = {}
    if run.initial_state:
        parts["initial state"] = 16 * run.realizations * n + 8 * run.realizations
    if not run.remote:
        parts["chunk state"] = 2 * run.state_bytes * c * n  # the chunk before and after a step
        parts["engine work space"] = run.model.work_bytes(n, c)
        if run.times:
            per_box = MEASURE_BYTES_PER_BOX if run.box_dims else 16
            unit = 8 * run.values_per_time * c  # one unit's measurements, fetched and joined
            parts["observables"] = MEASURE_BYTES_PER_PARTICLE * n + per_box * run.boxes + 2 * unit
    if not run.times:
        parts["output arrays"] = (run.state_bytes + 8) * run.realizations * n  # wrapped positions, host copies
    parts["results"] = 8 * run.values_per_time * run.realizations * run.times
    if run.resume:
        parts["checkpoint read back"] = parts["results"]
    if run.save_state:
        copies = 2 if run.resume else 1
        parts["saved states"] = (copies * run.state_bytes * n * run.realizations * run.times
                                 + (0 if run.remote else 2 * run.state_bytes * c * n))
    parts["runtime"] = RUNTIME_BYTES
    return parts


DEVICE_PARTS = ("initial state", "chunk state", "engine work space", "observables")
"""The parts that live in the memory of the JAX device (a GPU's own memory; on a CPU, the host's)."""


def available_memory() -> tuple[int | None, str]:
    """Bytes of memory this process can still use and where that number comes
    from: ``GRANJAX_MEMORY_LIMIT``, else the smaller of the kernel's
    MemAvailable and the cgroup's limit less its usage; None when unknown or
    switched off."""
    text = os.environ.get(ENVIRONMENT, "").strip()
    if text:
        if text.lower() == "off":
            return None, f"{ENVIRONMENT}=off"
        return parse_size(text), f"{ENVIRONMENT}={text}"
    found = []
    meminfo = _read_number_in("/proc/meminfo", r"^MemAvailable:\s+(\d+) kB", 1024)
    if meminfo is not None:
        found.append((meminfo, "MemAvailable in /proc/meminfo"))
    cgroup = _cgroup_room()
    if cgroup is not None:
        found.append((cgroup, "the cgroup's memory limit"))
    if not found:
        try:
            return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "free physical pages"
        except (AttributeError, OSError, ValueError):
            return None, "unknown"
    return min(found)


def parse_size(text: str) -> int:
    """"8G", "512M", "1.5T", "1000000" -> bytes (binary multiples)."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([KMGT]?)i?B?\s*", text, re.I)
    if not match:
        raise InputError(f"{ENVIRONMENT} must be a size such as 8G, 512M or 1000000 (bytes), or off; got {text!r}")
    return int(float(match.group(1)) * _SUFFIXES[match.group(2).upper()])


def _read_number_in(path: str, pattern: str, scale: int = 1) -> int | None:
    try:
        with open(path, encoding="ascii") as handle:
            match = re.search(pattern, handle.read(), re.M)
    except OSError:
        return None
    return None if match is None else int(match.group(1)) * scale


def _cgroup_room() -> int | None:
    """The cgroup's memory limit less its usage (v2, then v1), or None."""
    try:
        with open("/proc/self/cgroup", encoding="ascii") as handle:
            lines = handle.read().splitlines()
    except OSError:
        return None
    for line in lines:
        _, controllers, path = line.split(":", 2)
        if controllers == "":
            base = os.path.join("/sys/fs/cgroup", path.lstrip("/"))
            limit = _read_number_in(os.path.join(base, "memory.max"), r"^(\d+)$")
            usage = _read_number_in(os.path.join(base, "memory.current"), r"^(\d+)$")
        elif "memory" in controllers.split(","):
            base = os.path.join("/sys/fs/cgroup/memory", path.lstrip("/"))
            limit = _read_number_in(os.path.join(base, "memory.limit_in_bytes"), r"^(\d+)$")
            usage = _read_number_in(os.path.join(base, "memory.usage_in_bytes"), r"^(\d+)$")
        else:
            continue
        if limit is not None and limit < 1 << 60:
            return max(limit - (usage or 0), 0)
    return None


def available_device_memory() -> int | None:
    """Free memory of the first local JAX device when it has its own (a GPU), else None."""
    import jax

    if jax.default_backend() == "cpu":
        return None
    stats = jax.local_devices()[0].memory_stats() or {}
    if "bytes_limit" not in stats:
        return None
    return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))


def check_memory(run: Run) -> dict[str, int]:
    """Raise :class:`ResourceError` when ``run`` needs more memory than is
    available (the host's, and a GPU's own for the parts on it), naming the
    parts and the changes that would fit; return the parts."""
    parts = estimate(run)
    on_device = run.model.device_memory and not os.environ.get(ENVIRONMENT)
    device = available_device_memory() if on_device else None
    if device is not None:
        _refuse_if_short(run, {k: v for k, v in parts.items() if k in DEVICE_PARTS}, device,
                         "the device's free memory", DEVICE_PARTS)
        host = tuple(name for name in parts if name not in DEVICE_PARTS)
        parts_on_host = {k: v for k, v in parts.items() if k in host}
    else:
        host, parts_on_host = tuple(parts), parts
    available, source = available_memory()
    if available is not None:
        _refuse_if_short(run, parts_on_host, available, source, host)
    return parts


def _refuse_if_short(run: Run, parts: dict, available: int, source: str, names: tuple) -> None:
    needed = sum(parts.values())
    if needed <= available:
        return
    listed = ", ".join(f"{name} {format_bytes(size)}" for name, size in parts.items() if size >= needed / 100)

    def fits(candidate: Run) -> bool:
        return sum(size for name, size in estimate(candidate).items() if name in names) <= available

    raise ResourceError(
        f"this run needs about {format_bytes(needed)} of memory but {format_bytes(available)} is available "
        f"({source}): {listed}; {_what_fits(run, fits)}; {ENVIRONMENT} sets the memory granjax may assume "
        "(off: no check)")


def _largest(fits, low: int, high: int) -> int | None:
    """The largest k in [low, high] with fits(k) (fits is monotone decreasing), or None."""
    if high < low or not fits(low):
        return None
    while low < high:
        middle = (low + high + 1) // 2
        low, high = (middle, high) if fits(middle) else (low, middle - 1)
    return low


def _what_fits(run: Run, fits) -> str:
    """Each single change that makes ``run`` fit, as the options to give."""
    ways = []
    chunk = _largest(lambda c: fits(run.with_changes(chunk=c)), 1, run.chunk - 1) if run.times else None
    if chunk is not None:
        ways.append(f"run fewer realizations at a time (--realization-chunk {chunk}, realization_chunk={chunk})")
    if run.save_state and fits(run.with_changes(save_state=False)):
        ways.append("do not save the particle state (no --save-state)")
    if run.box_dims and fits(run.with_changes(box_dims=())):
        ways.append("measure fewer observables (e.g. --observables rho2,kinetic_energy,coarsening_length: "
                    "the correlations, spectra and run-length distributions hold M values each)")
    boxes = _largest(lambda m: fits(run.with_changes(boxes=m)), 3, run.boxes - 1) if run.box_dims else None
    if boxes is not None:
        ways.append(f"use fewer boxes (--boxes {boxes})")
    one_at_a_time = run.with_changes(chunk=1)
    realizations = _largest(lambda r: fits(one_at_a_time.with_changes(realizations=r)), 1, run.realizations - 1)
    if realizations is not None:
        ways.append(f"run at most {realizations} realizations at a time in one process (--realizations "
                    f"{realizations}, then --first-realization for the next block; granjax merge joins them)")
    if not ways:
        least = one_at_a_time.with_changes(realizations=1, save_state=False, box_dims=(), boxes=1)
        n = _largest(lambda k: fits(least.with_changes(n=k)), 2, run.n - 1)
        alone = "even one realization at a time with scalar observables only" if run.times else "even one realization"
        ways.append(f"{alone} does not fit: use fewer particles" + ("" if n is None else f" (at most N = {n:.3g})"))
    return "to fit, " + ", or ".join(ways)


def file_size_limit() -> int | None:
    """This process's file-size limit in bytes (``ulimit -f``), None when unlimited."""
    try:
        import resource
    except ImportError:
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    return None if soft == resource.RLIM_INFINITY else int(soft)


def disk_use(run: Run, output: str | None = None, checkpoint: str | None = None) -> list[tuple[str, int, int]]:
    """What ``run`` writes at least, as (path, largest file, total) in bytes: the
    netCDF file ``output`` (every result and saved state), and the checkpoint
    directory (one unit file per realization chunk and output time, the progress
    file with the chunk's state), both present at once before the checkpoint is
    deleted."""
    results = 8 * run.values_per_time * run.realizations * run.times
    states = 16 * run.n * run.realizations * run.times if run.save_state else 0
    use = []
    if output is not None:
        use.append((output, results + states, results + states))
    if checkpoint is not None:
        unit = 8 * run.values_per_time * run.chunk + (16 * run.n * run.chunk if run.save_state else 0)
        progress = 24 * run.n * run.chunk
        use.append((checkpoint, max(unit, progress), results + states + progress))
    return use


def check_disk(use: list[tuple[str, int, int]]) -> None:
    """Raise :class:`ResourceError` when the files of :func:`disk_use` cannot be
    written: a file larger than the file-size limit, or more on one file system
    than it has free. Sizes are the raw data: the files hold a little more."""
    limit = file_size_limit()
    for path, largest, _ in use:
        if limit is not None and largest > limit:
            raise ResourceError(
                f"{path}: a file of at least {format_bytes(largest)} is written there but this process may write "
                f"files of at most {format_bytes(limit)} (ulimit -f); raise the limit, or save less (fewer "
                "realizations at a time, output times, observables or boxes)")
    by_device: dict[int, list] = {}
    for path, _, total in use:
        directory = os.path.dirname(os.path.abspath(path))
        try:
            device = os.stat(directory).st_dev
        except OSError:
            continue
        by_device.setdefault(device, [directory, 0])[1] += total
    for directory, total in by_device.values():
        free = shutil.disk_usage(directory).free
        if total > free:
            raise ResourceError(
                f"{directory}: this run writes at least {format_bytes(total)} there (output and checkpoint) but "
                f"the disk has {format_bytes(free)} free; free space, write elsewhere, or save less (fewer "
                "realizations, output times, observables or boxes)")


def check_run(model, state, saveat, chunk: int, output=None, remote: bool = False) -> None:
    """:func:`simulate`'s check before any work starts: the memory of the run
    (its initial state ``state`` is already allocated; ``remote``: its chunks
    run on a cluster's workers) and the disk for its files (``output``: a
    :class:`granjax.Output`)."""
    resume = output is not None and output.checkpoint is not None and output.resume \
        and os.path.exists(output.checkpoint)
    run = describe_run(model, state.particles, state.realizations, saveat, chunk, resume=resume, remote=remote)
    check_memory(run)
    if output is not None:
        check_disk(disk_use(run, output.path, output.checkpoint))


__all__ = ["Run", "available_cores", "available_device_memory", "available_memory", "check_disk", "check_memory", "check_run",
           "describe_run", "disk_use", "estimate", "file_size_limit", "format_bytes", "parse_size"]
