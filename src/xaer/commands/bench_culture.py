"""The ``xaer bench culture`` command's command line: its parser and ``main``; the work is done by
:mod:`xaer.bench.culture`, whose docstring is the command's help."""

from __future__ import annotations

from collections.abc import Sequence

import xaer.bench.culture
from xaer.bench.culture import REFERENCE_VERDICTS_PER_S, bench_culture
from xaer.commands.help import command_parser, description


def main(argv: Sequence[str] | None = None, prog: str = "xaer bench culture") -> int:
    """Print a markdown table of verdict throughput per culture."""
    parser = command_parser(prog, description(xaer.bench.culture.__doc__), "xaer bench culture",
                            "xaer bench culture --cultures hard --moves 10000")
    parser.add_argument("--cultures", default="easy,medium,hard",
                        help="comma-separated shipped culture names or culture files")
    parser.add_argument("--moves", type=int, default=50_000, help="moves judged one at a time")
    parser.add_argument("--batch", type=int, default=1_000_000, help="moves judged in one batch")
    args = parser.parse_args(argv)
    if args.moves < 1 or args.batch < 1:
        parser.error("--moves and --batch must be positive")
    print("| culture | judge() verdicts/s | × reference dialogue* | compiled batch verdicts/s "
          "| table build (once) |")
    print("|---|---|---|---|---|")
    for name in args.cultures.split(","):
        r = bench_culture(name, args.moves, args.batch)
        ref = REFERENCE_VERDICTS_PER_S.get(name)
        ratio = f"{r['single'] / ref:.1f}×" if ref else "—"
        print(f"| {name} | {r['single']:,.0f} | {ratio} | {r['batched']:,.0f} "
              f"| {r['build_s'] * 1000:.0f} ms |")
    print("\n* reference: the paper's dialogue, figures from docs/design.md (not this run)")
    return 0
