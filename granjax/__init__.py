"""granjax: exact, batched JAX simulations of the 1D freely cooling granular gas
and the sticky gas on a ring (Shinde, Das & Rajesh, Phys. Rev. E 79, 021303 (2009)).

Public API: models (:class:`StickyGas`; :class:`GranularGas` with a restitution
from :func:`velocity_dependent`, :func:`constant` or :func:`elastic`, an engine
strategy :class:`AutoEngine`, :class:`JaxEngine`, :class:`NativeEngine` or
:class:`GhostEngine`, and a
:class:`CollapseGuard`), states (:func:`initial_state`, :func:`state_from_arrays`),
:func:`evolve` to one time, :func:`simulate` to many output times with on-device
observables (:class:`SaveAt` says what to save, :class:`Output` where the files
go) returning an ``xarray.Dataset``, on this process or a Dask cluster
(``simulate(..., cluster=...)``, :func:`connect`, :func:`simulate_many`), blocks
of one ensemble joined by :func:`merge_runs`, and the ensemble and theory helpers. Call
:func:`enable_x64` first: granjax needs float64 and never switches it on by
itself on import. The paper's studies, estimators and generated pages are
:mod:`granjax.paper`, a layer on top of this library.
"""

import importlib
import warnings

from . import ensemble, granular, observables, sticky, theory
from ._version import __version__
from .dataset import merge_runs, open_dataset, write_netcdf
from .distributed import connect
from .ensemble import ensemble_mean, local_slope, log_bin, power_law_fit
from .errors import GranjaxError, InelasticCollapseError, InputError, ResourceError
from .granular import (AutoEngine, CollapseGuard, EngineResult, GhostEngine, GranularGas, JaxEngine,
                       NativeEngine, Status)
from .model import Model, evolve
from .observables import measure
from .restitution import constant, elastic, velocity_dependent
from .simulate import Output, SaveAt, simulate, simulate_many
from .state import State, initial_state, state_from_arrays
from .sticky import StickyGas
from .theory import collapse_quality, crossover_time, iia_correlation_laplace
from .x64 import enable_x64, require_x64

_MOVED = {"analysis": "granjax.paper.analysis", "study": "granjax.paper.study",
          "experiments": "granjax.paper.experiments"}
"""Deprecated names ``granjax.<name>`` of paper-layer modules (:mod:`granjax.paper`):
each imports its module with a DeprecationWarning, until the next release."""


def __getattr__(name):
    if name in _MOVED:
        warnings.warn(f"granjax.{name} is {_MOVED[name]} now; granjax.{name} goes in the next release",
                      DeprecationWarning, stacklevel=2)
        return importlib.import_module(_MOVED[name])
    raise AttributeError(f"module 'granjax' has no attribute {name!r}")


__all__ = [
    "AutoEngine", "CollapseGuard", "EngineResult", "GhostEngine", "GranjaxError", "GranularGas",
    "InelasticCollapseError", "InputError", "JaxEngine", "Model", "NativeEngine", "Output", "ResourceError", "SaveAt",
    "State", "Status",
    "StickyGas", "__version__", "collapse_quality", "connect", "constant", "crossover_time", "elastic",
    "enable_x64", "ensemble", "ensemble_mean", "evolve", "granular", "iia_correlation_laplace", "initial_state",
    "local_slope", "log_bin", "measure", "merge_runs", "observables", "open_dataset", "power_law_fit",
    "require_x64", "simulate", "simulate_many", "state_from_arrays", "sticky", "theory", "velocity_dependent",
    "write_netcdf",
]
