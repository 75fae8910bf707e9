"""The paper's Table I layout: tasks × variants, our scores beside the paper's (runs grouped
into cells by :mod:`xaer.analysis.grouping`)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from xaer.analysis.grouping import (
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
    ordered_cells,
    ordered_tasks,
    steps_text,
    task_title,
    variant_legend,
)
from xaer.analysis.results import Result, RunSummary
from xaer.analysis.scoring import REGIONS, PaperScore, best_mean, pooled_region_stats, score_paper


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


def with_variant_legend(table: str, runs: Sequence[Result], apart: bool = False) -> str:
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
