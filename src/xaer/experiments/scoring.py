"""The paper's scoring protocol: the best 5% region of a learning curve, by median return."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from xaer.experiments.results import RunCurve, find_runs, load_run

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


def score_returns(
    steps: np.ndarray, returns: np.ndarray, total_steps: int, regions: int = REGIONS
) -> Score:
    """Split the curve into ``regions`` equal spans of training steps, take the span whose
    episode returns have the highest median, and report that median with its IQR."""
    steps = np.asarray(steps, dtype=np.float64)
    returns = np.asarray(returns, dtype=np.float64)
    if steps.shape != returns.shape or steps.ndim != 1:
        raise ValueError(f"steps and returns must be equal-length 1-D arrays, got "
                         f"{steps.shape} and {returns.shape}")
    if total_steps <= 0:
        raise ValueError(f"total_steps must be positive, got {total_steps}")
    if regions < 1:
        raise ValueError(f"regions must be at least 1, got {regions}")
    if len(returns) == 0:
        raise ValueError("no finished episodes to score")
    region_of = np.minimum((steps * regions // total_steps).astype(np.int64), regions - 1)
    best: Score | None = None
    for r in np.unique(region_of):
        values = returns[region_of == r]
        median = float(np.median(values))
        if best is None or median > best.median:
            q25, q75 = np.percentile(values, [25, 75])
            best = Score(median, float(q25), float(q75), int(r), len(values))
    assert best is not None
    return best


def score_runs(runs: Sequence[RunCurve], regions: int = REGIONS) -> Score:
    """Score one run, or several seeds of one setting pooled region by region."""
    if not runs:
        raise ValueError("no runs to score")
    totals = {r.total_steps for r in runs}
    if len(totals) != 1:
        raise ValueError(f"runs pooled into one score must share total_steps, got {totals}")
    steps = np.concatenate([r.steps for r in runs])
    returns = np.concatenate([r.returns for r in runs])
    return score_returns(steps, returns, totals.pop(), regions)


def main(argv: Sequence[str] | None = None, prog: str = "xaer score") -> int:
    """``xaer score RUN_DIR...``: print each run's score."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__)
    parser.add_argument("runs", nargs="+", help="run folders, or folders holding runs")
    parser.add_argument("--regions", type=int, default=REGIONS)
    parser.add_argument("--json", action="store_true", help="print JSON lines instead of text")
    args = parser.parse_args(argv)
    paths = [p for root in args.runs for p in find_runs(root)]
    if not paths:
        parser.error(f"no run folders under {args.runs}")
    for path in paths:
        run = load_run(path)
        score = score_runs([run], args.regions)
        if args.json:
            print(json.dumps({"run": str(path), "complete": run.complete, **asdict(score)}))
        else:
            state = "" if run.complete else f"  (incomplete: {run.steps_done}/{run.total_steps})"
            print(f"{path}: {score}  region {score.region + 1}/{args.regions}, "
                  f"{score.episodes} episodes{state}")
    return 0
