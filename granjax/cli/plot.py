"""``granjax plot``: a quick-look figure of a simulation dataset."""

from __future__ import annotations

from pathlib import Path

from ..dataset import open_dataset
from ..errors import InputError
from ..plot import quicklook, save


def register(commands) -> None:
    plot = commands.add_parser("plot", help="quick-look figure of a simulation dataset (.nc)")
    plot.add_argument("dataset", metavar="OUT.nc")
    plot.add_argument("--output", metavar="PNG", help="figure path (default: OUT.png next to OUT.nc)")
    plot.set_defaults(handler=plot_command)


def plot_command(args) -> int:
    output = Path(args.output) if args.output else Path(args.dataset).with_suffix(".png")
    try:
        figure = quicklook(open_dataset(args.dataset))
    except ValueError as error:
        raise InputError(f"{args.dataset}: {error}") from None
    print(save(figure, output))
    return 0
