"""The learning evidence's command line (``python -m xaer.commands.bench_evidence``): its
parser and ``main``; the work is done by :mod:`xaer.bench.learning_evidence`, whose docstring
is the command's help."""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path

import xaer.bench.learning_evidence
from xaer.bench.learning_evidence import TASKS, compare, learner_speed, table
from xaer.commands.help import command_parser, description


def main(argv: Sequence[str] | None = None,
         prog: str = "python -m xaer.commands.bench_evidence") -> int:
    """Run the checks, print the table; exit status 1 if one of our runs misses its target."""
    parser = command_parser(
        prog, description(xaer.bench.learning_evidence.__doc__),
        "python -m xaer.commands.bench_evidence --tasks dqn-cartpole --seeds 0,1",
        "python -m xaer.commands.bench_evidence --speed")
    parser.add_argument("--tasks", default=",".join(TASKS),
                        help=f"comma-separated, from {', '.join(TASKS)} (default: all)")
    parser.add_argument("--seeds", default="0", help="comma-separated seeds (default: 0)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: 1)")
    parser.add_argument("--runs", default=None, help="folder for our run folders (default: temp)")
    parser.add_argument("--precision", choices=("fp32", "bf16"), default="fp32",
                        help="our DQN learner's precision (default: fp32)")
    parser.add_argument("--speed", action="store_true",
                        help="instead: gradient steps/s at the paper's sizes, ours against SB3")
    args = parser.parse_args(argv)
    if args.speed:
        print("| learner (batch 256, uniform sample + update) | gradient steps/s |\n|---|---|")
        for row in learner_speed(threads=args.threads):
            print(f"| {row['case']} | {row['steps_per_s']:.0f} |")
        return 0
    names = [t for t in args.tasks.split(",") if t]
    unknown = [t for t in names if t not in TASKS]
    if unknown:
        parser.error(f"unknown task(s) {unknown}; choose from {list(TASKS)}")
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s]
    except ValueError:
        parser.error(f"--seeds must be comma-separated integers, got {args.seeds!r}")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.runs or tmp)
        rows = []
        for name in names:
            for seed in seeds:
                rows.append(compare(name, seed, root, args.threads, args.precision))
                print(table(rows[-1:]).splitlines()[-1], flush=True)
    print(table(rows))
    return int(any(r["xaer"]["eval_mean"] < r["target"] for r in rows))


if __name__ == "__main__":
    raise SystemExit(main())
