"""``granjax simulate``: statistics at a list of output times, written as netCDF.

``--times`` takes a comma-separated list ``T1,T2,...`` or a spaced form:
``logspace:A,B,K`` (K >= 2 times from A to B, equally spaced in log t, A > 0;
the endpoints are exactly A and B) or ``linspace:A,B,K``. All input is checked
before any computation and before any file is touched. A checkpoint
(default OUT.nc.checkpoint) is written after every output time of every
realization chunk; ``--resume`` continues an interrupted run bit for bit; the
checkpoint is deleted once OUT.nc is written. ``--cluster`` runs the same units
on a Dask cluster, ``--first-realization`` runs one block of a larger ensemble
(a job array; ``granjax merge`` joins the blocks); the results are the same, bit
for bit.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys

import numpy as np

from ..dataset import check_output_path
from ..errors import InputError
from ..simulate import Output, SaveAt, simulate
from ..state import initial_state
from . import common


MAX_TIMES = 1_000_000
"""Most output times a spaced --times form may ask for."""


def register(commands) -> None:
    parser = commands.add_parser(
        "simulate", help="evolve to a list of output times and write the paper's statistics (.nc)",
        description="Evolve every realization exactly to each output time, measure the observables "
        "and write them, with full provenance, to a CF-style netCDF file (see docs/datasets.md).",
    )
    common.add_model_arguments(parser)
    common.add_initial_condition_arguments(parser)
    run_group = parser.add_argument_group("what to save")
    run_group.add_argument(
        "--times", required=True, metavar="SPEC",
        help="output times: T1,T2,... (strictly increasing, >= 0), logspace:A,B,K or linspace:A,B,K",
    )
    run_group.add_argument("--boxes", type=int, help="number M of boxes the ring is cut into (default N; 1 <= M <= 16 N)")
    run_group.add_argument("--observables", default="all", metavar="all|NAME,...", help="observables to measure (default all)")
    run_group.add_argument("--save-state", action="store_true", help="also save wrapped positions and velocities")
    run_group.add_argument("--rho-max", type=int, metavar="K", help="largest box occupation kept in P_rho")
    long_run = parser.add_argument_group("long runs")
    long_run.add_argument("--realization-chunk", type=int, metavar="C", help="run at most C realizations at a time")
    long_run.add_argument("--checkpoint", metavar="PATH", help="checkpoint file (default OUT.nc.checkpoint)")
    long_run.add_argument("--resume", action="store_true", help="continue from the checkpoint")
    long_run.add_argument(
        "--progress", action=argparse.BooleanOptionalAction, default=None,
        help="progress bar (default: only on a terminal)",
    )
    scale_out = parser.add_argument_group("scale out (docs/scaling.md)")
    scale_out.add_argument(
        "--cluster", metavar="SPEC",
        help="run on a Dask cluster: local (one worker per core), local:W (W workers), tcp://HOST:PORT or a "
             "scheduler file (needs granjax[distributed]); the result is the same, bit for bit",
    )
    scale_out.add_argument(
        "--first-realization", type=int, metavar="K",
        help="this run holds realizations K .. K+R-1 of the seed's sequence (default 0; a block of a job "
             "array: granjax merge joins the blocks)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an existing OUT.nc")
    parser.add_argument("--output", required=True, metavar="OUT.nc")
    parser.set_defaults(handler=run)


def parse_times(text: str) -> np.ndarray:
    """Output times from ``T1,T2,...``, ``logspace:A,B,K`` or ``linspace:A,B,K``."""
    kind, _, body = text.rpartition(":")
    try:
        values = [float(item) for item in body.split(",")]
    except ValueError:
        raise InputError(f"--times: not a list of numbers: {body!r}") from None
    if kind == "":
        return np.asarray(values)
    if kind not in ("logspace", "linspace"):
        raise InputError(f"--times: unknown form {kind!r} (use T1,T2,..., logspace:A,B,K or linspace:A,B,K)")
    if len(values) != 3 or not values[2].is_integer() or not 2 <= values[2] <= MAX_TIMES:
        raise InputError(f"--times: {kind} needs A,B,K with an integer 2 <= K <= {MAX_TIMES}; got {body!r}")
    start, stop, count = values[0], values[1], int(values[2])
    if kind == "logspace":
        if not start > 0 or not stop > 0:
            raise InputError(f"--times: logspace needs A > 0 and B > 0; got {body!r}")
        times = np.geomspace(start, stop, count)
    else:
        times = np.linspace(start, stop, count)
    times[0] = start
    times[-1] = stop
    return times


def run(args) -> int:
    saveat = SaveAt(parse_times(args.times), args.observables, args.boxes, args.save_state, args.rho_max)
    check_output_path(args.output, args.overwrite)
    model = common.model_from_args(args)
    common.check_memory(args, model, saveat)
    state = _initial_state(args)
    provenance = dict(command=command_line(args), times_spec=args.times)
    if args.input is None:
        provenance.update(seed=args.seed, initial_condition=f"random (seed {args.seed})")
    else:
        provenance.update(initial_condition=f"file {args.input}")
    checkpoint = args.checkpoint or args.output + ".checkpoint"
    try:
        simulate(
            model, state, saveat, realization_chunk=args.realization_chunk, first_realization=_first_realization(args),
            progress=args.progress, attrs=provenance,
            output=Output(args.output, checkpoint=checkpoint, resume=args.resume, overwrite=args.overwrite),
            cluster=args.cluster,
        )
    except KeyboardInterrupt:
        if os.path.exists(checkpoint):
            print(f"granjax: progress kept in {checkpoint}; the same command with --resume continues it",
                  file=sys.stderr)
        raise
    print(f"wrote {args.output}")
    return 0


def _initial_state(args):
    """The initial state: the file, or realizations K .. K+R-1 of the seed's random sequence."""
    if args.input is not None or args.n is None:
        return common.state_from_args(args)[0]
    length = args.length if args.length is not None else float(args.n)
    return initial_state(args.seed, args.n, length, args.realizations, first_realization=_first_realization(args))


def _first_realization(args) -> int:
    return 0 if args.first_realization is None else args.first_realization


def command_line(args) -> str:
    """The parsed command as a canonical command line: defaults spelled out, the
    options that do not apply (granular ones for the sticky gas, random-IC ones
    with --input) left out."""
    skip = {"command", "handler"}
    if args.model == "sticky":
        skip |= {"r0", "delta", "sigma", "engine", "threads", "elastic_tolerance", "elastic_velocity", "tc_time",
                 "guard_window", "guard_patience", "guard_stall_patience"}
    if args.input is not None:
        skip |= {"realizations", "seed"}
    words = ["granjax", "simulate"]
    for key, value in vars(args).items():
        if key in skip or value is None or (value is False and key != "progress"):
            continue
        option = "--" + key.replace("_", "-")
        if value is True:
            words.append(option)
        elif value is False:
            words.append("--no-progress")
        else:
            words += [option, str(value)]
    return shlex.join(words)
