"""The ``xaer bench env`` command's command line: its parser and ``main``; the work is done by
:mod:`xaer.bench.env`."""

from __future__ import annotations

import json
import platform
from collections.abc import Sequence
from pathlib import Path

import xaer  # noqa: F401  (registers the xaer/ ids)
from xaer.bench.env import check_targets, format_table, run_bench
from xaer.commands.help import command_parser
from xaer.envs.registration import task_ids


def main(argv: Sequence[str] | None = None, prog: str = "xaer bench env") -> int:
    """``xaer bench env [--envs ID ...] [--num-envs 1 64 1024] [--seconds S] [--repeats R]``."""
    parser = command_parser(
        prog,
        "Environment steps/s under random actions, resets included, single and vectorised, "
        "with ratios to reference figures of docs/design.md.",
        "xaer bench env", "xaer bench env --envs xaer/GridDrive-Easy-v0 --num-envs 1 64 --json "
        "env.json")
    parser.add_argument("--envs", nargs="+", default=None, help="task ids (default: all nine)")
    parser.add_argument("--num-envs", nargs="+", type=int, default=[1, 64, 1024],
                        help="vector env sizes measured")
    parser.add_argument("--seconds", type=float, default=0.5, help="time per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="measurements per median")
    parser.add_argument("--json", type=Path, default=None,
                        help="also write results here (default: none)")
    args = parser.parse_args(argv)
    known = task_ids()
    env_ids = args.envs or known
    unknown = [e for e in env_ids if e not in known]
    if unknown:
        parser.error(f"unknown task ids {unknown}; known: {known}")
    if min(args.num_envs) < 1 or args.seconds <= 0 or args.repeats < 1:
        parser.error("--num-envs must be >= 1, --seconds > 0 and --repeats >= 1")

    machine = f"{platform.machine()}, {platform.python_implementation()} "
    machine += f"{platform.python_version()}, {len(_cpus())} CPUs usable"
    print(f"{prog}: random actions, resets included; median of {args.repeats} x "
          f"{args.seconds:g} s; {machine}; load average {_load()}")
    rows = run_bench(env_ids, args.num_envs, args.seconds, args.repeats)
    print(format_table(rows, args.num_envs))
    print("reference = the paper's public code, steps/s with resets, taken from docs/design.md "
          "(measured earlier on a 2-core x86-64 machine, NOT in this run); ratios are ours / "
          "reference. /CPU-s = steps per CPU-second of this process, which other processes "
          "sharing the CPUs disturb less than wall-clock figures.")
    for row in rows:
        for where, value in [("single", row["single"]), *row["vector"].items()]:
            if isinstance(value, str):
                print(f"{row['env']} {where}: {value}")
    for line in check_targets(rows):
        print(line)
    print(f"load average at the end: {_load()} (other processes on these CPUs slow every figure)")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"machine": machine, "rows": rows}, indent=2))
    return 0


def _load() -> str:
    import os

    try:
        return ", ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def _cpus() -> set[int]:
    import os

    try:
        return os.sched_getaffinity(0)
    except AttributeError:  # not Linux
        return set(range(os.cpu_count() or 1))
