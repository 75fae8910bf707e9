"""Scores of a learning curve: the paper's own statistic, and the region statistics beside it.

**The paper's score** (:func:`paper_score`) is the statistic the authors' public code
computes: RLlib's ``episode_reward_mean``, one value per training iteration (the mean return
of the episodes that ended in the iteration, padded with the most recent earlier episodes up
to :data:`SMOOTHING_EPISODES`), cut into :data:`PAPER_CHUNKS` consecutive chunks of
``n // 20 + 1`` iterations (:func:`paper_chunks`, as their plotting loop does), each chunk
described by its 25%, 50% and 75% quantiles; the chunk with the highest median (rounded to
two decimals, as they print it) is reported as "median (q25–q75)". An iteration is
:data:`ITERATION_STEPS` environment steps (:func:`iteration_ends`; see docs/experiments.md
for why). Summaries keep each run's iteration curve (``iterations.csv``), so the score is
exact from a summary too; an older summary without it is scored from its 100-bin curve, and
the score is marked approximate (``≈``).

**The region statistics** (:func:`region_stats`): the steps cut into 20 equal regions, each
region's episode returns described (episodes, mean, median, quartiles). The *region median*
(:func:`best_region`, the highest median of raw episode returns over the regions) is what
xaer called its paper score before it computed the paper's own; the best region mean and the
other measures of :mod:`xaer.analysis.stats` are chosen from the same regions, from a run
folder's episodes here, and once for all into a summary folder's ``regions.csv`` by ``xaer
summarize``, so both give the same figures to the last bit. Several seeds are pooled region
by region by concatenating their episodes. A summary keeps, per region, the returns at 101
evenly spaced ranks (``quantiles.csv``; every episode of a region of at most 101): pooled, it
stands in with that many returns filled in between those ranks, so pooled counts and means
are exact, and pooled quantiles are exact up to 101 episodes a region and within the 1% rank
spacing above.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from xaer.analysis.results import (
    BinStats,
    IterationCurve,
    Result,
    RunCurve,
    quantile_ranks,
)

REGIONS = 20
# RLlib 1.2's metrics_smoothing_episodes: an iteration's mean return takes at least this many
# episodes, the most recent earlier ones filling in where the iteration has fewer.
SMOOTHING_EPISODES = 100
# Environment steps per training iteration (RLlib's result.json line); see iteration_ends.
ITERATION_STEPS = 1024
PAPER_CHUNKS = 20


@dataclass(frozen=True)
class Score:
    """Median episode return of the best region, its inter-quartile range, and where it is."""

    median: float
    q25: float
    q75: float
    region: int
    episodes: int

    def __str__(self) -> str:
        return f"{self.median:.2f} ({self.q25:.2f}–{self.q75:.2f})"


@dataclass(frozen=True)
class MeanScore:
    """The highest region mean of episode returns, and which region has it: the figure to read
    where the paper's median is pinned (e.g. at -1 when most episodes end in a violation)."""

    mean: float
    region: int
    episodes: int

    def __str__(self) -> str:
        return f"{self.mean:.2f}"


def step_bins(steps: np.ndarray, total_steps: int, bins: int) -> np.ndarray:
    """The bin of each episode end step: ``bins`` equal spans, the last also taking
    ``total_steps`` itself."""
    return np.minimum((np.asarray(steps) * bins // total_steps).astype(np.int64), bins - 1)


def bin_stats(steps: np.ndarray, returns: np.ndarray, total_steps: int, bins: int) -> BinStats:
    """Split the curve into ``bins`` equal spans of training steps (the last span also takes
    step ``total_steps``) and describe each span's episode returns."""
    steps = np.asarray(steps, dtype=np.float64)
    returns = np.asarray(returns, dtype=np.float64)
    if steps.shape != returns.shape or steps.ndim != 1:
        raise ValueError(f"steps and returns must be equal-length 1-D arrays, got "
                         f"{steps.shape} and {returns.shape}")
    if total_steps <= 0:
        raise ValueError(f"total_steps must be positive, got {total_steps}")
    if bins < 1:
        raise ValueError(f"bins must be at least 1, got {bins}")
    which = step_bins(steps, total_steps, bins)
    counts = np.bincount(which, minlength=bins)
    grouped = np.split(returns[np.argsort(which, kind="stable")], np.cumsum(counts)[:-1])
    stats = np.full((4, bins), np.nan)
    quantiles = np.full((bins, len(quantile_ranks(0))), np.nan)
    for b in np.flatnonzero(counts):
        values = grouped[b]
        stats[:, b] = (values.mean(), np.median(values), *np.percentile(values, [25, 75]))
        quantiles[b] = np.sort(values)[quantile_ranks(len(values))]
    mean, median, q25, q75 = stats
    return BinStats(int(total_steps), counts, mean, median, q25, q75, quantiles=quantiles)


def region_stats(
    steps: np.ndarray, returns: np.ndarray, total_steps: int, regions: int = REGIONS
) -> BinStats:
    """The per-region statistics that the paper's score is chosen from (and regions.csv holds)."""
    if regions < 1:
        raise ValueError(f"regions must be at least 1, got {regions}")
    return bin_stats(steps, returns, total_steps, regions)


def best_region(stats: BinStats) -> Score:
    """The paper's score: the region with the highest median return, with its IQR."""
    if not (stats.episodes > 0).any():
        raise ValueError("no finished episodes to score")
    r = int(np.argmax(np.where(stats.episodes > 0, stats.median, -np.inf)))
    return Score(float(stats.median[r]), float(stats.q25[r]), float(stats.q75[r]), r,
                 int(stats.episodes[r]))


def best_mean(stats: BinStats) -> MeanScore:
    """The region with the highest mean return, and that mean."""
    if not (stats.episodes > 0).any():
        raise ValueError("no finished episodes to score")
    r = int(np.argmax(np.where(stats.episodes > 0, stats.mean, -np.inf)))
    return MeanScore(float(stats.mean[r]), r, int(stats.episodes[r]))


def score_returns(
    steps: np.ndarray, returns: np.ndarray, total_steps: int, regions: int = REGIONS
) -> Score:
    """Split the curve into ``regions`` equal spans of training steps, take the span whose
    episode returns have the highest median, and report that median with its IQR."""
    return best_region(region_stats(steps, returns, total_steps, regions))


def stand_in_episodes(stats: BinStats) -> tuple[np.ndarray, np.ndarray]:
    """(steps, returns) of as many episodes per span as ``stats`` counts, each at its span's
    first step, their returns filled in linearly between the ranks that ``stats.quantiles``
    keeps: the very episodes where a span has at most QUANTILE_POINTS of them."""
    if stats.quantiles is None:
        raise ValueError("pooling a summary with others needs its quantiles.csv")
    starts = -(-np.arange(stats.bins) * stats.total_steps // stats.bins)  # ceil
    returns = []
    for b in np.flatnonzero(stats.episodes):
        n = int(stats.episodes[b])
        ranks, first = np.unique(quantile_ranks(n), return_index=True)
        returns.append(np.interp(np.arange(n), ranks, stats.quantiles[b, first]))
    steps = np.repeat(starts, stats.episodes)
    return steps, np.concatenate(returns) if returns else np.zeros(0)


def result_region_stats(result: Result, regions: int = REGIONS) -> BinStats:
    """A run folder's region statistics computed from its episodes, a summary's as stored."""
    if isinstance(result, RunCurve):
        return region_stats(result.steps, result.returns, result.total_steps, regions)
    if result.regions.bins != regions:
        raise ValueError(f"{result.path} is a summary of {result.regions.bins} regions; it "
                         f"cannot be scored with {regions}")
    return result.regions


def pooled_region_stats(results: Sequence[Result], regions: int = REGIONS) -> BinStats:
    """Region statistics of one run, or of several seeds of one setting pooled region by
    region: their episodes concatenated (summaries' stand-ins, see :func:`stand_in_episodes`)."""
    if not results:
        raise ValueError("no runs to score")
    totals = {r.total_steps for r in results}
    if len(totals) != 1:
        raise ValueError(f"runs pooled into one score must share total_steps, got {totals}")
    if len(results) == 1:
        return result_region_stats(results[0], regions)
    total = totals.pop()
    parts = [(r.steps, r.returns) if isinstance(r, RunCurve)
             else stand_in_episodes(result_region_stats(r, regions)) for r in results]
    pooled = region_stats(np.concatenate([p[0] for p in parts]),
                          np.concatenate([p[1] for p in parts]), total, regions)
    if all(isinstance(r, RunCurve) for r in results):
        return pooled
    # stand-ins keep counts and quantiles, not means: pool the runs' own region means instead
    own = [result_region_stats(r, regions) for r in results]
    counts = np.stack([o.episodes for o in own])
    weights = counts / np.maximum(counts.sum(axis=0), 1)
    means = np.nansum(np.stack([o.mean for o in own]) * weights, axis=0)
    return replace(pooled, mean=np.where(pooled.episodes > 0, means, np.nan))


def score_runs(runs: Sequence[Result], regions: int = REGIONS) -> Score:
    """Score one run, or several seeds of one setting pooled region by region."""
    return best_region(pooled_region_stats(runs, regions))


@dataclass(frozen=True)
class PaperScore:
    """The paper's score: the median ``episode_reward_mean`` of the best chunk of training
    iterations, with its quartiles; which chunk, and how many iterations it holds."""

    median: float
    q25: float
    q75: float
    chunk: int
    iterations: int
    approximate: bool = False

    def __str__(self) -> str:
        mark = "≈" if self.approximate else ""
        return f"{mark}{self.median:.2f} ({self.q25:.2f}–{self.q75:.2f})"


def first_iteration_end(learning_starts: int, num_envs: int) -> int:
    """The environment step at which a run's first training iteration ends: its first
    gradient step, the first vector step at or after ``learning_starts`` (RLlib reports no
    iteration before its replay has started, so the first covers every earlier episode)."""
    n = max(1, int(num_envs))
    return max(n, -(-int(learning_starts) // n) * n)


def iteration_ends(total_steps: int, first_end: int,
                   iteration_steps: int = ITERATION_STEPS) -> np.ndarray:
    """The last environment step of each training iteration: ``first_end``, then every
    ``iteration_steps``, and ``total_steps`` where the run ends inside an iteration."""
    if total_steps < 1 or iteration_steps < 1:
        raise ValueError(f"total_steps and iteration_steps must be positive, got "
                         f"{total_steps} and {iteration_steps}")
    first = min(int(first_end), int(total_steps))
    ends = np.arange(first, total_steps + 1, iteration_steps, dtype=np.int64)
    return ends if ends[-1] == total_steps else np.append(ends, np.int64(total_steps))


def iteration_curve(steps: np.ndarray, returns: np.ndarray, ends: np.ndarray,
                    smoothing: int = SMOOTHING_EPISODES,
                    approximate: bool = False) -> IterationCurve:
    """``episode_reward_mean`` per iteration from the episodes' end steps and returns (in the
    order they ended): the mean over the iteration's episodes, or, where it has fewer than
    ``smoothing``, over the last ``smoothing`` episodes that ended by its end (RLlib 1.2's
    metrics collection)."""
    steps = np.asarray(steps, dtype=np.float64)
    returns = np.asarray(returns, dtype=np.float64)
    if steps.shape != returns.shape or steps.ndim != 1:
        raise ValueError(f"steps and returns must be equal-length 1-D arrays, got "
                         f"{steps.shape} and {returns.shape}")
    if np.any(np.diff(steps) < 0):
        raise ValueError("episode end steps must be in the order the episodes ended")
    ends = np.asarray(ends, dtype=np.int64)
    upto = np.searchsorted(steps, ends, side="right")  # episodes ended by each iteration's end
    since = np.concatenate([[0], upto[:-1]])
    start = np.minimum(since, np.maximum(upto - smoothing, 0))
    total = np.concatenate([[0.0], np.cumsum(returns)])
    count = upto - start
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(count > 0, (total[upto] - total[start]) / count, np.nan)
    return IterationCurve(ends, upto - since, means, approximate)


def paper_chunks(values: np.ndarray, chunks: int = PAPER_CHUNKS) -> list[np.ndarray]:
    """Consecutive chunks of an iteration sequence as the authors' plotting loop cuts it:
    ``chunks`` chunks of ``n // chunks + 1`` values when ``n > chunks`` (the last ones short
    or empty), else chunks of 2; empty chunks left out."""
    values = np.asarray(values, dtype=np.float64)
    n = len(values)
    size, count = (n // chunks + 1, chunks) if n > chunks else (2, n)
    return [c for c in (values[i * size:(i + 1) * size] for i in range(count)) if len(c)]


def paper_score(curves: Sequence[IterationCurve], chunks: int = PAPER_CHUNKS) -> PaperScore:
    """The paper's score of one run's iteration curve, or of several seeds' pooled chunk by
    chunk (the values of chunk k of every seed together). Iterations before any episode
    ended (NaN) are left out, as they have no mean return."""
    if not curves:
        raise ValueError("no iteration curves to score")
    per_run = [paper_chunks(c.reward_mean[np.isfinite(c.reward_mean)], chunks) for c in curves]
    pooled = [np.concatenate([run[k] for run in per_run if k < len(run)])
              for k in range(max(len(run) for run in per_run))]
    if not pooled:
        raise ValueError("no finished episodes to score")
    quartiles = np.array([np.quantile(values, [0.25, 0.5, 0.75]) for values in pooled])
    best = int(np.argmax(np.round(quartiles[:, 1], 2)))
    return PaperScore(float(quartiles[best, 1]), float(quartiles[best, 0]),
                      float(quartiles[best, 2]), best, len(pooled[best]),
                      any(c.approximate for c in curves))


def run_iteration_ends(result: Result, iteration_steps: int = ITERATION_STEPS) -> np.ndarray:
    """A run's iteration ends, from its config (learning start, number of environments)."""
    config = result.config
    return iteration_ends(result.total_steps,
                          first_iteration_end(int(config.get("learning_starts") or 0),
                                              int(config.get("num_envs") or 1)),
                          iteration_steps)


def result_iteration_curve(result: Result,
                           iteration_steps: int = ITERATION_STEPS) -> IterationCurve:
    """A result's iteration curve: exact from a run folder's episodes or from a summary's
    ``iterations.csv`` (made at :data:`ITERATION_STEPS`); otherwise rebuilt from the summary's
    binned curve, each bin's episodes spread evenly over its steps with the bin's mean return,
    and marked approximate."""
    ends = run_iteration_ends(result, iteration_steps)
    if isinstance(result, RunCurve):
        return iteration_curve(result.steps, result.returns, ends)
    if result.iterations is not None and iteration_steps == ITERATION_STEPS:
        return result.iterations
    curve = result.curve
    counts = curve.episodes.astype(np.int64)
    edges = curve.edges
    rank = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    which = np.repeat(np.arange(curve.bins), counts)
    steps = edges[which] + (rank + 1) / counts[which] * (edges[which + 1] - edges[which])
    returns = np.repeat(np.nan_to_num(curve.mean), counts)
    return iteration_curve(steps, returns, ends, approximate=True)


def score_paper(runs: Sequence[Result], iteration_steps: int = ITERATION_STEPS) -> PaperScore:
    """The paper's score of one run, or of several seeds of one setting pooled."""
    return paper_score([result_iteration_curve(r, iteration_steps) for r in runs])
