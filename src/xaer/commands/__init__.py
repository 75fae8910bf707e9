"""The ``xaer`` command line. Each command is a module of this package (``xaer.commands.train``,
``xaer.commands.bench_replay``, ...) with its parser and ``main``, calling the library modules
that do the work; this file only routes, importing a command's module when it runs (so
``xaer --help`` stays fast). Library modules never import ``xaer.commands``."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from xaer.commands.help import command_parser

COMMANDS: dict[str, tuple[str, str]] = {
    "explain": ("xaer.commands.explain", "roll out random and rule-aware policies per task"),
    "render": ("xaer.commands.render",
               "save an episode of a task (or of a trained run) as a GIF or PNG frames"),
    "train": ("xaer.commands.train", "train one agent on one task (or resume a run)"),
    "evaluate": ("xaer.commands.evaluate", "play greedy episodes with a trained run's agent"),
    "score": ("xaer.commands.score", "score runs with the paper's protocol"),
    "table": ("xaer.commands.table", "print the Table I layout for a folder of runs"),
    "plot": ("xaer.commands.plot", "plot learning curves for a folder of runs"),
    "summarize": ("xaer.commands.summarize", "reduce run folders to compact summary folders"),
    "grid": ("xaer.commands.grid", "run a grid of (task, variant, seed) runs"),
}
BENCHMARKS: dict[str, tuple[str, str]] = {
    "culture": ("xaer.commands.bench_culture",
                "culture verdicts per second, dialogue and compiled"),
    "env": ("xaer.commands.bench_env", "environment steps per second, single and vectorised"),
    "replay": ("xaer.commands.bench_replay", "replay buffers against cpprb and a NumPy floor"),
    "train": ("xaer.commands.bench_train",
              "end-to-end training throughput against Stable-Baselines3"),
}


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser; each command's own options are parsed by its module."""
    parser = command_parser(
        "xaer",
        "Explanation-aware experience replay in rule-dense environments. xaer COMMAND --help "
        "shows a command's options, their defaults and examples.",
        "xaer explain                          # what the explainer says, no training",
        "xaer train --env xaer/GridDrive-Easy-v0 --steps 2e5 --run-dir runs/easy",
        "xaer evaluate runs/easy --episodes 100",
        "xaer table results/study/modern --stats")
    parser.add_argument("--version", action="store_true", help="print xaer's version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (_, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    bench = sub.add_parser("bench", help="benchmarks against the peers we replace")
    bench_sub = bench.add_subparsers(dest="benchmark", required=True, metavar="BENCHMARK")
    for name, (_, help_text) in BENCHMARKS.items():
        bench_sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``xaer`` command: ``xaer COMMAND [options]``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    if argv[0] == "--version":
        from xaer import __version__

        print(f"xaer {__version__}")
        return 0
    if argv[0] == "bench":
        if len(argv) < 2 or argv[1] not in BENCHMARKS:
            parser.parse_args(argv[:2])  # prints the usage error for an unknown benchmark
            return 2
        module, rest, prog = BENCHMARKS[argv[1]][0], argv[2:], f"xaer bench {argv[1]}"
    elif argv[0] in COMMANDS:
        module, rest, prog = COMMANDS[argv[0]][0], argv[1:], f"xaer {argv[0]}"
    else:
        parser.parse_args(argv[:1])
        return 2
    try:
        return int(importlib.import_module(module).main(rest, prog=prog) or 0)
    except (ValueError, OSError) as exc:  # bad input: one clear line, not a traceback
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C while a command starts (its own handlers come later)
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
