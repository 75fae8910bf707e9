"""The ``xaer bench train`` command's command line: its parser and ``main``; the work is done by
:mod:`xaer.bench.train`, whose docstring is the command's help."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import xaer.bench.train
from xaer.bench.train import (
    BF16_EMULATED,
    EXTRAS,
    PRESETS,
    TASKS,
    cases_of,
    cpu_line,
    cpu_record,
    report,
    run,
)
from xaer.commands.help import command_parser, description


def _names(text: str, allowed: Sequence[str], option: str,
           parser: argparse.ArgumentParser) -> list[str]:
    names = [a.strip() for a in text.split(",") if a.strip()]
    unknown = [a for a in names if a not in allowed]
    if unknown or (not names and option != "--extra"):
        parser.error(f"{option} takes {', '.join(allowed)} (comma-separated); got {text!r}")
    return names


def main(argv: list[str] | None = None, prog: str = "xaer bench train") -> int:
    """``xaer bench train [--algos dqn,sac,td3] [--preset modern,paper] [--threads N]
    [--json] ...``."""
    parser = command_parser(
        prog, description(xaer.bench.train.__doc__),
        "xaer bench train                  # about 1.5 minutes",
        "xaer bench train --algos dqn --preset modern --threads 1 --no-sb3",
        "xaer bench train --repeats 2 --json > bench.json")
    # The training benchmark's own options, alike other commands' only as argparse calls.
    parser.add_argument("--algos", default="dqn,sac,td3",
                        help="comma-separated: dqn, sac, td3 (default all three)")
    parser.add_argument("--preset", default="modern,paper",
                        help="comma-separated presets: modern, paper (default both)")
    parser.add_argument("--extra", default="",
                        help="further cases under each preset: bf16 (every algorithm), "
                             "expected (DQN) (comma-separated; default none)")
    parser.add_argument("--xaer-steps", type=float, default=1e5,
                        help="env steps timed per xaer case (default 1e5)")
    parser.add_argument("--sb3-steps", type=float, default=1e4,
                        help="env steps timed for Stable-Baselines3 (default 1e4)")
    parser.add_argument("--no-sb3", action="store_true",
                        help="leave Stable-Baselines3 out (no ratios)")
    parser.add_argument("--learning-starts", type=float, default=4096,
                        help="env steps before learning, for both (default 4096)")
    parser.add_argument("--num-envs", type=int, default=None,
                        help="envs in xaer's vector env (default: the preset's, 64 or 1)")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch threads of every case and of the matmul roofline "
                             "(default: torch's)")
    parser.add_argument("--repeats", type=int, default=1,
                        help="measure every case this many times in turn, keep the fastest")
    parser.add_argument("--profile", action="store_true",
                        help="profile 20 learner steps per case: the share of time in matrix "
                             "products, their GFLOP/s inside the step, the top operators")
    parser.add_argument("--json", action="store_true",
                        help='print JSON instead of a markdown table: {"cpu": {...}, '
                             '"cases": [one object per case]}')
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.threads is not None and args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    algos = _names(args.algos, tuple(TASKS), "--algos", parser)
    presets = _names(args.preset, PRESETS, "--preset", parser)
    extras = _names(args.extra, tuple(EXTRAS), "--extra", parser)
    cpu = cpu_record(args.threads)
    if not args.json:
        print(cpu_line(cpu) + "\n", flush=True)
    if not cpu["native_bf16"] and any(c.precision == "bf16"
                                      for c in cases_of(algos, presets, extras)):
        print(BF16_EMULATED, file=sys.stderr, flush=True)
    measurements = run(algos, presets, int(args.xaer_steps), int(args.sb3_steps),
                       int(args.learning_starts), args.num_envs, args.threads, args.repeats,
                       extras, sb3=not args.no_sb3, profile=args.profile)
    if args.json:
        print(json.dumps({"cpu": cpu, "cases": [m.as_dict() for m in measurements]},
                         indent=2))
    else:
        print(report(measurements))
    return 0
