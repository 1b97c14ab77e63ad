"""The ``granjax`` command: evolve, simulate, merge, bench, plot, and the
commands that packages add through the ``granjax.commands`` entry point (the
paper layer's run and demo).

Errors that granjax raises on purpose (bad input, collapse, memory or disk
that runs out) print one line ``granjax: error: ...`` and exit with status 2;
they never show a traceback. An allocation that fails outside granjax's own
memory check (MemoryError, XLA's RESOURCE_EXHAUSTED) is reported the same way.
granjax's warnings print as one line ``granjax: warning: ...``.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import sys
import warnings

COMMANDS_ENTRY_POINT = "granjax.commands"
"""Entry-point group of functions ``register(commands)`` that add subcommands."""


def _use_every_core() -> None:
    """Expose one XLA host device per core (realizations are sharded over them).
    Must run before JAX creates its backends; a user's own XLA_FLAGS win."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={max(cores or 1, 1)}".strip()


def build_parser() -> argparse.ArgumentParser:
    from . import bench, evolve, merge, plot, simulate

    parser = argparse.ArgumentParser(
        prog="granjax",
        description="Exact simulations of the 1D freely cooling granular gas and the sticky gas.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (evolve, simulate, merge, bench, plot):
        module.register(commands)
    for entry in sorted(importlib.metadata.entry_points(group=COMMANDS_ENTRY_POINT), key=lambda entry: entry.name):
        entry.load()(commands)
    return parser


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """granjax's own warnings as one line ``granjax: warning: ...``; others as usual."""
    if category.__module__.startswith("granjax"):
        print(f"granjax: warning: {message}", file=sys.stderr if file is None else file)
    else:
        _python_show_warning(message, category, filename, lineno, file, line)


_python_show_warning = warnings.showwarning


def _out_of_memory(error: BaseException) -> str | None:
    """The one-line report of an allocation that failed outside granjax's own
    checks (a MemoryError, XLA's RESOURCE_EXHAUSTED), else None."""
    text = str(error)
    if isinstance(error, MemoryError) or "RESOURCE_EXHAUSTED" in text:
        first = text.strip().splitlines()[0] if text.strip() else type(error).__name__
        return (f"out of memory ({first[:200]}); run fewer realizations at a time (--realization-chunk), fewer "
                "particles, boxes or observables")
    return None


def main(argv: list[str] | None = None) -> int:
    _use_every_core()
    from ..errors import GranjaxError
    from ..x64 import enable_x64

    enable_x64()
    warnings.showwarning = _show_warning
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
    except Exception as error:
        report = _out_of_memory(error)
        if report is None:
            raise
        print(f"granjax: error: {report}", file=sys.stderr)
        return 2

