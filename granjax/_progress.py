"""The progress bar of a run's work units, on standard error."""

from __future__ import annotations

import sys

from tqdm import tqdm


def progress_bar(total: int, done: int, progress: bool | None) -> tqdm:
    """A bar of ``total`` work units, ``done`` of them complete (``progress``
    None: shown only on a terminal)."""
    show = progress if progress is not None else sys.stderr.isatty()
    return tqdm(total=total, initial=done, disable=not show, desc="simulate", unit="output", file=sys.stderr,
                dynamic_ncols=True)
