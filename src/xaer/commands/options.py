"""Options that several commands take with one meaning, each built here once so that their
help reads the same in every command."""

from __future__ import annotations

import argparse


def add_roots(parser: argparse.ArgumentParser) -> None:
    """The ``ROOT...`` positional of the commands that read run and summary folders."""
    parser.add_argument("roots", nargs="+", metavar="ROOT",
                        help="folders holding run or summary folders (searched recursively)")
