"""The ``xaer plot`` command's command line: its parser and ``main``; the work is done by
:mod:`xaer.analysis.plot`, whose docstring is the command's help."""

from __future__ import annotations

from collections.abc import Sequence

import xaer.analysis.plot
from xaer.analysis.grouping import (
    LABEL_AUTO,
)
from xaer.analysis.plot import plot_cluster_shares, plot_runs
from xaer.analysis.results import load_results
from xaer.commands.help import command_parser, description
from xaer.commands.options import add_roots


# Starts as every command module does (docstring, main, command_parser, ROOT... as in
# xaer table): the layout of xaer.commands; the options after ROOT... are plot's own.
def main(argv: Sequence[str] | None = None, prog: str = "xaer plot") -> int:
    """``xaer plot ROOT... --out FILE.png [--mean | --clusters]``."""
    parser = command_parser(
        prog, description(xaer.analysis.plot.__doc__),
        "xaer plot results/study/modern --out curves.png            # median and IQR",
        "xaer plot results/study/sac --mean --out sac.svg           # mean and seed range",
        "xaer plot runs/grid --clusters --out clusters.png          # buffer shares")
    add_roots(parser)
    parser.add_argument("--out", required=True, help="image file to write (.png, .svg, .pdf)")
    parser.add_argument("--bins", type=int, help="step bins along the x axis of learning curves "
                        "from run folders (default 40)")
    parser.add_argument("--mean", action="store_true",
                        help="plot the mean episode return per bin (band: the lowest and highest "
                             "seed's mean) instead of the median and its IQR")
    parser.add_argument("--clusters", action="store_true",
                        help="plot cluster shares of the buffer and of sampled batches instead")
    parser.add_argument("--label-by", default=LABEL_AUTO, metavar="auto|FIELD[,FIELD]",
                        help="config fields that tell runs of one variant apart (see xaer table)")
    args = parser.parse_args(argv)
    if args.clusters and (args.bins is not None or args.mean):
        parser.error("--bins and --mean go with learning curves, not --clusters")
    bins = 40 if args.bins is None else args.bins
    if bins < 1:
        parser.error("--bins must be at least 1")
    runs = load_results(args.roots)
    if not runs:
        parser.error(f"no run or summary folders under {args.roots}")
    if args.clusters:
        print(plot_cluster_shares(runs, args.out, args.label_by))
    else:
        print(plot_runs(runs, args.out, bins, args.label_by,
                        "mean" if args.mean else "median"))
    return 0
