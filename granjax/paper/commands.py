"""The paper's commands: ``granjax run`` (the paper-figure experiments) and
``granjax demo`` (a small sticky and granular run, plotted). The command line
finds them through the ``granjax.commands`` entry point (pyproject.toml)."""

from __future__ import annotations

from pathlib import Path

import xarray as xr

from ..dataset import write_netcdf
from ..ensemble import ensemble_mean
from ..plot import Curve, save, scaling_figure
from ..theory import empty_interval_collapse
from .analysis import fit_power_law
from .experiments import discover, run_experiments, select
from .study import (combined_attrs, ensemble, granular_gas, rho2_guide, run_experiments_on_cluster, sticky_gas,
                    time_curves)


def register(commands) -> None:
    run = commands.add_parser(
        "run", help="run a paper-figure experiment (or all of them): netCDF + PNG",
        description="Run the experiment NAME (see `granjax run list`) or all of them, writing their "
        "netCDF files and figures into --output. --quick (default) takes minutes, --tiny seconds, "
        "--full uses the paper's sizes and prints its expected cost first.",
    )
    run.add_argument("name", metavar="NAME", help="experiment name, 'all', or 'list' to list them")
    modes = run.add_mutually_exclusive_group()
    for mode in ("quick", "full", "tiny"):
        modes.add_argument(f"--{mode}", dest="mode", action="store_const", const=mode)
    run.add_argument("--output", metavar="DIR", default="results", help="output folder (default results)")
    run.add_argument(
        "--realizations", metavar="R", type=int,
        help="run R realizations instead of the mode's number (fewer first: where a configuration keeps its "
             "realizations in pieces, smallsigma --full in pieces of 4, the larger run reuses them)",
    )
    run.add_argument(
        "--cluster", metavar="SPEC",
        help="run the experiments' simulations (every parameter set and realization chunk) at once on a Dask "
             "cluster: local, local:W, tcp://HOST:PORT or a scheduler file (needs granjax[distributed])",
    )
    run.set_defaults(handler=run_command, mode="quick")

    demo = commands.add_parser(
        "demo", help="a short sticky and granular run: DIR/demo.nc and DIR/demo.png",
        description="Simulate the sticky gas and the granular gas (N = L = 1000, 4 realizations, "
        "t up to 1000, r0 = 0.5, delta = 0.01, sigma = 3) and plot <rho^2>(t) with the t^(2/3) law and "
        "the E(x, t) collapse.",
    )
    demo.add_argument("--output", metavar="DIR", default="results/demo", help="output folder (default results/demo)")
    demo.set_defaults(handler=demo_command)


def run_command(args) -> int:
    experiments = discover()
    if args.name == "list":
        for name, experiment in experiments.items():
            print(f"{name:12s} {experiment.summary}\n{'':12s} full: {experiment.expected_cost}")
        return 0
    chosen = select(args.name, experiments)
    if args.cluster is None:
        run_experiments(chosen, args.mode, Path(args.output), realizations=args.realizations)
    else:
        run_experiments_on_cluster(chosen, args.mode, Path(args.output), args.cluster, realizations=args.realizations)
    return 0


DEMO = dict(length=1000, realizations=4, times=(1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0), r0=0.5, delta=0.01,
            sigma=3.0, seed=0)


def demo_command(args) -> int:
    for path in run_demo(Path(args.output)):
        print(path)
    return 0


def run_demo(output_dir: Path, config: dict = DEMO) -> tuple[Path, Path]:
    """Simulate both gases on ``config``, write ``demo.nc`` (a ``model`` dimension:
    sticky, granular) and ``demo.png``; return both paths."""
    output_dir.mkdir(parents=True, exist_ok=True)
    runs = {"sticky": sticky_gas(), "granular": granular_gas(config["r0"], config["delta"], config["sigma"])}
    datasets = [ensemble(model, config, config["times"]) for model in runs.values()]
    combined = xr.concat(datasets, dim=xr.Variable("model", list(runs)), combine_attrs="drop_conflicts")
    combined.attrs = combined_attrs(datasets, list(runs))
    combined.attrs.update(title="granjax demo: sticky and granular gas", demo_r0=config["r0"],
                          demo_delta=config["delta"], demo_sigma=config["sigma"])
    data_path = Path(write_netcdf(combined, output_dir / "demo.nc", overwrite=True))
    figure_path = save(demo_figure(combined, config), output_dir / "demo.png")
    return data_path, figure_path


def demo_figure(dataset, config: dict):
    """<rho^2>(t) of both gases with the sticky t^(2/3) law; inset: the E(x, t) collapse."""
    times = dataset["time"].values
    curves, collapsed = [], []
    for index, model in enumerate(dataset["model"].values):
        mean = ensemble_mean(dataset.sel(model=model))
        color = dict(color=f"C{index}")
        curves.append(Curve(times, mean["rho2"].values, str(model), style=color))
        _, scaled = time_curves(mean.sel(time=times[times >= 10]), "E", "run_length",
                                lambda x, e, t, length: empty_interval_collapse(x, e, t), log_binned=True)
        collapsed += [Curve(curve.x, curve.y, style=dict(color, linestyle="none")) for curve in scaled]
    exponent, _, amplitude = fit_power_law(times, curves[0].y, 10.0, times[-1])
    curves.append(rho2_guide(times, 10.0, amplitude, exponent))
    return scaling_figure(
        curves, collapsed, xlabel="t", ylabel=r"$\langle\rho^2\rangle$", inset_xlabel=r"$x/t^{2/3}$",
        inset_ylabel=r"$t^{2/3}E(x,t)$", inset_position="upper left", legend_position="lower right",
        title=f"demo: sticky vs granular (r0 = {config['r0']}, delta = {config['delta']}, sigma = {config['sigma']})",
        note=f"demo run: L = {config['length']}, {config['realizations']} realizations; the granular gas joins "
             "the sticky curve after clustering starts (t_c) and leaves it at t ~ 1/delta",
    )
