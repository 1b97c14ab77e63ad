"""Arguments shared by several subcommands: the model and the initial condition."""

from __future__ import annotations

import argparse
import zipfile

import numpy as np

from ..errors import InputError
from ..granular import ENGINES, GranularGas, NativeEngine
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
    model.add_argument("--engine", default="auto", help="granular engine: auto (fastest exact), jax, native")
    model.add_argument("--threads", type=int, default=None, metavar="K",
                       help="native engine: realizations run on K threads at once (default: every core)")
    model.add_argument(
        "--elastic-tolerance", type=_float, default=None, metavar="TOL",
        help="approximation: treat collisions with 1 - r < TOL as elastic (absent: the exact model)",
    )


def model_from_args(args: argparse.Namespace):
    if args.model == "sticky":
        return StickyGas()
    if args.engine not in ENGINES:
        raise InputError(f"--engine must be one of {', '.join(ENGINES)}; got {args.engine!r}")
    if args.threads is not None and args.engine != "native":
        raise InputError("--threads applies to the native engine only: add --engine native")
    engine = NativeEngine(args.threads) if args.engine == "native" else ENGINES[args.engine]()
    restitution = velocity_dependent(args.r0, args.delta, args.sigma)
    return GranularGas(restitution, elastic_tolerance=args.elastic_tolerance, engine=engine)


def add_initial_condition_arguments(parser: argparse.ArgumentParser) -> None:
    ic = parser.add_argument_group("initial condition (either --input, or --n with --length)")
    ic.add_argument("--input", metavar="IC.npz", help="x and v of shape (R, N), rows sorted in [0, length), and length")
    ic.add_argument("--n", type=int, help="particles per realization (random initial condition)")
    ic.add_argument("--length", type=positive_float, help="ring length L (density N/L; the paper: N = L)")
    ic.add_argument("--realizations", type=int, default=1, help="number of realizations R (default 1)")
    ic.add_argument("--seed", type=int, default=0, help="random seed (default 0)")


def state_from_args(args: argparse.Namespace) -> tuple[State, dict]:
    """The initial state, and the arrays to echo into the output (``x0``, ``v0``
    for a random initial condition)."""
    if args.input is not None:
        if args.n is not None:
            raise InputError("give either --input or --n/--length, not both")
        return load_initial_condition(args.input), {}
    if args.n is None:
        raise InputError("give an initial condition: --input IC.npz, or --n N --length L")
    length = args.length if args.length is not None else float(args.n)
    state = initial_state(args.seed, args.n, length, args.realizations)
    return state, dict(x0=np.asarray(state.position), v0=np.asarray(state.velocity))


def load_initial_condition(path: str) -> State:
    """Read IC.npz (``x``, ``v`` float arrays (R, N), scalar ``length``) with checks."""
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [key for key in ("x", "v", "length") if key not in data.files]
            if missing:
                raise InputError(f"{path}: missing key(s) {', '.join(missing)} (needs x, v, length)")
            x, v, length = data["x"], data["v"], data["length"]
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise InputError(f"{path}: not a readable .npz file ({error})") from None
    if np.ndim(length) != 0:
        raise InputError(f"{path}: length must be a scalar; got shape {np.shape(length)}")
    if x.ndim != 2 or v.ndim != 2:
        raise InputError(f"{path}: x and v must have shape (R, N); got {x.shape} and {v.shape}")
    return state_from_arrays(x, v, float(length))
