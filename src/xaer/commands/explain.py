"""The ``xaer explain`` command's command line: its parser and ``main``; the work is done by
:mod:`xaer.analysis.rollouts`, whose docstring is the command's help."""

from __future__ import annotations

import sys
from collections.abc import Sequence

import xaer  # noqa: F401  (registers the xaer/ ids)
import xaer.analysis.rollouts
from xaer.analysis.rollouts import run_explain
from xaer.commands.help import command_parser, description
from xaer.cultures import CultureError


def main(argv: Sequence[str] | None = None, prog: str = "xaer explain") -> int:
    """``xaer explain [--episodes N] [--seed S] [--out DIR] [--culture NAME_OR_FILE]``."""
    parser = command_parser(
        prog, description(xaer.analysis.rollouts.__doc__),
        "xaer explain --episodes 50 --out runs/explain",
        "xaer explain --culture hard --seed 3")
    parser.add_argument("--episodes", type=int, default=200, help="episodes per policy and task")
    parser.add_argument("--seed", type=int, default=0,
                        help="seeds each task's first reset and the policies' random draws")
    parser.add_argument("--out", default="runs/explain", help="folder for the rendered frames")
    parser.add_argument("--culture", metavar="NAME_OR_FILE",
                        help="explain GridDrive under this culture only (a shipped name or a "
                             "culture file), listing every label (default: none, every "
                             "GridDrive task under its own culture)")
    args = parser.parse_args(argv)
    try:
        return run_explain(args.episodes, args.seed, args.out, args.culture)
    except CultureError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
