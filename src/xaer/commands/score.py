"""The ``xaer score`` command's command line: its parser and ``main``; the work is done by
:mod:`xaer.analysis.scoring`, whose docstring is the command's help."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict

import xaer.analysis.scoring
from xaer.analysis.results import load_result
from xaer.analysis.scoring import (
    ITERATION_STEPS,
    REGIONS,
    best_mean,
    best_region,
    paper_score,
    result_iteration_curve,
    result_region_stats,
)
from xaer.commands.help import command_parser, description
from xaer.training import runs


def main(argv: Sequence[str] | None = None, prog: str = "xaer score") -> int:
    """``xaer score RUN_DIR...``: print each run's paper score, region median and best
    region mean."""
    parser = command_parser(
        prog, description(xaer.analysis.scoring.__doc__),
        "xaer score runs/grid", "xaer score results/study/dqn --json",
        "xaer score runs/grid --regions 10 --iteration-steps 4000")
    parser.add_argument("runs", nargs="+",
                        help="run or summary folders, or folders holding them")
    parser.add_argument("--regions", type=int, default=REGIONS,
                        help=f"equal spans of steps the region statistics split a run into "
                             f"(default {REGIONS}: regions of 5%% each)")
    parser.add_argument("--iteration-steps", type=int, default=ITERATION_STEPS, metavar="N",
                        help=f"environment steps per training iteration for the paper's score "
                             f"(default {ITERATION_STEPS}; other values are exact from run "
                             "folders, approximate from summaries)")
    parser.add_argument("--json", action="store_true", help="print JSON lines instead of text")
    args = parser.parse_args(argv)
    if args.iteration_steps < 1:
        parser.error(f"--iteration-steps must be at least 1, got {args.iteration_steps}")
    paths = [p for root in args.runs for p in runs.find_results(root)]
    if not paths:
        parser.error(f"no run or summary folders under {args.runs}")
    for path in paths:
        run = load_result(path)
        stats = result_region_stats(run, args.regions)
        paper = paper_score([result_iteration_curve(run, args.iteration_steps)])
        median, mean = best_region(stats), best_mean(stats)
        if args.json:
            print(json.dumps({"run": str(path), "complete": run.complete, **asdict(paper),
                              "region_median": asdict(median), "best_mean": mean.mean,
                              "best_mean_region": mean.region}))
        else:
            state = "" if run.complete else f"  (incomplete: {run.steps_done}/{run.total_steps})"
            print(f"{path}: paper score {paper}  chunk {paper.chunk + 1}, "
                  f"{paper.iterations} iterations  |  region median {median} "
                  f"(region {median.region + 1}/{args.regions})  |  best mean {mean} "
                  f"(region {mean.region + 1}){state}")
    return 0
