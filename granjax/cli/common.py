"""Arguments shared by several subcommands: the model and the initial condition."""

from __future__ import annotations

import argparse
import dataclasses
import os
import zipfile
import zlib

import jax.numpy as jnp
import numpy as np

from .. import resources
from ..errors import InputError
from ..granular import CollapseGuard, GranularGas, engine_named, engine_names
from ..restitution import velocity_dependent
from ..state import State, initial_state, state_from_arrays
from ..sticky import StickyGas


def positive_float(text: str) -> float:
    value = _float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0; got {text}")
    return value


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    model = parser.add_argument_group("model")
    model.add_argument("--model", choices=("sticky", "granular"), required=True)
    model.add_argument("--r0", type=_float, default=0.5, help="restitution at large v_rel (granular; default 0.5)")
    model.add_argument("--delta", type=_float, default=0.001, help="velocity scale of r(v_rel) (default 0.001)")
    model.add_argument("--sigma", type=_float, default=3.0, help="exponent of r(v_rel), 'inf' for the step (default 3)")
    model.add_argument("--engine", default="auto",
                       help=f"granular engine: {', '.join(engine_names())} (default auto: the fastest exact engine "
                            "here; docs/physics.md#engines)")
    model.add_argument("--threads", type=int, default=None, metavar="K",
                       help="engines with threads of their own: realizations run on K threads at once "
                            "(default: every core)")
    model.add_argument(
        "--elastic-tolerance", type=_float, default=None, metavar="TOL",
        help="approximation: treat collisions with 1 - r < TOL as elastic (absent: the exact model)",
    )
    model.add_argument(
        "--elastic-velocity", type=_float, default=None, metavar="V",
        help="regularization: collisions with |v_rel| < V are elastic (absent: the exact model)",
    )
    model.add_argument(
        "--tc-time", type=_float, default=None, metavar="T",
        help="regularization (TC model): a collision of a particle that collided less than T ago is elastic "
             "(absent: the exact model)",
    )
    guard = parser.add_argument_group("collapse guard (granular; docs/physics.md#collapse-guard)")
    guard.add_argument("--guard-window", type=int, default=CollapseGuard.window, metavar="W",
                       help=f"collisions per guard window (default {CollapseGuard.window})")
    guard.add_argument("--guard-patience", type=int, default=None, metavar="P",
                       help="stop at the P-th consecutive flagged window (absent: set by the gas)")
    guard.add_argument("--guard-stall-patience", type=_float, default=None, metavar="S",
                       help="stop at the S-th consecutive window without clock advance; inf switches the "
                            "stall rule off (absent: set by the gas)")


def model_from_args(args: argparse.Namespace):
    if args.model == "sticky":
        return StickyGas()
    engine = engine_from_args(args)
    restitution = velocity_dependent(args.r0, args.delta, args.sigma)
    stall = args.guard_stall_patience
    try:
        guard = CollapseGuard(window=args.guard_window, patience=args.guard_patience,
                              stall_patience=int(stall) if stall is not None and stall.is_integer() else stall)
    except InputError as error:
        raise InputError(f"--guard-window, --guard-patience, --guard-stall-patience: {error}") from None
    return GranularGas(restitution, elastic_tolerance=args.elastic_tolerance, elastic_velocity=args.elastic_velocity,
                       tc_time=args.tc_time, engine=engine, guard=guard)


def engine_from_args(args: argparse.Namespace):
    """The engine of ``--engine NAME`` and ``--threads K``."""
    try:
        return engine_named(args.engine, args.threads)
    except InputError as error:
        raise InputError(f"--engine, --threads: {error}") from None


def add_initial_condition_arguments(parser: argparse.ArgumentParser) -> None:
    ic = parser.add_argument_group("initial condition (either --input, or --n with --length)")
    ic.add_argument("--input", metavar="IC.npz", help="x and v of shape (R, N), rows sorted in [0, length), and length "
                    "(optional: last_collision (R, N) and t, the TC model's memory, as granjax evolve writes them)")
    ic.add_argument("--n", type=int, help="particles per realization (random initial condition)")
    ic.add_argument("--length", type=positive_float, help="ring length L (density N/L; the paper: N = L)")
    ic.add_argument("--realizations", type=int, default=1, help="number of realizations R (default 1)")
    ic.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def state_from_args(args: argparse.Namespace, model=None, saveat=None) -> tuple[State, dict]:
    """The initial state, and the arrays to echo into the output (``x0``, ``v0``
    for a random initial condition). A random one is drawn only after
    :func:`check_memory` (with ``model``: the run of ``model`` saving ``saveat``)."""
    if args.input is not None:
        if args.n is not None:
            raise InputError("give either --input or --n/--length, not both")
        return load_initial_condition(args.input), {}
    if args.n is None:
        raise InputError("give an initial condition: --input IC.npz, or --n N --length L")
    length = args.length if args.length is not None else float(args.n)
    if model is not None:
        check_memory(args, model, saveat)
    state = initial_state(args.seed, args.n, length, args.realizations)
    return state, dict(x0=np.asarray(state.position), v0=np.asarray(state.velocity))


def check_memory(args: argparse.Namespace, model, saveat=None) -> None:
    """Refuse (:class:`granjax.ResourceError`) a run of ``model`` on the random
    initial condition of ``args`` that does not fit in memory, before drawing it."""
    n, realizations = args.n, args.realizations
    if getattr(args, "input", None) is not None or n is None or n < 2 or realizations < 1:
        return  # drawing the state says what is wrong
    chunk = getattr(args, "realization_chunk", None)
    remote = getattr(args, "cluster", None) is not None
    resources.check_memory(resources.describe_run(model, n, realizations, saveat, chunk, initial_state=True,
                                                  remote=remote))


INITIAL_CONDITION_KEYS = ("x", "v", "length")


def load_initial_condition(path: str) -> State:
    """Read IC.npz (``x``, ``v`` real arrays (R, N), scalar ``length``) with
    checks; every problem is one :class:`InputError` naming the file."""
    how = "write one with numpy.savez(path, x=x, v=v, length=L), x and v of shape (R, N)"
    if os.path.isdir(path):
        raise InputError(f"{path}: is a directory, not an .npz file; {how}")
    if not os.path.exists(path):
        raise InputError(f"{path}: no such file")
    try:
        with open(path, "rb") as handle:
            magic = handle.read(6)
        if magic.startswith(b"\x93NUMPY"):
            raise InputError(f"{path}: holds a single array (.npy), not an .npz archive of x, v and length; {how}")
        if not magic.startswith(b"PK"):
            raise InputError(f"{path}: not an .npz file (not a zip archive); {how}")
        with np.load(path, allow_pickle=False) as data:
            missing = [key for key in INITIAL_CONDITION_KEYS if key not in data.files]
            if missing:
                raise InputError(f"{path}: missing key(s) {', '.join(missing)} (it has "
                                 f"{', '.join(data.files) or 'none'}; needs x, v, length); {how}")
            x, v, length = (data[key] for key in INITIAL_CONDITION_KEYS)
            last = data["last_collision"] if "last_collision" in data.files else None
            since = data["t"] if "t" in data.files else np.float64(0.0)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as error:
        if isinstance(error, InputError):
            raise
        raise InputError(f"{path}: not a readable .npz file ({error}); {how}") from None
    for name, array in (("x", x), ("v", v), ("length", length)):
        if not (np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)):
            raise InputError(f"{path}: {name} must hold real numbers; got dtype {array.dtype}")
    if np.ndim(length) != 0:
        raise InputError(f"{path}: length must be a scalar; got shape {np.shape(length)}")
    if x.ndim != 2 or v.ndim != 2:
        raise InputError(f"{path}: x and v must have shape (R, N); got {x.shape} and {v.shape}")
    try:
        state = state_from_arrays(x, v, float(length))
    except InputError as error:
        raise InputError(f"{path}: {error}") from None
    return state if last is None else _with_collision_memory(path, state, last, since)


def _with_collision_memory(path: str, state: State, last, since) -> State:
    """``state`` with the TC model's memory from the file: ``last_collision`` (R, N),
    each particle's last collision time (-inf: none) on the clock of the file's
    ``t`` (as ``granjax evolve`` writes them; 0 without ``t``), so at most t."""
    if not np.issubdtype(last.dtype, np.number) or last.shape != tuple(state.position.shape):
        raise InputError(f"{path}: last_collision must be real numbers of the shape of x "
                         f"{tuple(state.position.shape)}; got {last.dtype} {last.shape}")
    if np.ndim(since) != 0 or not np.isfinite(since):
        raise InputError(f"{path}: t must be a finite scalar; got {since!r}")
    last = last.astype(np.float64)
    if np.any(np.isnan(last)) or np.any(last > since):
        raise InputError(f"{path}: last_collision must hold times <= t = {float(since):g} or -inf (no collision "
                         "yet); it has NaN or later times")
    return dataclasses.replace(state, last_collision=jnp.asarray(last - since))
