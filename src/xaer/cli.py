"""The ``xaer`` command line: explain, bench, and (later) train/score/table/plot/grid."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="xaer", description="Explanation-aware experience replay in rule-dense environments."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    explain = sub.add_parser("explain", help="roll out random and rule-aware policies per task")
    explain.add_argument("--episodes", type=int, default=200)
    explain.add_argument("--seed", type=int, default=0)
    explain.add_argument("--out", default="runs/explain", help="folder for the rendered frames")
    explain.set_defaults(handler=_explain)
    return parser


def _explain(args: argparse.Namespace) -> int:
    from xaer.experiments.explain import run_explain

    return run_explain(episodes=args.episodes, seed=args.seed, out=args.out)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``xaer`` command."""
    args = build_parser().parse_args(argv)
    return int(args.handler(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
