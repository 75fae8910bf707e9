"""The ``xaer bench replay`` command's command line: its parser and ``main``; the work is done by
:mod:`xaer.bench.replay`, whose docstring is the command's help."""

from __future__ import annotations

import json

import xaer.bench.replay
from xaer.bench.replay import format_table, run
from xaer.commands.help import command_parser, description


def main(argv: list[str] | None = None, prog: str = "xaer bench replay") -> int:
    """Run the replay benchmark and print one table per capacity."""
    parser = command_parser(prog, description(xaer.bench.replay.__doc__), "xaer bench replay",
                            "xaer bench replay --capacities 14 --rounds 3 --json replay.json")
    parser.add_argument("--capacities", type=int, nargs="+", default=[14, 20],
                        metavar="LOG2", help="capacities as powers of two (default: 14 20)")
    parser.add_argument("--obs-dim", type=int, default=64, help="observation floats")
    parser.add_argument("--labels", type=int, default=40, help="explanation labels")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    parser.add_argument("--seconds", type=float, default=0.4,
                        help="seconds per measurement")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON (default: "
                        "none)")
    args = parser.parse_args(argv)
    if args.labels < 1 or args.labels > 64:
        parser.error("--labels must be between 1 and 64")
    if args.rounds < 1 or args.seconds <= 0 or any(c < 8 or c > 24 for c in args.capacities):
        parser.error("need --rounds >= 1, --seconds > 0 and capacities in 8..24")
    results = []
    for log2 in args.capacities:
        result = run(2**log2, args.obs_dim, args.labels, args.rounds, args.seconds)
        results.append(result)
        print(format_table(result), end="\n\n", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0
