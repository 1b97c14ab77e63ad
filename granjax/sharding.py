"""Split the realization axis over devices.

Realizations are independent, so a function of (R, ...) arrays runs as one
``shard_map`` over a 1D mesh named ``"realization"``: every device gets R / D
realizations and runs its own loop (no communication at all; a device whose
realizations are done does not wait for the others until the end). When R does
not divide, the last realization is repeated to pad and the copies are dropped.
Each realization's arithmetic is the same on any number of devices.

On one CPU host, ``XLA_FLAGS=--xla_force_host_platform_device_count=<cores>``
(set before JAX starts; the CLI does it) makes each core a device.

Several hosts: one process per host with :func:`jax.distributed.initialize`,
each with its own share of realizations (docs/scaling.md has a worked example).
Only local devices are used (``jax.local_devices()``), so no array ever spans
hosts and results do not depend on the number of hosts.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

AXIS = "realization"


def local_devices() -> tuple:
    """The devices of this process that realizations are split over."""
    return tuple(jax.local_devices())


def realization_mesh(devices=None) -> Mesh:
    """A 1D mesh named "realization" over ``devices`` (default: all local devices)."""
    return Mesh(np.array(devices if devices is not None else local_devices()), (AXIS,))


def map_realizations(fn: Callable, split: tuple, replicated: tuple = (), static: dict | None = None,
                     devices=None):
    """``fn(*split, *replicated, **static)`` with the leading axis of ``split`` shared out.

    ``split``: arrays whose axis 0 is the realization axis (same length R);
    ``replicated``: pytrees every device gets whole; ``static``: hashable keyword
    arguments of ``fn``. ``fn`` must map realizations independently and return
    a tuple of arrays whose axis 0 is R. On one device this is just ``fn``.
    """
    static = static or {}
    devices = tuple(devices) if devices is not None else local_devices()
    if len(devices) == 1:
        return fn(*split, *replicated, **static)
    rows = split[0].shape[0]
    padded = -(-rows // len(devices)) * len(devices)
    split = tuple(_pad_rows(a, padded) for a in split)
    mapped = _sharded(fn, tuple(sorted(static.items())), len(split), len(replicated), devices)
    return tuple(out[:rows] for out in mapped(*split, *replicated))


def _pad_rows(array, rows):
    extra = rows - array.shape[0]
    return array if extra == 0 else jnp.concatenate([array, jnp.repeat(array[-1:], extra, axis=0)])


@functools.lru_cache(maxsize=32)
def _sharded(fn, static_items, n_split, n_replicated, devices):
    body = functools.partial(fn, **dict(static_items))
    specs = (PartitionSpec(AXIS),) * n_split + (PartitionSpec(),) * n_replicated
    return jax.jit(jax.shard_map(body, mesh=realization_mesh(devices), in_specs=specs,
                                 out_specs=PartitionSpec(AXIS), check_vma=False))
