"""The paper's Table I layout: tasks × variants, our scores beside the paper's (runs grouped
into cells by :mod:`xaer.analysis.cells`)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from xaer.analysis.cells import (
    LABEL_AUTO,
    PAPER_STEPS,
    PAPER_TABLE,
    ROW_ORDER,
    VARIANT_TITLES,
    VARIANTS,
    Cell,
    budgets_text,
    cell_title,
    group_runs,
    mixed_provenance,
    ordered_cells,
    ordered_tasks,
    steps_text,
    task_title,
    variant_legend,
)
from xaer.analysis.results import Result, RunSummary, load_results
from xaer.analysis.scoring import REGIONS, PaperScore, best_mean, pooled_region_stats, score_paper
from xaer.cli_text import HelpFormatter, description, examples


def results_table(
    runs: Sequence[Result], regions: int = REGIONS, mean: bool = False,
    label_by: str = LABEL_AUTO,
) -> str:
    """Markdown table: one row per task, its step budgets (ours / the paper's), and for each
    cell our paper score (seeds pooled: median and IQR) | the paper's; with ``mean``, also the
    best region mean (pooled) beside ours. A legend under it says what each column holds and
    what each variant is."""
    groups = group_runs(runs, label_by)
    order = ordered_tasks(groups)
    cells = ordered_cells(c for t in order for c in groups[t])
    head = "| task | seeds | steps (ours / paper) | " + " | ".join(
        f"{cell_title(c)} (ours)" + (f" | {cell_title(c)} (mean)" if mean else "")
        + f" | {cell_title(c)} (paper)" for c in cells) + " |"
    rule = "|---|---|---|" + ("---|---|---|" if mean else "---|---|") * len(cells)
    lines = [head, rule]
    for task in order:
        seeds = sorted({r.seed for rs in groups[task].values() for r in rs})
        row = []
        stats = {c: pooled_region_stats(groups[task][c], regions) for c in cells
                 if c in groups[task]} if mean else {}
        scores: dict[Cell, PaperScore] = {c: score_paper(groups[task][c]) for c in cells
                                          if c in groups[task]}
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
        budgets = _budgets(task, [r for rs in groups[task].values() for r in rs])
        lines.append(f"| {task} | {len(seeds)} | {budgets} | " + " | ".join(row) + " |")
    return "\n".join(lines + legend(runs, [c[0] for c in cells], mean=mean))


def table1(runs: Sequence[Result], regions: int = REGIONS, label_by: str = LABEL_AUTO,
           with_stats: bool = False, reps: int | None = None) -> str:
    """The paper's Table I, whole: its 15 rows × 5 variants, each cell our pooled paper score
    (the paper's own statistic; ``≈`` where rebuilt from an older summary's binned curve) with
    its seed count ("—" where we have no runs) beside the paper's figure, the best of each
    row in bold (ours among ours, the paper's among the paper's); ``with_stats`` adds each
    cell's IQM [CI] and, against the baseline, P(> baseline) and its exact p."""
    groups = group_runs(runs, label_by)
    for task, cells in groups.items():
        for variant in VARIANTS:
            arms = [c for c in cells if c[0] == variant]
            if len(arms) > 1:
                titles = ", ".join(cell_title(a) for a in arms)
                raise ValueError(f"--table1 shows one setting per cell, but {task} "
                                 f"{variant} has {len(arms)} ({titles}); give the roots of "
                                 "one setting")
    figures: dict[tuple[str, str], Any] = {}
    if with_stats and runs:
        from xaer.analysis import stats

        baseline_tasks = {t for t, cells in groups.items() if any(c[0] == "baseline"
                                                                    for c in cells)}
        chosen = [r for r in runs if task_title(r.algo, r.env_id) in baseline_tasks]
        if chosen:
            for cell in stats.study_stats(chosen, label_by=label_by, regions=regions,
                                          reps=reps or stats.REPS, measures=("score",)):
                figures[(cell.task, cell.variant)] = cell.measures["score"]
    head = "| task | steps (ours / paper) | " + " | ".join(
        f"{t} (ours) | {t} (paper)" for t in VARIANT_TITLES) + " |"
    lines = [head, "|---|---|" + "---|---|" * len(VARIANTS)]
    for task in [*ROW_ORDER, *sorted(t for t in groups if t not in ROW_ORDER)]:
        cell_of = {c[0]: c for c in groups.get(task, {})}  # variant -> its one cell
        scores = {v: score_paper(groups[task][cell_of[v]]) for v in VARIANTS if v in cell_of}
        best = max(s.median for s in scores.values()) if scores else None
        paper = PAPER_TABLE.get(task)
        paper_best = max(paper) if paper else None
        row = []
        for i, variant in enumerate(VARIANTS):
            if variant in scores:
                seeds = len(groups[task][cell_of[variant]])
                text = f"{scores[variant]}, {seeds} seed{'s' if seeds != 1 else ''}"
                if scores[variant].median == best:
                    text = f"**{text}**"
                m = figures.get((task, variant))
                if m is not None:
                    text += f"; IQM {m.iqm}"
                    if m.improvement is not None:
                        text += f", P {m.improvement.estimate:.2f} (p {m.p:.3f})"
                row.append(text)
            else:
                row.append("—")
            if paper is None:
                row.append("—")
            else:
                figure = f"{paper[i]:.2f}"
                row.append(f"**{figure}**" if paper[i] == paper_best else figure)
        budgets = _budgets(task, [r for rs in groups.get(task, {}).values() for r in rs])
        lines.append(f"| {task} | {budgets} | " + " | ".join(row) + " |")
    return "\n".join(lines + legend(runs, VARIANTS, seeds=True, stats=with_stats))


def _budgets(task: str, runs: Sequence[Result]) -> str:
    """A row's step budgets: our runs' (``—`` without runs) / the paper's (``—`` for a task
    the paper does not have)."""
    return f"{budgets_text(runs)} / {steps_text(PAPER_STEPS) if task in PAPER_TABLE else '—'}"


def legend(runs: Sequence[Result], variants: Sequence[str], mean: bool = False,
           seeds: bool = False, stats: bool = False) -> list[str]:
    """The lines under a Table I layout (after an empty line): what a cell of each column
    holds, the two budgets, ``≈`` where some summary lacks its iteration curve, and what each
    of ``variants`` is (``baseline`` is PER)."""
    lines = ["", "- ours: the paper's score of our runs, seeds pooled: the median, then in "
                 "brackets the interquartile range (25%–75%), of the per-iteration mean "
                 "episode return over the best of 20 consecutive chunks of training iterations "
                 "(docs/experiments.md)" + ("; then the number of seeds" if seeds else "")
                 + "; the best of a row in bold"]
    if stats:
        lines.append("- IQM, P, p: over seeds, the interquartile mean of the per-seed scores, "
                     "and against baseline the probability of improvement and its exact "
                     "permutation p-value (xaer table --stats)")
    if mean:
        lines.append("- mean: the best region mean, the highest mean episode return over the "
                     "regions of steps (seeds pooled)")
    lines.append("- paper: the figure of the paper's Table I (the median of the same "
                 "statistic; the paper prints no quartiles)")
    lines.append(f"- steps: each run's budget of environment steps, ours / the paper's "
                 f"({PAPER_STEPS:,} a run); scores at different budgets are not comparable")
    older = sum(1 for r in runs if isinstance(r, RunSummary) and r.iterations is None)
    if older:
        lines.append(f"- ≈: a paper score rebuilt from the 100-bin learning curves of summaries "
                     f"made before iteration curves were kept ({older} of the summaries here; "
                     "docs/experiments.md says how close that comes)")
    return lines + variant_legend(variants)


def _with_variants(table: str, runs: Sequence[Result], apart: bool = False) -> str:
    """``table`` with the legend lines of the variants among ``runs`` (baseline: PER) added to
    the legend under it, or (where it has none, or ``apart``) as a legend of their own."""
    lines = variant_legend(r.variant for r in runs)
    if not lines:
        return table
    joint = "\n" if table.splitlines()[-1].startswith("- ") and not apart else "\n\n"
    return table + joint + "\n".join(lines)


def block_markers(name: str) -> tuple[str, str]:
    """The two comment lines that bound a generated table named ``name`` in a markdown file
    (invisible when rendered)."""
    return f"<!-- begin xaer table {name} -->", f"<!-- end xaer table {name} -->"


def write_block(path: str | Path, name: str, text: str) -> None:
    """Replace what lies between the block's markers in ``path`` with ``text``, atomically.

    Each marker must be there once, the begin before the end; otherwise a ``ValueError``
    names what is wrong and the file is left as it was."""
    path = Path(path)
    content = path.read_text()
    begin, end = block_markers(name)
    counts = (content.count(begin), content.count(end))
    if counts != (1, 1) or content.index(begin) > content.index(end):
        raise ValueError(f"{path} must hold the lines {begin!r} and {end!r} once each, in "
                         f"that order (found {counts[0]} and {counts[1]}); add them where "
                         "the table goes")
    head, rest = content.split(begin)
    tail = rest.split(end)[1]
    temporary = path.with_name(f".{path.name}.xaer-tmp")
    temporary.write_text(f"{head}{begin}\n{text.strip()}\n{end}{tail}")
    os.replace(temporary, path)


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


def main(argv: Sequence[str] | None = None, prog: str = "xaer table") -> int:
    """``xaer table ROOT...``: print the Table I layout, with ``--stats`` the IQM and
    probability-of-improvement table, or with ``--labels`` the label rates, for every run and
    summary under the folders."""
    parser = argparse.ArgumentParser(
        prog=prog, description=description(__doc__), formatter_class=HelpFormatter,
        epilog=examples(
            "xaer table results/study/modern                  # Table I's layout, paper scores",
            "xaer table results/study/sac --stats --measures score,final --holm",
            "xaer table results/study/modern --table1 --out table1.md"))
    parser.add_argument("roots", nargs="+", metavar="ROOT",
                        help="folders holding run or summary folders (searched recursively)")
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
    args = parser.parse_args(argv)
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
    if args.table1 and (args.labels or args.mean or args.measures):
        parser.error("--table1 is a table of its own; leave out --labels, --mean and --measures")
    if args.table1:
        try:
            table = table1(runs, args.regions, args.label_by, args.stats, args.reps)
        except ValueError as exc:
            parser.exit(2, f"{prog}: error: {exc}\n")
    elif args.labels:
        from xaer.analysis.labels import labels_table

        table = labels_table(runs, 1.0 if args.last is None else args.last, args.label_by)
        table = _with_variants(table, runs, apart=True)
    elif args.stats:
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
        table = _with_variants(table, runs)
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
