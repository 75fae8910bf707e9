"""The paper's Table I layout: tasks × variants, our scores beside the paper's (runs grouped
into cells by :mod:`xaer.experiments.cells`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from xaer.experiments.cells import (
    LABEL_AUTO,
    PAPER_TABLE,
    VARIANTS,
    Cell,
    cell_title,
    group_runs,
    mixed_provenance,
    ordered_cells,
    ordered_tasks,
)
from xaer.experiments.cli_text import description
from xaer.experiments.results import Result, load_results
from xaer.experiments.scoring import REGIONS, Score, best_mean, best_region, pooled_region_stats


def results_table(
    runs: Sequence[Result], regions: int = REGIONS, mean: bool = False,
    label_by: str = LABEL_AUTO,
) -> str:
    """Markdown table: one row per task, for each cell ours (pooled over seeds) | paper; with
    ``mean``, also the best region mean (pooled) beside ours."""
    groups = group_runs(runs, label_by)
    order = ordered_tasks(groups)
    cells = ordered_cells(c for t in order for c in groups[t])
    head = "| task | seeds | " + " | ".join(
        f"{cell_title(c)} (ours)" + (f" | {cell_title(c)} (mean)" if mean else "")
        + f" | {cell_title(c)} (paper)" for c in cells) + " |"
    rule = "|---|---|" + ("---|---|---|" if mean else "---|---|") * len(cells)
    lines = [head, rule]
    for task in order:
        seeds = sorted({r.seed for rs in groups[task].values() for r in rs})
        row = []
        stats = {c: pooled_region_stats(groups[task][c], regions) for c in cells
                 if c in groups[task]}
        scores: dict[Cell, Score] = {c: best_region(st) for c, st in stats.items()}
        best = max(scores.values(), key=lambda s: s.median).median if scores else None
        for c in cells:
            if c in scores:
                text = str(scores[c])
                row.append(f"**{text}**" if scores[c].median == best else text)
            else:
                row.append("—")
            if mean:
                row.append(str(best_mean(stats[c])) if c in stats else "—")
            paper = PAPER_TABLE.get(task)
            row.append(f"{paper[VARIANTS.index(c[0])]:.2f}" if paper and c[0] in VARIANTS
                       else "—")
        lines.append(f"| {task} | {len(seeds)} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None, prog: str = "xaer table") -> int:
    """``xaer table ROOT...``: print the Table I layout, with ``--stats`` the IQM and
    probability-of-improvement table, or with ``--labels`` the label rates, for every run and
    summary under the folders."""
    parser = argparse.ArgumentParser(prog=prog, description=description(__doc__))
    parser.add_argument("roots", nargs="+", metavar="ROOT",
                        help="folders holding run or summary folders (searched recursively)")
    parser.add_argument("--regions", type=int, default=REGIONS,
                        help=f"equal spans of steps a run is split into (default {REGIONS}: "
                             "the paper's regions of 5%% each)")
    parser.add_argument("--out", help="also write the markdown table to this file")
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
    parser.add_argument("--labels", action="store_true",
                        help="instead: how often each explanation label occurs, per 1,000 "
                             "environment steps, per cell (seeds pooled)")
    parser.add_argument("--last", type=float, metavar="FRACTION",
                        help="with --labels: only episodes that ended in this last fraction "
                             "of each run's steps (default 1: all of training)")
    parser.add_argument("--measures", metavar="NAME[,NAME]",
                        help="with --stats: the measures, of score (the paper's: the best "
                             "region's median), mean (the best region mean), auc (the area "
                             "under the learning curve: learning early counts), final (the "
                             "mean return over the last 10%% of steps); default all four")
    parser.add_argument("--baseline-variant", metavar="VARIANT",
                        help="with --stats: the variant others are compared with "
                             "(default baseline)")
    parser.add_argument("--reps", type=int, metavar="N",
                        help="with --stats: bootstrap resamples (default 2000)")
    args = parser.parse_args(argv)
    if not args.stats and (args.baseline_variant is not None or args.reps is not None
                           or args.measures is not None):
        parser.error("--measures, --baseline-variant and --reps go with --stats")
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
    runs = load_results(args.roots)
    if not runs:
        parser.error(f"no run or summary folders under {args.roots}")
    for warning in mixed_provenance(runs, args.label_by):
        print(f"warning: {warning}", file=sys.stderr)
    if args.labels:
        from xaer.experiments.labels import labels_table

        table = labels_table(runs, 1.0 if args.last is None else args.last, args.label_by)
    elif args.stats:
        from xaer.experiments import stats

        cells = stats.study_stats(
            runs, baseline_variant=args.baseline_variant or stats.BASELINE,
            label_by=args.label_by, regions=args.regions, reps=args.reps or stats.REPS,
            measures=stats.MEASURE_NAMES if args.measures is None else
            [m.strip() for m in args.measures.split(",") if m.strip()])
        table = stats.stats_table(cells, args.baseline_variant or stats.BASELINE)
    else:
        table = results_table(runs, args.regions, mean=args.mean, label_by=args.label_by)
    print(table)
    if args.out:
        with open(args.out, "w") as f:
            f.write(table + "\n")
    return 0
