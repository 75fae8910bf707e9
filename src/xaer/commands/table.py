"""The ``xaer table`` command's command line: its parser and ``main``; the work is done by
:mod:`xaer.analysis.table`, whose docstring is the command's help."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import xaer.analysis.table
from xaer.analysis.grouping import (
    LABEL_AUTO,
    mixed_provenance,
)
from xaer.analysis.results import Result, load_results
from xaer.analysis.scoring import REGIONS
from xaer.analysis.table import results_table, table1, with_variant_legend, write_block
from xaer.commands.help import command_parser, description
from xaer.commands.options import add_roots


def _baseline_arm(parser: argparse.ArgumentParser, text: str | None) -> dict[str, str]:
    """``--baseline-arm FIELD=VALUE[,FIELD=VALUE]`` as field -> value."""
    if text is None:
        return {}
    arm = {}
    for item in (part.strip() for part in text.split(",")):
        field, sep, value = item.partition("=")
        if not sep or not field.strip() or not value.strip():
            parser.error(f"--baseline-arm wants FIELD=VALUE[,FIELD=VALUE], got {text!r}")
        arm[field.strip()] = value.strip()
    return arm


def build_parser(prog: str = "xaer table") -> argparse.ArgumentParser:
    """``xaer table``'s options."""
    parser = command_parser(
        prog, description(xaer.analysis.table.__doc__),
        "xaer table results/study/modern                  # Table I's layout, paper scores",
        "xaer table results/study/sac --stats --measures score,final --holm",
        "xaer table results/study/modern --table1 --out table1.md")
    add_roots(parser)
    # xaer table's own options, alike other commands' (and each other) only as argparse calls;
    # ROOT..., which other commands take with the same meaning, is commands.options'.
    parser.add_argument("--regions", type=int, default=REGIONS,
                        help=f"equal spans of steps a run is split into (default {REGIONS}: "
                             "the paper's regions of 5%% each)")
    parser.add_argument("--out", help="also write the markdown table to this file")
    parser.add_argument("--into", metavar="MARKDOWN",
                        help="also put the table into this markdown file, between the lines "
                             "'<!-- begin xaer table NAME -->' and '<!-- end xaer table NAME "
                             "-->' (NAME: --block), replacing what was there")
    parser.add_argument("--block", metavar="NAME", help="with --into: the block's name")
    parser.add_argument("--mean", action="store_true",
                        help="also report the best region mean (read it where the median is "
                             "pinned, e.g. at -1)")
    parser.add_argument("--label-by", default=LABEL_AUTO, metavar="auto|FIELD[,FIELD]",
                        help="config fields that tell runs of one variant apart into cells "
                             "(default auto: those whose values differ)")
    parser.add_argument("--stats", action="store_true",
                        help="per cell over seeds and measure: IQM and P(> baseline) with 95%% "
                             "stratified bootstrap CIs (rliable), an exact permutation "
                             "p-value, and notes on what the intervals cannot show")
    parser.add_argument("--table1", action="store_true",
                        help="the paper's whole Table I: 15 rows x 5 variants, ours (with seed "
                             "counts, '—' where there are no runs) beside the paper's, the best "
                             "of each row in bold; with --stats also IQM, P(> baseline) and p")
    parser.add_argument("--labels", action="store_true",
                        help="instead: how often each explanation label occurs, per 1,000 "
                             "environment steps, per cell (seeds pooled)")
    parser.add_argument("--last", type=float, metavar="FRACTION",
                        help="with --labels: only episodes that ended in this last fraction "
                             "of each run's steps (default 1: all of training)")
    parser.add_argument("--measures", metavar="NAME[,NAME]",
                        help="with --stats: the measures, of score (the paper's statistic: "
                             "the best chunk's median of per-iteration mean returns), median "
                             "(the region median: the highest median of raw episode returns "
                             "over 20 regions of steps), mean (the best region mean), auc "
                             "(the area under the learning curve: learning early counts), "
                             "final (the mean return over the last 10%% of steps); default "
                             "all five")
    parser.add_argument("--tally", action="store_true",
                        help="with --stats: instead of a row per cell and measure, per "
                             "algorithm how many comparisons put the variant ahead, behind, or "
                             "neither (p ≤ 0.05, and after Holm's adjustment over all of "
                             "them), and how many separated completely")
    parser.add_argument("--holm", action="store_true",
                        help="with --stats: also each p-value adjusted by Holm's method over "
                             "every p-value the table prints (family-wise error control for "
                             "many comparisons)")
    parser.add_argument("--complete-only", action="store_true",
                        help="leave out runs that have not finished their step budget (by "
                             "default they are included, and listed under the table)")
    parser.add_argument("--baseline-variant", metavar="VARIANT",
                        help="with --stats: the variant others are compared with "
                             "(default baseline)")
    parser.add_argument("--baseline-arm", metavar="FIELD=VALUE[,FIELD=VALUE]",
                        help="with --stats: which arm of the baseline variant is the baseline, "
                             "by its label's values (e.g. agent.precision=fp32), so that arms "
                             "of one variant are compared with each other")
    parser.add_argument("--reps", type=int, metavar="N",
                        help="with --stats: bootstrap resamples (default 2000)")
    return parser


def _check_options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The options' combinations and values, each wrong one the parser's error."""
    if not args.stats and (args.baseline_variant is not None or args.reps is not None
                           or args.measures is not None or args.holm or args.tally
                           or args.baseline_arm is not None):
        parser.error("--measures, --baseline-variant, --baseline-arm, --reps, --holm and "
                     "--tally go with --stats")
    if (args.holm or args.tally) and args.table1:
        parser.error("--holm and --tally are for the --stats table; leave out --table1")
    if args.last is not None and not args.labels:
        parser.error("--last goes with --labels")
    if args.labels and (args.stats or args.mean):
        parser.error("--labels is a table of its own; leave out --stats and --mean")
    if args.stats and args.mean:
        parser.error("--stats reports the best mean already (see --measures); --mean is for "
                     "the Table I layout")
    if args.last is not None and not 0 < args.last <= 1:
        parser.error(f"--last must be a fraction in (0, 1], got {args.last}")
    if args.reps is not None and args.reps < 1:
        parser.error("--reps must be at least 1")
    if (args.into is None) != (args.block is None):
        parser.error("--into and --block go together")
    if args.block is not None and not args.block.replace("-", "").replace("_", "").isalnum():
        parser.error(f"--block must be letters, digits, '-' or '_', got {args.block!r}")
    if args.table1 and (args.labels or args.mean or args.measures):
        parser.error("--table1 is a table of its own; leave out --labels, --mean and --measures")


def _stats_table(parser: argparse.ArgumentParser, args: argparse.Namespace,
                 runs: list[Result]) -> str:
    """The ``--stats`` table (or with ``--tally`` its tally) of ``runs``."""
    from xaer.analysis import stats

    # the tally reads point estimates and exact p-values only: no bootstrap to wait for
    reps = args.reps or (1 if args.tally else stats.REPS)
    baseline_arm = _baseline_arm(parser, args.baseline_arm)
    cells = stats.study_stats(
        runs, baseline_variant=args.baseline_variant or stats.BASELINE,
        label_by=args.label_by, regions=args.regions, reps=reps,
        measures=stats.MEASURE_NAMES if args.measures is None else
        [m.strip() for m in args.measures.split(",") if m.strip()],
        baseline_arm=baseline_arm)
    baseline = args.baseline_variant or stats.BASELINE
    if baseline_arm:
        baseline += " [" + ", ".join(f"{k}={v}" for k, v in baseline_arm.items()) + "]"
    table = stats.tally_table(cells, baseline) if args.tally else \
        stats.stats_table(cells, baseline, args.holm)
    return with_variant_legend(table, runs)


def main(argv: Sequence[str] | None = None, prog: str = "xaer table") -> int:
    """``xaer table ROOT...``: print the Table I layout, with ``--stats`` the IQM and
    probability-of-improvement table, or with ``--labels`` the label rates, for every run and
    summary under the folders."""
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    _check_options(parser, args)
    runs = load_results(args.roots)
    if not runs:
        parser.error(f"no run or summary folders under {args.roots}")
    incomplete = [r for r in runs if not r.complete]
    if args.complete_only:
        runs = [r for r in runs if r.complete]
        if not runs:
            parser.error(f"no complete runs under {args.roots} ({len(incomplete)} incomplete)")
        incomplete = []
    for warning in mixed_provenance(runs, args.label_by):
        print(f"warning: {warning}", file=sys.stderr)
    if args.table1:
        try:
            table = table1(runs, args.regions, args.label_by, args.stats, args.reps)
        except ValueError as exc:
            parser.exit(2, f"{prog}: error: {exc}\n")
    elif args.labels:
        from xaer.analysis.label_rates import labels_table

        table = labels_table(runs, 1.0 if args.last is None else args.last, args.label_by)
        table = with_variant_legend(table, runs, apart=True)
    elif args.stats:
        table = _stats_table(parser, args, runs)
    else:
        table = results_table(runs, args.regions, mean=args.mean, label_by=args.label_by)
    if incomplete:
        table += "\n\nIncomplete runs, included above (--complete-only leaves them out):\n" + \
            "\n".join(f"- {r.path}: incomplete: {r.steps_done:,}/{r.total_steps:,} steps"
                      for r in incomplete)
    print(table)
    if args.out:
        with open(args.out, "w") as f:
            f.write(table + "\n")
    if args.into:
        try:
            write_block(args.into, args.block, table)
        except (OSError, ValueError) as exc:
            parser.exit(2, f"{prog}: error: {exc}\n")
    return 0
