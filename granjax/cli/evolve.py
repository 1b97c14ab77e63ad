"""``granjax evolve``: one state to time T, written as .npz (the engines' contract)."""

from __future__ import annotations

import numpy as np

from ..dataset import atomic_path
from ..errors import InputError
from ..model import evolve
from . import common


def register(commands) -> None:
    parser = commands.add_parser(
        "evolve", help="evolve an initial condition to time T and write x, v, collisions (.npz)",
        description="Evolve to time --t exactly. OUT.npz holds x (wrapped into [0, L)), v (R, N), "
        "collisions (R,) (sticky: merges), for the TC model (--tc-time) last_collision (R, N) and, for a random "
        "initial condition, x0 and v0.",
    )
    common.add_model_arguments(parser)
    parser.add_argument("--t", type=float, required=True, help="final time T >= 0")
    common.add_initial_condition_arguments(parser)
    parser.add_argument("--output", required=True, metavar="OUT.npz")
    parser.set_defaults(handler=run)


def run(args) -> int:
    if not args.output.endswith(".npz"):
        raise InputError(f"--output must end in .npz; got {args.output}")
    model = common.model_from_args(args)
    state, echo = common.state_from_args(args, model)
    final, collisions = evolve(model, state, args.t)
    if final.last_collision is not None:
        echo = dict(echo, last_collision=np.asarray(final.last_collision))
    with atomic_path(args.output) as tmp, open(tmp, "wb") as handle:
        np.savez(
            handle,
            x=np.asarray(final.wrapped_position()),
            v=np.asarray(final.velocity),
            collisions=np.asarray(collisions, dtype=np.int64),
            length=np.float64(final.length),
            t=np.float64(args.t),
            **echo,
        )
    print(f"wrote {args.output}")
    return 0
