"""The ``granjax`` command: evolve, simulate, merge, bench, run, plot, demo.

Errors that granjax raises on purpose (bad input, collapse) print one line
``granjax: error: ...`` and exit with status 2; they never show a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys


def _use_every_core() -> None:
    """Expose one XLA host device per core (realizations are sharded over them).
    Must run before JAX creates its backends; a user's own XLA_FLAGS win."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={max(cores or 1, 1)}".strip()


def build_parser() -> argparse.ArgumentParser:
    from . import bench, evolve, figures, merge, simulate

    parser = argparse.ArgumentParser(
        prog="granjax",
        description="Exact simulations of the 1D freely cooling granular gas and the sticky gas.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (evolve, simulate, merge, bench, figures):
        module.register(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    _use_every_core()
    from ..errors import GranjaxError
    from ..x64 import enable_x64

    enable_x64()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except GranjaxError as error:
        print(f"granjax: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("granjax: interrupted", file=sys.stderr)
        return 130

