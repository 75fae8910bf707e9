"""What the agent experiences: how often each explanation label occurs per environment step
over training, from a run's episodes or a summary's ``labels.csv``, and a table of those rates
per cell (``xaer table --labels``).

A run's ``episodes.csv`` holds, after ``step,return,length``, one column per label: how many
steps of the episode carried it. Episodes are binned by the step they ended at (as the
learning curve is), and a bin keeps raw sums (steps, and occurrences per label), so that
several seeds, and summaries, pool exactly: a rate is occurrences / steps over the bins
pooled, per 1,000 steps.

Under each task's table a legend says in one line what each of its labels means
(:func:`xaer.envs.labels.describe`): a ticket label by the rule its culture's file says it
cites, the others by what the environment emits them for.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

import xaer  # noqa: F401  (registers the xaer/ ids, whose cultures the legend reads)
from xaer.analysis.grouping import LABEL_AUTO, cell_title, group_runs, ordered_cells, ordered_tasks
from xaer.analysis.results import Result, RunCurve
from xaer.analysis.scoring import step_bins
from xaer.cultures import Culture, CultureError, load_culture
from xaer.envs.labels import describe
from xaer.training import runs

LABEL_BINS = 100
PER_STEPS = 1000  # rates are given per this many environment steps


@dataclass(frozen=True)
class LabelCounts:
    """Per step bin of a run: environment steps of the episodes that ended in it, and how many
    of those steps carried each label."""

    total_steps: int
    steps: np.ndarray  # (bins,) summed episode lengths
    labels: tuple[str, ...]  # (L,)
    counts: np.ndarray  # (bins, L) summed label occurrences

    @property
    def bins(self) -> int:
        """How many equal spans of training steps the counts are split into."""
        return len(self.steps)


def run_label_counts(run_dir: str | Path, total_steps: int,
                     bins: int = LABEL_BINS) -> LabelCounts | None:
    """A run folder's label counts per step bin, from its episodes (None if it logs no labels)."""
    episodes = runs.read_episodes(run_dir)
    labels = episodes.labels
    if not labels or episodes.label_counts is None:
        return None
    which = step_bins(episodes.steps, total_steps, bins)
    steps = np.bincount(which, weights=episodes.lengths, minlength=bins)
    counts = np.stack([np.bincount(which, weights=episodes.label_counts[:, j], minlength=bins)
                       for j in range(len(labels))], axis=1)
    return LabelCounts(int(total_steps), steps.astype(np.int64), labels, counts.astype(np.int64))


def labels_csv(counts: LabelCounts) -> str:
    """``labels.csv`` of a summary: end_step,steps,<label>... per bin, raw integer sums."""
    edges = np.arange(1, counts.bins + 1) * counts.total_steps // counts.bins
    lines = [",".join((*runs.LABEL_COLUMNS, *counts.labels))]
    for b in range(counts.bins):
        lines.append(",".join(str(int(v)) for v in (edges[b], counts.steps[b], *counts.counts[b])))
    return "\n".join(lines) + "\n"


def read_label_counts(result: Result) -> LabelCounts | None:
    """A result's label counts: a run folder's from its episodes, a summary's from
    ``labels.csv`` (None where there are none, e.g. a summary made before labels were kept)."""
    if isinstance(result, RunCurve):
        return run_label_counts(result.path, result.total_steps)
    if not runs.has_table(result.path, "labels"):
        return None
    path, header, rows = runs.read_table(result.path, "labels")
    if header[:2] != list(runs.LABEL_COLUMNS):
        raise ValueError(f"{path}: header must start with {','.join(runs.LABEL_COLUMNS)}")
    table = np.array(rows, dtype=np.int64).reshape(-1, len(header))
    return LabelCounts(result.total_steps, table[:, 1], tuple(header[2:]), table[:, 2:])


def label_rates(results: Sequence[Result], last: float = 1.0) -> dict[str, float]:
    """Each label's occurrences per 1,000 environment steps, pooled over ``results``, in the
    episodes that ended in the last ``last`` fraction of each run's steps (whole bins)."""
    if not 0 < last <= 1:
        raise ValueError(f"last must be a fraction in (0, 1], got {last}")
    steps = 0
    sums: dict[str, float] = {}
    for result in results:
        counts = read_label_counts(result)
        if counts is None:
            raise ValueError(f"{result.path} holds no label counts (a summary made before "
                             f"they were kept: summarize its run again)")
        first = counts.bins - max(1, round(last * counts.bins))
        steps += int(counts.steps[first:].sum())
        for j, label in enumerate(counts.labels):
            sums[label] = sums.get(label, 0) + int(counts.counts[first:, j].sum())
    if steps == 0:
        raise ValueError("no episodes ended in that span")
    return {label: PER_STEPS * n / steps for label, n in sums.items()}


def result_culture(result: Result) -> Culture | None:
    """The culture a run's task judged moves by: its config's ``env_kwargs.culture``, else the
    one its env id is registered with; None for a task without one, or a culture file that
    no longer loads (a relative path is read from the working directory)."""
    kwargs = result.config.get("env_kwargs") or {}
    name = kwargs.get("culture") if isinstance(kwargs, dict) else None
    if name is None:
        try:
            name = gym.spec(result.env_id).kwargs.get("culture")
        except gym.error.Error:
            return None
    if not isinstance(name, str):
        return None
    try:
        return load_culture(name)
    except (CultureError, OSError):
        return None


def label_legend(results: Sequence[Result], labels: Sequence[str]) -> list[str]:
    """One line per label, ``- label: what it means``, described under the cultures of
    ``results`` (where their runs used different cultures that describe a label differently,
    each description, joined by " / ")."""
    cultures: dict[str, Culture | None] = {}
    for result in results:
        culture = result_culture(result)
        cultures.setdefault(culture.source if culture else "", culture)
    lines = []
    for label in labels:
        said = list(dict.fromkeys(describe(label, c) for c in cultures.values()))
        lines.append(f"- {label}: {' / '.join(said)}")
    return lines


def labels_table(results: Sequence[Result], last: float = 1.0,
                 label_by: str = LABEL_AUTO) -> str:
    """Markdown table per task: one row per label, one column per cell, each the label's rate
    per 1,000 steps over the last ``last`` of training, seeds pooled; under it a legend of
    what each label means (:func:`label_legend`)."""
    groups = group_runs(results, label_by)
    blocks = []
    for task in ordered_tasks(groups):
        cells = ordered_cells(groups[task])
        rates = [label_rates(groups[task][c], last) for c in cells]
        labels = sorted({k for r in rates for k in r},
                        key=lambda k: -max(r.get(k, 0.0) for r in rates))
        head = "| task | label | " + " | ".join(
            f"{cell_title(c)} ({len(groups[task][c])} seed{'s' * (len(groups[task][c]) > 1)})"
            for c in cells) + " |"
        lines = [head, "|---|---|" + "---|" * len(cells)]
        for label in labels:
            row = [f"{r[label]:.2f}" if label in r else "—" for r in rates]
            lines.append(f"| {task} | {label} | " + " | ".join(row) + " |")
        runs = [r for c in cells for r in groups[task][c]]
        names = sorted({c.name for c in map(result_culture, runs) if c is not None})
        under = f" (culture {', '.join(names)})" if names else ""
        lines += ["", f"What the labels of {task} mean{under}:",
                  *label_legend(runs, labels)]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)
