"""Registry and runner of the paper-figure experiments.

An experiment is a module ``experiments/<stem>.py`` (found in the source
checkout next to the package, or in ``$GRANJAX_EXPERIMENTS``) that defines

- ``NAME``: the paper's figure label (defaults to the file stem),
- ``ORDER``: its place in the paper (``granjax run all`` runs in this order),
- ``TINY``, ``QUICK``, ``FULL``: configuration dicts (seconds for the test
  suite; minutes on a laptop; the paper's sizes),
- ``expected_cost``: a sentence on the cost of the ``FULL`` run,
- ``run(config, output_dir) -> list[Path]``: writes netCDF files and PNGs,
- optionally ``ANALYSES``: {file name: ``analyse(dataset, config, output_dir)``}, the
  part of ``run`` that turns the simulated data into that file and its figure, for
  files whose published dataset holds everything it reads
  (``python -m granjax.paper.docs reanalyse``).

The runner adds ``config["mode"]`` ("tiny", "quick" or "full") so figures can
say what kind of run they show. Files whose name starts with ``_`` are skipped.
What the experiments share (models, resumable ensemble pieces, labels) is in
:mod:`granjax.paper.study`, their fits in :mod:`granjax.paper.analysis`.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
import time as wallclock
from pathlib import Path
from types import ModuleType
from typing import Callable, Iterable


from .. import validate
from ..errors import GranjaxError, InputError

EXPERIMENTS_ENV = "GRANJAX_EXPERIMENTS"
MODES = ("tiny", "quick", "full")


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One discovered experiment module."""

    name: str
    module: ModuleType

    @property
    def summary(self) -> str:
        return (self.module.__doc__ or "").strip().splitlines()[0] if self.module.__doc__ else ""

    @property
    def expected_cost(self) -> str:
        return self.module.expected_cost

    def config(self, mode: str, realizations: int | None = None) -> dict:
        """The configuration of ``mode``; ``realizations`` replaces its number of
        realizations (that of the plans that set their own stays)."""
        if mode not in MODES:
            raise InputError(f"mode must be one of {', '.join(MODES)}; got {mode!r}")
        config = {**getattr(self.module, mode.upper()), "mode": mode}
        if realizations is not None:
            config["realizations"] = validate.integer("realizations", realizations, 1)
        return config

    def run(self, mode: str, output_dir: Path, realizations: int | None = None) -> list[Path]:
        output_dir = Path(output_dir)
        config = self.config(mode, realizations)
        output_dir.mkdir(parents=True, exist_ok=True)
        return [Path(path) for path in self.module.run(config, output_dir)]


def experiments_directory() -> Path:
    """``$GRANJAX_EXPERIMENTS`` if set, else ``experiments/`` of the source checkout."""
    configured = os.environ.get(EXPERIMENTS_ENV)
    directory = Path(configured) if configured else Path(__file__).resolve().parents[2] / "experiments"
    if not directory.is_dir():
        raise InputError(
            f"no experiments directory at {directory}; set ${EXPERIMENTS_ENV} to the experiments/ "
            "folder of a granjax source checkout"
        )
    return directory


def discover(directory: Path | None = None) -> dict[str, Experiment]:
    """All experiments in ``directory`` (default :func:`experiments_directory`), in paper order."""
    directory = Path(directory) if directory is not None else experiments_directory()
    found = []
    for path in sorted(directory.glob("*.py")):
        if path.name.startswith("_"):
            continue
        module = _load(path)
        found.append((getattr(module, "ORDER", 1000), Experiment(getattr(module, "NAME", path.stem), module)))
    found.sort(key=lambda item: (item[0], item[1].name))
    return {experiment.name: experiment for _, experiment in found}


def _load(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"granjax_experiment_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    missing = [key for key in ("TINY", "QUICK", "FULL", "expected_cost", "run") if not hasattr(module, key)]
    if missing:
        raise GranjaxError(f"experiment {path} lacks {', '.join(missing)}")
    return module


def select(name: str, experiments: dict[str, Experiment]) -> list[Experiment]:
    """``"all"``, or the one experiment called ``name`` (case-insensitive; file stems work too)."""
    if name.lower() == "all":
        return list(experiments.values())
    for experiment in experiments.values():
        if name.lower() in (experiment.name.lower(), Path(experiment.module.__file__).stem.lower()):
            return [experiment]
    raise InputError(f"no experiment {name!r}; known: all, {', '.join(experiments)}")


def run_experiments(
    experiments: Iterable[Experiment], mode: str, output_dir: Path, report: Callable[[str], None] = print,
    realizations: int | None = None,
) -> list[Path]:
    """Run each experiment into ``output_dir``, reporting names, wall times and
    written files (``realizations``: :meth:`Experiment.config`)."""
    written = []
    for experiment in experiments:
        report(f"== {experiment.name} ({mode}): {experiment.summary}")
        if mode == "full":
            report(f"   expected cost: {experiment.expected_cost}")
        start = wallclock.perf_counter()
        paths = experiment.run(mode, output_dir, realizations)
        report(f"   {wallclock.perf_counter() - start:.1f} s")
        for path in paths:
            report(f"   wrote {path}")
        written += paths
    return written
