"""The ``xaer summarize`` command's command line: its parser and ``main``; the work is done by
:mod:`xaer.analysis.summary`, whose docstring is the command's help."""

from __future__ import annotations

from collections.abc import Sequence

import xaer.analysis.summary
from xaer.analysis.summary import summarize
from xaer.commands.help import command_parser, description
from xaer.training import runs


# Starts as every command module does (docstring, main, command_parser, as in xaer explain):
# the layout of xaer.commands; the arguments after it are summarize's own.
def main(argv: Sequence[str] | None = None, prog: str = "xaer summarize") -> int:
    """``xaer summarize RUN_DIR... --out RESULTS_DIR``: write one summary folder per run."""
    parser = command_parser(
        prog, description(xaer.analysis.summary.__doc__),
        "xaer summarize runs/grid --out results/grid",
        "xaer summarize runs/a runs/b --out results/mine")
    parser.add_argument("runs", nargs="+", help="run folders, or folders holding runs")
    parser.add_argument("--out", required=True, help="folder to write the summary folders to")
    args = parser.parse_args(argv)
    paths = [p for root in args.runs for p in runs.find_runs(root)]
    if not paths:
        parser.error(f"no run folders under {args.runs}")
    names = [p.name for p in paths]
    twins = sorted({n for n in names if names.count(n) > 1})
    if twins:
        raise ValueError(f"several runs share the folder name {twins}; summarize them into "
                         f"separate --out folders")
    for path in paths:
        target = summarize(path, args.out)
        kb = sum(f.stat().st_size for f in target.iterdir()) / 1024
        print(f"{path} -> {target} ({kb:.0f} KB)")
    return 0
