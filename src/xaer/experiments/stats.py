"""Statistics over seeds as Agarwal et al. recommend ("Deep Reinforcement Learning at the Edge
of the Statistical Precipice", NeurIPS 2021), with their ``rliable`` library.

Design:

* **Cells.** Runs are grouped as in :mod:`xaer.experiments.table`: by task (algo, env id),
  variant and *arm*. The arm tells apart runs of one variant that differ in another setting,
  e.g. a second study folder run with ``xi=100``: by default (``label_by="auto"``) it is the
  config fields whose values differ among the runs of that (task, variant), seeds and
  bookkeeping fields (device, threads, logging) aside; or the fields named in
  ``label_by="xi,num_envs"``. So ``xaer table ROOT1 ROOT2 --stats`` shows ``how+why`` and
  ``how+why [xi=100]`` as two rows without being told.
* **Per-seed score.** Each run is scored on its own with the paper's protocol: the median
  return of its best 5% region (:func:`xaer.experiments.scoring.best_region`). With ``mean``,
  a second measure too: the run's highest region mean (``best_mean``), which moves where the
  median is pinned (e.g. at -1 while most episodes end in a violation). With ``auc``, a
  third: the area under the run's learning curve, the average of its region mean returns
  (each region is an equal span of steps), which rewards learning early, not only the peak.
* **Per cell.** The paper's score pooled over seeds (as ``xaer table``); the interquartile
  mean (IQM: the mean of the middle 50% of the per-seed scores, ``scipy.stats.trim_mean(x,
  0.25)``) with a 95% stratified bootstrap confidence interval; and the probability of
  improvement P(X > Y) over the baseline: the chance that a random seed of the cell scores
  above a random seed of the baseline (ties count half; the Mann-Whitney U statistic over
  n_X n_Y), with a 95% CI from resampling both cells' seeds independently. Both through
  ``rliable.library.get_interval_estimates`` (percentile intervals). One task per cell, so
  the stratified bootstrap resamples seeds within the task; with few seeds its intervals are
  wide, and honest about it.
* **The baseline.** Each cell is compared with the cell of the baseline variant
  (``baseline_variant``, default ``baseline``) of the same task; where the baseline has several
  arms, with the one that agrees with the cell on the fields telling those arms apart.
* **Reproducible.** rliable draws from NumPy's global generator: every interval is computed
  from the fixed seed :data:`BOOTSTRAP_SEED` (the caller's global state is restored), so a
  table is the same on every call and one cell's figures do not depend on the others.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from xaer.experiments.cells import (
    LABEL_AUTO,
    Cell,
    arm_label,
    flat_config,
    group_runs,
    ordered_cells,
    ordered_tasks,
)
from xaer.experiments.results import BinStats, Result
from xaer.experiments.scoring import (
    REGIONS,
    MeanScore,
    Score,
    best_mean,
    best_region,
    pooled_region_stats,
    result_region_stats,
)

BASELINE = "baseline"
REPS = 2000
CONFIDENCE = 0.95
BOOTSTRAP_SEED = 0


@dataclass(frozen=True)
class Interval:
    """A point estimate with its confidence interval."""

    estimate: float
    low: float
    high: float

    def __str__(self) -> str:
        return f"{self.estimate:.2f} [{self.low:.2f}, {self.high:.2f}]"


@dataclass(frozen=True)
class CellStats:
    """One cell's figures over its seeds (``mean_*`` and ``auc*`` only when those measures
    were asked; ``auc`` is the AUC of the seeds' pooled episodes)."""

    task: str
    variant: str
    arm: str
    seeds: int
    score: Score
    iqm: Interval
    improvement: Interval | None
    best_mean: MeanScore | None = None
    mean_iqm: Interval | None = None
    mean_improvement: Interval | None = None
    auc: float | None = None
    auc_iqm: Interval | None = None
    auc_improvement: Interval | None = None

    @property
    def title(self) -> str:
        """The variant, then its arm in brackets."""
        return f"{self.variant} [{self.arm}]" if self.arm else self.variant


@contextmanager
def _bootstrap_seed(seed: int) -> Iterator[None]:
    """Seed NumPy's global generator (which rliable draws from) for a block, then restore it."""
    state = np.random.get_state()  # noqa: NPY002 - rliable samples from the legacy global
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


def _interval(point: float, ci: np.ndarray) -> Interval:
    low, high = np.asarray(ci, dtype=np.float64).reshape(2)
    return Interval(float(point), float(low), float(high))


def iqm_interval(scores: np.ndarray, reps: int = REPS, seed: int = BOOTSTRAP_SEED) -> Interval:
    """IQM of per-seed scores with its 95% stratified bootstrap CI (rliable)."""
    from rliable import library, metrics

    x = np.asarray(scores, dtype=np.float64).reshape(-1, 1)  # (seeds, tasks=1)
    with _bootstrap_seed(seed):
        point, ci = library.get_interval_estimates(
            {"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=reps,
            confidence_interval_size=CONFIDENCE)
    return _interval(point["x"][0], ci["x"])


def improvement_interval(x: np.ndarray, y: np.ndarray, reps: int = REPS,
                         seed: int = BOOTSTRAP_SEED) -> Interval:
    """P(a seed of x scores above a seed of y) with its 95% bootstrap CI (rliable)."""
    from rliable import library, metrics

    xs = np.asarray(x, dtype=np.float64).reshape(-1, 1)
    ys = np.asarray(y, dtype=np.float64).reshape(-1, 1)
    with _bootstrap_seed(seed):
        point, ci = library.get_interval_estimates(
            {"x>y": (xs, ys)}, metrics.probability_of_improvement, reps=reps,
            confidence_interval_size=CONFIDENCE)
    return _interval(point["x>y"], ci["x>y"])


def seed_scores(runs: Sequence[Result], measure: Callable[[BinStats], float],
                regions: int = REGIONS) -> np.ndarray:
    """Each run's own score by ``measure`` (a function of its region statistics)."""
    out = []
    for run in runs:
        try:
            out.append(measure(result_region_stats(run, regions)))
        except ValueError as exc:
            raise ValueError(f"{run.path}: {exc}") from None
    return np.array(out, dtype=np.float64)


def paper_measure(stats: BinStats) -> float:
    """A run's paper score: the median return of its best region."""
    return best_region(stats).median


def mean_measure(stats: BinStats) -> float:
    """A run's highest region mean return."""
    return best_mean(stats).mean


def auc_measure(stats: BinStats) -> float:
    """The area under a run's learning curve per step: the average of its region mean returns
    (regions no episode ended in are left out)."""
    means = stats.mean[np.isfinite(stats.mean)]
    if not len(means):
        raise ValueError("no episodes to average")
    return float(means.mean())


def _intervals(members: Sequence[Result], baseline: Sequence[Result] | None,
               measure: Callable[[BinStats], float], regions: int, reps: int
               ) -> tuple[Interval, Interval | None]:
    """IQM [CI] of a cell's per-seed scores by ``measure``, and P(> baseline) [CI]."""
    x = seed_scores(members, measure, regions)
    if baseline is None:
        return iqm_interval(x, reps), None
    return iqm_interval(x, reps), improvement_interval(x, seed_scores(baseline, measure, regions),
                                                       reps)


def study_stats(
    runs: Sequence[Result],
    baseline_variant: str = BASELINE,
    label_by: str = LABEL_AUTO,
    regions: int = REGIONS,
    reps: int = REPS,
    mean: bool = False,
    auc: bool = False,
) -> list[CellStats]:
    """Every cell's pooled score, IQM [CI] and P(> baseline) [CI], in table order; with
    ``mean`` and ``auc`` the same by the best region mean and by the area under the curve."""
    groups = group_runs(runs, label_by)
    if not any(cell[0] == baseline_variant for cells in groups.values() for cell in cells):
        found = sorted({cell[0] for cells in groups.values() for cell in cells})
        raise ValueError(f"no runs of the baseline variant {baseline_variant!r} to compare "
                         f"with (variants here: {', '.join(found)}); name one with "
                         f"--baseline-variant")
    out = []
    for task in ordered_tasks(groups):
        cells = ordered_cells(groups[task])
        baselines = [c for c in cells if c[0] == baseline_variant]
        for cell in cells:
            members = groups[task][cell]
            pooled = pooled_region_stats(members, regions)
            base = None if cell[0] == baseline_variant else \
                _matching_baseline(members, baselines, groups[task])
            base_runs = None if base is None else groups[task][base]
            iqm, improvement = _intervals(members, base_runs, paper_measure, regions, reps)
            mean_iqm, mean_improvement = (
                _intervals(members, base_runs, mean_measure, regions, reps) if mean
                else (None, None))
            auc_iqm, auc_improvement = (
                _intervals(members, base_runs, auc_measure, regions, reps) if auc
                else (None, None))
            out.append(CellStats(
                task, cell[0], arm_label(cell[1]), len(members), best_region(pooled), iqm,
                improvement, best_mean(pooled) if mean else None, mean_iqm, mean_improvement,
                auc_measure(pooled) if auc else None, auc_iqm, auc_improvement))
    return out


def _matching_baseline(members: Sequence[Result], baselines: Sequence[Cell],
                       groups: dict[Cell, list[Result]]) -> Cell | None:
    """The baseline cell to compare a cell (its runs ``members``) with: the only one, or the one
    agreeing with it on the fields that tell the baseline cells apart (None where none does)."""
    if len(baselines) <= 1:
        return baselines[0] if baselines else None
    fields = {k for b in baselines for k, _ in b[1]}
    telling = [k for k in sorted(fields) if len({dict(b[1]).get(k) for b in baselines}) > 1]
    mine = flat_config(members[0].config)
    matches = [b for b in baselines
               if all(flat_config(groups[b][0].config).get(k) == mine.get(k) for k in telling)]
    return matches[0] if len(matches) == 1 else None


def stats_table(cells: Sequence[CellStats], baseline_variant: str = BASELINE) -> str:
    """Markdown table of :func:`study_stats`: task, variant, seeds, paper score, IQM [CI],
    P(> baseline) [CI]; then the same by the best region mean and by the area under the
    curve where they were computed."""
    mean = any(c.best_mean is not None for c in cells)
    auc = any(c.auc is not None for c in cells)
    pct = f"{CONFIDENCE:.0%}"
    head = (f"| task | variant | seeds | paper score | IQM [{pct} CI] | "
            f"P(> {baseline_variant}) [{pct} CI] |")
    rule = "|---|---|---|---|---|---|"
    if mean:
        head += (f" best mean | IQM of means [{pct} CI] | "
                 f"P(> {baseline_variant}) by mean [{pct} CI] |")
        rule += "---|---|---|"
    if auc:
        head += (f" AUC | IQM of AUCs [{pct} CI] | "
                 f"P(> {baseline_variant}) by AUC [{pct} CI] |")
        rule += "---|---|---|"
    lines = [head, rule]
    for c in cells:
        row = [c.task, c.title, str(c.seeds), str(c.score), str(c.iqm), _or_dash(c.improvement)]
        if mean:
            row += [_or_dash(c.best_mean), _or_dash(c.mean_iqm), _or_dash(c.mean_improvement)]
        if auc:
            row += ["—" if c.auc is None else f"{c.auc:.2f}", _or_dash(c.auc_iqm),
                    _or_dash(c.auc_improvement)]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def _or_dash(value: object | None) -> str:
    return "—" if value is None else str(value)
