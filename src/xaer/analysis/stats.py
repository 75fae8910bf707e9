"""Statistics over seeds as Agarwal et al. recommend ("Deep Reinforcement Learning at the Edge
of the Statistical Precipice", NeurIPS 2021), with their ``rliable`` library.

Design:

* **Cells.** Runs are grouped as in :mod:`xaer.analysis.table`: by task (algo, env id),
  variant and *arm*. The arm tells apart runs of one variant that differ in another setting,
  e.g. a second study folder run with ``xi=100``: by default (``label_by="auto"``) it is the
  config fields whose values differ among the runs of that (task, variant), seeds and
  bookkeeping fields (device, threads, logging) aside; or the fields named in
  ``label_by="xi,num_envs"``. So ``xaer table ROOT1 ROOT2 --stats`` shows ``how+why`` and
  ``how+why [xi=100]`` as two rows without being told.
* **Per-seed score.** Each run is scored on its own with the paper's statistic
  (``score``: the median ``episode_reward_mean`` of its best chunk of 5% of its training
  iterations, :func:`xaer.analysis.scoring.paper_score`). Beside it, measures read off the
  20 equal regions of steps: ``median``, the region median (the highest median of raw
  episode returns over the regions, :func:`xaer.analysis.scoring.best_region`); ``mean``,
  the highest region mean (``best_mean``), which moves where a median is pinned (e.g. at -1
  while most episodes end in a violation); ``auc``, the area under the learning curve, the
  average of the region means (each region an equal span of steps), which rewards learning
  early, not only the peak.
* **The end of training.** ``final``: each run's mean return over the episodes that ended in
  the last 10% of its steps (:data:`FINAL_FRACTION`; the last 2 of 20 regions): where a run
  stands when its budget ends, which a best region or an AUC can hide.
* **Per cell.** The paper's score pooled over seeds (as ``xaer table``); the interquartile
  mean (IQM: the mean of the middle 50% of the per-seed scores, ``scipy.stats.trim_mean(x,
  0.25)``) with a 95% stratified bootstrap confidence interval; and the probability of
  improvement P(X > Y) over the baseline: the chance that a random seed of the cell scores
  above a random seed of the baseline (ties count half; the Mann-Whitney U statistic over
  n_X n_Y), with a 95% CI from resampling both cells' seeds independently. Both through
  ``rliable.library.get_interval_estimates`` (percentile intervals). One task per cell, so
  the stratified bootstrap resamples seeds within the task; with few seeds its intervals are
  wide, and honest about it.
* **Significance.** Beside each P(> baseline), an exact two-sided p-value: a permutation
  test of the Mann-Whitney statistic over every way of relabelling the two cells' seeds
  (:func:`permutation_p`), so with 3 seeds against 3 the smallest p is 0.10, with 5 against
  5 0.008. A table of many comparisons can add Holm's adjustment over all of its p-values
  (:func:`holm`), which keeps the chance of any false "significant" at most α. Notes flag
  what the intervals cannot show: fewer than 5 seeds (with 3 or fewer the IQM trims nothing
  and is the plain mean), all seeds equal (a zero-width CI), and complete
  separation (every seed above, or below, every baseline seed: the bootstrap interval of P is
  then [1, 1] or [0, 0] at any seed count; the p-value says how much that means).
* **The baseline.** Each cell is compared with the cell of the baseline variant
  (``baseline_variant``, default ``baseline``) of the same task; where the baseline has several
  arms, with the one that agrees with the cell on the fields telling those arms apart.
* **Reproducible.** rliable draws from NumPy's global generator: every interval is computed
  from the fixed seed :data:`BOOTSTRAP_SEED` (the caller's global state is restored), so a
  table is the same on every call and one cell's figures do not depend on the others.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from xaer.analysis.grouping import (
    LABEL_AUTO,
    Cell,
    arm_label,
    flat_config,
    group_runs,
    ordered_cells,
    ordered_tasks,
)
from xaer.analysis.results import BinStats, Result
from xaer.analysis.scoring import (
    REGIONS,
    PaperScore,
    best_mean,
    best_region,
    pooled_region_stats,
    result_region_stats,
    score_paper,
)

BASELINE = "baseline"
RunMeasure = Callable[[Result, int], float]
PooledMeasure = Callable[[Sequence[Result], int], object]
REPS = 2000
CONFIDENCE = 0.95
BOOTSTRAP_SEED = 0
FINAL_FRACTION = 0.1
MIN_SEEDS = 5  # below this, an IQM trims little or nothing (3 seeds: it is the mean)
NOTES = {
    "one seed": "a single seed: its IQM and CI are that seed's value, and P compares one run "
                "with the baseline's; no statement about the variant",
    "few": f"fewer than {MIN_SEEDS} seeds; with 3 or fewer the IQM trims nothing (it is the "
           "plain mean), and 3 against 3 seeds cannot reach p < 0.10",
    "equal": "every seed has the same value: the CI has no width",
    "separated": "complete separation: every seed is above (or below) every baseline seed, "
                 "so P's bootstrap interval is [1, 1] (or [0, 0]) at any seed count; read p",
}


@dataclass(frozen=True)
# Alike scoring.Score in shape, another figure: an estimate and its bootstrap CI, printed
# 'x [low, high]', where Score is a median and its IQR, printed 'm (q25–q75)'.
class Interval:
    """A point estimate with its confidence interval."""

    estimate: float
    low: float
    high: float

    def __str__(self) -> str:
        return f"{self.estimate:.2f} [{self.low:.2f}, {self.high:.2f}]"


@dataclass(frozen=True)
class MeasureStats:
    """One measure of one cell over its seeds: the pooled figure (seeds' episodes together),
    the IQM [CI] of the per-seed values, P(> baseline) [CI] and its exact p-value (None for
    the baseline itself), and the per-seed values."""

    pooled: object
    iqm: Interval
    improvement: Interval | None
    p: float | None
    values: tuple[float, ...]
    baseline_values: tuple[float, ...] | None

    @property
    def notes(self) -> list[str]:
        """The caveats of these figures (see :data:`NOTES`)."""
        notes = []
        if len(self.values) == 1:
            notes.append("one seed")
        elif len(self.values) < MIN_SEEDS:
            notes.append("few")
        if len(set(self.values)) == 1 and len(self.values) > 1:
            notes.append("equal")
        if self.improvement is not None and self.baseline_values is not None and (
                min(self.values) > max(self.baseline_values)
                or max(self.values) < min(self.baseline_values)):
            notes.append("separated")
        return notes


@dataclass(frozen=True)
class CellStats:
    """One cell's figures over its seeds, per measure (:data:`MEASURES`)."""

    task: str
    variant: str
    arm: str
    seeds: int
    measures: dict[str, MeasureStats]

    @property
    def title(self) -> str:
        """The variant, then its arm in brackets."""
        return f"{self.variant} [{self.arm}]" if self.arm else self.variant

    @property
    def score(self) -> PaperScore:
        """The paper's score of the seeds pooled."""
        pooled = self.measures["score"].pooled
        if not isinstance(pooled, PaperScore):  # MEASURES["score"] pools with score_paper
            raise TypeError(f"the score measure's pooled figure is a "
                            f"{type(pooled).__name__}, not a PaperScore")
        return pooled

    @property
    def iqm(self) -> Interval:
        """The IQM [CI] of the per-seed paper scores."""
        return self.measures["score"].iqm

    @property
    def improvement(self) -> Interval | None:
        """P(> baseline) [CI] by the paper's score (None for the baseline)."""
        return self.measures["score"].improvement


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


def seed_scores(runs: Sequence[Result], measure: RunMeasure,
                regions: int = REGIONS) -> np.ndarray:
    """Each run's own score by ``measure`` (a function of the run and the region count)."""
    out = []
    for run in runs:
        try:
            out.append(measure(run, regions))
        except ValueError as exc:
            raise ValueError(f"{run.path}: {exc}") from None
    return np.array(out, dtype=np.float64)


def paper_measure(run: Result, regions: int = REGIONS) -> float:
    """A run's paper score: the median ``episode_reward_mean`` of its best chunk of
    iterations (:func:`xaer.analysis.scoring.paper_score`)."""
    return score_paper([run]).median


def median_measure(stats: BinStats) -> float:
    """A run's region median: the median return of its best region."""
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


def final_measure(stats: BinStats) -> float:
    """A run's mean return over the episodes that ended in its last :data:`FINAL_FRACTION`
    of steps (the last regions that make up that fraction, rounded up)."""
    last = max(1, math.ceil(FINAL_FRACTION * stats.bins - 1e-9))
    counts, means = stats.episodes[-last:], stats.mean[-last:]
    if counts.sum() == 0:
        raise ValueError(f"no episode ended in the last {FINAL_FRACTION:.0%} of the steps")
    return float(np.sum(np.where(counts > 0, means, 0.0) * counts) / counts.sum())


def permutation_p(x: np.ndarray, y: np.ndarray, exact_limit: int = 200_000,
                  samples: int = 100_000, seed: int = BOOTSTRAP_SEED) -> float:
    """Two-sided p-value of the Mann-Whitney statistic (P(x > y), ties half) against the
    exchangeability of the two groups' values: exact, over every relabelling, while there
    are at most ``exact_limit`` of them (10 seeds against 10: 184,756), else from
    ``samples`` seeded random relabellings."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    both = np.concatenate([x, y])
    n, k = len(both), len(x)

    def u_of(in_x: np.ndarray) -> np.ndarray:  # (R, n) boolean → U statistic per row
        greater = (both[:, None] > both[None, :]).astype(np.float64)
        greater += 0.5 * (both[:, None] == both[None, :])
        return np.einsum("ri,ij,rj->r", in_x, greater, ~in_x)

    centre = k * (n - k) / 2.0
    observed = abs(u_of(np.arange(n)[None, :] < k)[0] - centre)
    if math.comb(n, k) <= exact_limit:
        rows = np.zeros((math.comb(n, k), n), dtype=bool)
        for r, chosen in enumerate(itertools.combinations(range(n), k)):
            rows[r, list(chosen)] = True
    else:
        order = np.random.default_rng(seed).random((samples, n)).argsort(axis=1)
        rows = order < k
    extreme = np.abs(u_of(rows) - centre) >= observed - 1e-9
    return float(extreme.mean())


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjustment of ``p_values`` (Holm 1979): the family-wise error rate is
    at most α wherever an adjusted p ≤ α, whatever the tests' dependence."""
    p = np.asarray(p_values, dtype=np.float64)
    m = len(p)
    if m == 0:
        return p
    order = np.argsort(p, kind="stable")
    stepped = np.maximum.accumulate((m - np.arange(m)) * p[order])
    adjusted = np.empty(m)
    adjusted[order] = np.minimum(stepped, 1.0)
    return adjusted


def _of_regions(per_run: Callable[[BinStats], float],
                pooled: Callable[[BinStats], object]) -> tuple[RunMeasure, PooledMeasure]:
    """A measure read off region statistics: a run's own, and its cell's pooled ones."""
    return (lambda run, regions: per_run(result_region_stats(run, regions)),
            lambda runs, regions: pooled(pooled_region_stats(runs, regions)))


# Measures by name: (a run's value, the pooled figure of a cell's runs), given the regions.
MEASURES: dict[str, tuple[RunMeasure, PooledMeasure]] = {
    "score": (paper_measure, lambda runs, regions: score_paper(runs)),
    "median": _of_regions(median_measure, best_region),
    "mean": _of_regions(mean_measure, best_mean),
    "auc": _of_regions(auc_measure, auc_measure),
    "final": _of_regions(final_measure, final_measure),
}
MEASURE_NAMES = tuple(MEASURES)
MEASURE_TITLES = {"score": "paper score", "median": "region median", "mean": "best mean",
                  "auc": "AUC", "final": "final 10%"}


def _measure_stats(members: Sequence[Result], baseline: Sequence[Result] | None,
                   name: str, regions: int, reps: int) -> MeasureStats:
    """One measure of a cell: pooled figure, IQM [CI], P(> baseline) [CI], exact p."""
    measure, pooled_figure = MEASURES[name]
    x = seed_scores(members, measure, regions)
    pooled = pooled_figure(members, regions)
    if baseline is None:
        return MeasureStats(pooled, iqm_interval(x, reps), None, None, tuple(x.tolist()), None)
    y = seed_scores(baseline, measure, regions)
    return MeasureStats(pooled, iqm_interval(x, reps), improvement_interval(x, y, reps),
                        permutation_p(x, y), tuple(x.tolist()), tuple(y.tolist()))


def study_stats(
    runs: Sequence[Result],
    baseline_variant: str = BASELINE,
    label_by: str = LABEL_AUTO,
    regions: int = REGIONS,
    reps: int = REPS,
    measures: Sequence[str] = MEASURE_NAMES,
    baseline_arm: Mapping[str, str] | None = None,
) -> list[CellStats]:
    """Every cell's figures by each of ``measures`` (names of :data:`MEASURES`; the paper's
    score always), in table order. ``baseline_arm`` (field -> value, as the cells' labels
    show them) picks the baseline among the baseline variant's arms, so that arms of one
    variant are compared with each other (fp32 against bf16, say)."""
    unknown = [m for m in measures if m not in MEASURES]
    if unknown:
        raise ValueError(f"unknown measure(s) {', '.join(unknown)}; choose from "
                         f"{', '.join(MEASURE_NAMES)}")
    names = ["score", *(m for m in MEASURE_NAMES if m in measures and m != "score")]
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
        if baseline_arm:
            baselines = _arm_baselines(baselines, baseline_arm, task)
        for cell in cells:
            members = groups[task][cell]
            is_baseline = cell in baselines if baseline_arm else cell[0] == baseline_variant
            base = None if is_baseline else _matching_baseline(members, baselines, groups[task])
            base_runs = None if base is None else groups[task][base]
            out.append(CellStats(task, cell[0], arm_label(cell[1]), len(members), {
                name: _measure_stats(members, base_runs, name, regions, reps)
                for name in names}))
    return out


def _arm_baselines(baselines: Sequence[Cell], arm: Mapping[str, str], task: str) -> list[Cell]:
    """The baseline variant's cells whose arm has every ``field=value`` of ``arm``."""
    chosen = [c for c in baselines
              if all(str(dict(c[1]).get(k)) == v for k, v in arm.items())]
    if not chosen:
        have = "; ".join(arm_label(c[1]) or "(one arm)" for c in baselines)
        wanted = ", ".join(f"{k}={v}" for k, v in arm.items())
        raise ValueError(f"{task}: no baseline arm with {wanted} (its arms: {have})")
    return chosen


def _matching_baseline(members: Sequence[Result], baselines: Sequence[Cell],
                       groups: dict[Cell, list[Result]]) -> Cell | None:
    """The baseline cell to compare a cell (its runs ``members``) with: the only one, or the one
    agreeing with it on the most of the fields that tell the baseline cells apart (all of them
    where one does; None where two agree on as many), so that an arm that changes one setting
    of its own, say a buffer option, still meets the baseline it shares the rest with."""
    if len(baselines) <= 1:
        return baselines[0] if baselines else None
    fields = {k for b in baselines for k, _ in b[1]}
    telling = [k for k in sorted(fields) if len({dict(b[1]).get(k) for b in baselines}) > 1]
    mine = flat_config(members[0].config)
    agreeing = [sum(flat_config(groups[b][0].config).get(k) == mine.get(k) for k in telling)
                for b in baselines]
    best = max(agreeing)
    return baselines[agreeing.index(best)] if agreeing.count(best) == 1 else None


@dataclass(frozen=True)
class Tally:
    """How a set of comparisons came out, for one algorithm: the cells compared with their
    baseline, the tests (cells × measures), and how many found the cell ahead, behind, or
    neither at ``alpha`` (raw and Holm-adjusted p), and how many separated completely."""

    algo: str
    comparisons: int
    tests: int
    ahead: int
    behind: int
    not_separable: int
    ahead_holm: int
    behind_holm: int
    every_seed_above: int
    every_seed_below: int


def tally(cells: Sequence[CellStats], alpha: float = 0.05) -> list[Tally]:
    """Per algorithm, the outcome of every comparison in ``cells`` by every measure; Holm's
    adjustment runs over all of their p-values together."""
    tests = [(c, m) for c in cells for m in c.measures.values() if m.p is not None]
    adjusted = holm([m.p for _, m in tests if m.p is not None])  # all of them: see above
    def ahead(m: MeasureStats) -> bool:
        return m.improvement is not None and m.improvement.estimate > 0.5

    def behind(m: MeasureStats) -> bool:
        return m.improvement is not None and m.improvement.estimate < 0.5

    out = []
    for algo in dict.fromkeys(c.task.split()[0] for c, _ in tests):
        mine = [(c, m, float(q)) for (c, m), q in zip(tests, adjusted, strict=True)
                if c.task.split()[0] == algo]
        raw = [m for _, m, _ in mine if m.p is not None and m.p <= alpha]
        held = [m for _, m, q in mine if q <= alpha]
        separated = [m for _, m, _ in mine if "separated" in m.notes]
        out.append(Tally(
            algo, len({id(c) for c, _, _ in mine}), len(mine),
            sum(map(ahead, raw)), sum(map(behind, raw)), len(mine) - len(raw),
            sum(map(ahead, held)), sum(map(behind, held)),
            sum(map(ahead, separated)), sum(map(behind, separated))))
    return out


def tally_table(cells: Sequence[CellStats], baseline_variant: str = BASELINE,
                alpha: float = 0.05) -> str:
    """Markdown table of :func:`tally`: one row per algorithm."""
    rows = tally(cells, alpha)
    total = sum(t.tests for t in rows)
    lines = [f"| algorithm | cells compared | tests | ahead of {baseline_variant} (p ≤ {alpha:g}) "
             f"| behind (p ≤ {alpha:g}) | not separable | ahead, Holm | behind, Holm | "
             "every seed above | every seed below |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {t.algo} | {t.comparisons} | {t.tests} | {t.ahead} | {t.behind} | "
              f"{t.not_separable} | {t.ahead_holm} | {t.behind_holm} | {t.every_seed_above} | "
              f"{t.every_seed_below} |" for t in rows]
    return "\n".join(lines + ["", f"Tests: each compared cell by each measure, {total} in all; "
                               "Holm's adjustment runs over all of them together."])


def stats_table(cells: Sequence[CellStats], baseline_variant: str = BASELINE,
                holm_adjusted: bool = False) -> str:
    """Markdown table of :func:`study_stats`, one row per cell and measure: the pooled figure,
    IQM [CI], P(> baseline) [CI], the exact p-value (with ``holm_adjusted`` also its Holm
    adjustment over every p-value of the table) and the notes; their legend below."""
    pct = f"{CONFIDENCE:.0%}"
    tested = [m.p for c in cells for m in c.measures.values() if m.p is not None]
    adjusted = iter(holm(tested).tolist())
    holm_head, holm_rule = (" p (Holm) |", "---|") if holm_adjusted else ("", "")
    lines = [f"| task | variant | seeds | measure | pooled | IQM [{pct} CI] | "
             f"P(> {baseline_variant}) [{pct} CI] | p |{holm_head} notes |",
             f"|---|---|---|---|---|---|---|---|{holm_rule}---|"]
    used: set[str] = set()
    for c in cells:
        for name, m in c.measures.items():
            pooled = f"{m.pooled:.2f}" if isinstance(m.pooled, float) else str(m.pooled)
            notes = m.notes
            used.update(notes)
            p_text = "—" if m.p is None else f"{m.p:.3f}"
            holm_text = ""
            if holm_adjusted:
                holm_text = " — |" if m.p is None else f" {next(adjusted):.3f} |"
            lines.append(f"| {c.task} | {c.title} | {c.seeds} | {MEASURE_TITLES[name]} | "
                         f"{pooled} | {m.iqm} | {_or_dash(m.improvement)} | {p_text} |"
                         f"{holm_text} {', '.join(notes)} |")
    legend = [f"- {note}: {NOTES[note]}" for note in NOTES if note in used]
    if holm_adjusted:
        legend.append(f"- p (Holm): each p adjusted by Holm's method over the {len(tested)} "
                      "p-values of this table; ≤ 0.05 holds with a family-wise error of 5%")
    if any(isinstance(m.pooled, PaperScore) and m.pooled.approximate
           for c in cells for m in c.measures.values()):
        legend.append("- ≈: a paper score rebuilt from a summary's 100-bin curve (a summary "
                      "made before iteration curves were kept), not from its episodes")
    return "\n".join(lines + ([""] + legend if legend else []))


def _or_dash(value: object | None) -> str:
    return "—" if value is None else str(value)
