"""The paper's scoring protocol: the best 5% region of a learning curve, by median return.

One function, :func:`region_stats`, computes the per-region statistics (episodes, mean,
median, quartiles, percentiles) that every score is chosen from: from a run folder's episodes
here, and once for all into a summary folder's ``regions.csv`` by ``xaer summarize``. A
summary is then scored from that file by the same :func:`best_region`, so both give the same
score to the last bit. Several seeds are pooled region by region by concatenating their
episodes (as the paper does). A summary keeps, per region, the returns at 101 evenly spaced
ranks (``quantiles.csv``; every episode of a region of at most 101): pooled, it stands in with
that many returns filled in between those ranks, so pooled counts and means are exact, and
pooled quantiles are exact up to 101 episodes a region and within the 1% rank spacing above.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np

from xaer.analysis.results import (
    BinStats,
    Result,
    RunCurve,
    find_results,
    load_result,
    quantile_ranks,
)
from xaer.cli_text import description

REGIONS = 20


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
    return BinStats(int(total_steps), counts, *stats, quantiles=quantiles)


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


def main(argv: Sequence[str] | None = None, prog: str = "xaer score") -> int:
    """``xaer score RUN_DIR...``: print each run's score and its best region mean."""
    parser = argparse.ArgumentParser(prog=prog, description=description(__doc__))
    parser.add_argument("runs", nargs="+",
                        help="run or summary folders, or folders holding them")
    parser.add_argument("--regions", type=int, default=REGIONS,
                        help=f"equal spans of steps a run is split into (default {REGIONS}: "
                             "the paper's regions of 5%% each)")
    parser.add_argument("--json", action="store_true", help="print JSON lines instead of text")
    args = parser.parse_args(argv)
    paths = [p for root in args.runs for p in find_results(root)]
    if not paths:
        parser.error(f"no run or summary folders under {args.runs}")
    for path in paths:
        run = load_result(path)
        stats = result_region_stats(run, args.regions)
        score, mean = best_region(stats), best_mean(stats)
        if args.json:
            print(json.dumps({"run": str(path), "complete": run.complete, **asdict(score),
                              "best_mean": mean.mean, "best_mean_region": mean.region}))
        else:
            state = "" if run.complete else f"  (incomplete: {run.steps_done}/{run.total_steps})"
            print(f"{path}: {score}  region {score.region + 1}/{args.regions}, "
                  f"{score.episodes} episodes  |  best mean {mean} "
                  f"(region {mean.region + 1}){state}")
    return 0
