"""``granjax merge``: join blocks of one run (a job array, each block with its own
``--first-realization``) into one dataset, equal bit for bit to one run of all
the realizations. Blocks of different runs, or blocks that share realizations,
are refused with the reason."""

from __future__ import annotations

import shlex

from ..dataset import check_output_path, open_dataset, write_netcdf
from ..dataset import merge_runs


def register(commands) -> None:
    parser = commands.add_parser(
        "merge", help="join blocks of realizations of one run (.nc) into one dataset",
        description="Join the netCDF files of blocks of one run (granjax simulate with the same parameters and "
        "different --first-realization) into one file, equal bit for bit to one run of all the realizations. "
        "The blocks must agree in model, engine, times, observables, boxes, seed and kind of initial condition, "
        "and hold disjoint realizations (see docs/scaling.md).",
    )
    parser.add_argument("inputs", nargs="+", metavar="BLOCK.nc", help="the blocks, in any order")
    parser.add_argument("--allow-gaps", action="store_true",
                        help="merge even when realizations between the first and the last are missing")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing OUT.nc")
    parser.add_argument("--output", required=True, metavar="OUT.nc")
    parser.set_defaults(handler=run)


def run(args) -> int:
    check_output_path(args.output, args.overwrite)
    command = shlex.join(["granjax", "merge", *args.inputs, "--output", args.output]
                         + ["--allow-gaps"] * args.allow_gaps)
    merged = merge_runs([open_dataset(path) for path in args.inputs], args.inputs, allow_gaps=args.allow_gaps,
                        command=command)
    write_netcdf(merged, args.output, args.overwrite)
    print(f"wrote {args.output} (realizations {int(merged.realization.min())}-{int(merged.realization.max())}, "
          f"{merged.sizes['realization']} in all, from {len(args.inputs)} files)")
    return 0
