"""Summary folders: a run folder reduced to a few compact files that every reader accepts.

``xaer summarize RUN_DIR... --out RESULTS_DIR`` writes ``RESULTS_DIR/<run folder name>/``:

``config.yaml``     the run's resolved config, copied verbatim (``xaer train --config`` on it
                    trains that run again)
``status.json``     the run's status, copied (steps done, complete or not)
``regions.csv``     region,start_step,end_step,episodes,median,q25,q75,mean: the 20 regions of
                    5% of the steps that the paper's score is chosen from, as
                    :func:`xaer.analysis.scoring.region_stats` computes them; floats are
                    written to round-trip, so a summary scores exactly as its run folder
``quantiles.csv``   region,q0..q100: per region the returns at 101 evenly spaced ranks of its
                    sorted episodes (every episode of a region of at most 101), for pooling
                    several summaries into one score
``curve.csv``       end_step,median,q25,q75,mean,count: the learning curve in 100 step bins
``iterations.csv``  end_step,episodes,reward_mean: RLlib's ``episode_reward_mean`` per
                    training iteration (:func:`xaer.analysis.scoring.iteration_curve`), the
                    curve the paper's score is computed from, exactly
``clusters.csv``    step,cluster,buffer_share,sample_share: per kept logged step (at most about
                    100) each cluster's share of the buffer (size / total size) and of the
                    batches sampled since the previous kept step (its increase in ``samples``
                    / the total increase); rows where both are 0 are left out
``labels.csv``      end_step,steps,<label>...: per 100 step bins, the environment steps of the
                    episodes that ended in the bin and how many carried each explanation label
                    (raw sums, for :mod:`xaer.analysis.label_rates`); only where the run logs labels

No checkpoints and no per-episode rows: a summary is tens of KB, and its iteration curve about
30 KB per 10⁶ steps of training.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from xaer.analysis.label_rates import labels_csv, run_label_counts
from xaer.analysis.results import BinStats, IterationCurve, load_run
from xaer.analysis.scoring import (
    REGIONS,
    bin_stats,
    iteration_curve,
    region_stats,
    run_iteration_ends,
)
from xaer.training import runs
from xaer.training.runs import (
    CURVE_COLUMNS,
    ITERATION_COLUMNS,
    QUANTILE_COLUMNS,
    REGION_COLUMNS,
    SHARE_COLUMNS,
)

CURVE_BINS = 100
SHARE_STEPS = 100
SHARE_ROWS = 20_000  # fewer kept steps when there are very many clusters: files stay small


@dataclass(frozen=True)
class ClusterShares:
    """Each cluster's share of the buffer and of the sampled batches at kept logged steps."""

    steps: np.ndarray  # (S,)
    clusters: tuple[str, ...]  # (C,)
    buffer: np.ndarray  # (S, C); rows sum to 1, NaN while the buffer is empty
    sampled: np.ndarray  # (S, C); rows sum to 1, NaN where nothing was sampled since the last


def cluster_shares(steps: np.ndarray, clusters: np.ndarray, sizes: np.ndarray,
                   samples: np.ndarray, max_steps: int = SHARE_STEPS) -> ClusterShares:
    """Shares from clusters.csv columns (``samples`` counts batches drawn so far), kept at
    ``max_steps`` evenly spaced logged steps (first and last included)."""
    logged, row = np.unique(steps, return_inverse=True)
    if len(logged) == 0:
        return ClusterShares(logged, (), np.zeros((0, 0)), np.zeros((0, 0)))
    names, col = np.unique(clusters.astype(str), return_inverse=True)
    size = np.zeros((len(logged), len(names)))
    drawn = np.zeros((len(logged), len(names)))
    size[row, col] = sizes
    drawn[row, col] = samples
    drawn = np.maximum.accumulate(drawn, axis=0)  # a cluster absent from a snapshot keeps its count
    keep_steps = max(2, min(max_steps, SHARE_ROWS // max(len(names), 1)))
    keep = np.unique(np.rint(np.linspace(0, len(logged) - 1, keep_steps)).astype(np.int64))
    size, drawn = size[keep], drawn[keep]
    increase = np.diff(drawn, axis=0, prepend=0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        buffer = size / size.sum(axis=1, keepdims=True)
        sampled = increase / increase.sum(axis=1, keepdims=True)
    return ClusterShares(logged[keep], tuple(str(n) for n in names), buffer, sampled)


def read_cluster_shares(folder: str | Path) -> ClusterShares | None:
    """A run folder's cluster shares computed from its clusters.csv, a summary's as stored;
    None when the folder has no cluster log."""
    folder = Path(folder)
    if runs.is_run_dir(folder):
        log = runs.read_clusters(folder)
        if log is None:
            return None
        return cluster_shares(log.steps, log.clusters, log.sizes.astype(np.float64),
                              log.samples.astype(np.float64))
    if not runs.has_table(folder, "shares"):
        return None
    path, header, rows = runs.read_table(folder, "shares")
    text = np.array(rows, dtype=str).reshape(-1, len(header))
    if any(c not in header for c in SHARE_COLUMNS):
        raise ValueError(f"{path}: header must hold {list(SHARE_COLUMNS)}")
    col = {c: text[:, header.index(c)] for c in SHARE_COLUMNS}
    steps, row = np.unique(col["step"].astype(np.int64), return_inverse=True)
    names, which = np.unique(col["cluster"], return_inverse=True)
    buffer = np.zeros((len(steps), len(names)))
    sampled = np.zeros((len(steps), len(names)))
    buffer[row, which] = [float(v) if v else np.nan for v in col["buffer_share"]]
    sampled[row, which] = [float(v) if v else np.nan for v in col["sample_share"]]
    # a share is undefined for a whole step (nothing stored or drawn), never for one cluster
    buffer[np.isnan(buffer).any(axis=1)] = np.nan
    sampled[np.isnan(sampled).any(axis=1)] = np.nan
    return ClusterShares(steps, tuple(str(n) for n in names), buffer, sampled)


def summarize(run_dir: str | Path, out_dir: str | Path) -> Path:
    """Write the summary folder ``out_dir/<run folder name>`` of a finished or partial run."""
    run_dir = Path(run_dir)
    if not runs.is_run_dir(run_dir):
        kind = "a summary folder already" if runs.is_summary_dir(run_dir) else "not a run folder"
        raise ValueError(f"{run_dir} is {kind} (a run folder holds {runs.RUN_LAYOUT})")
    name = run_dir.resolve().name
    target = Path(out_dir) / name
    if not name or target.resolve().parent != Path(out_dir).resolve() or target.is_symlink():
        raise ValueError(f"the summary of {run_dir} would not be a folder of {out_dir} "
                         f"({target}); name the run folder itself")
    if target.exists() and (target.resolve() == run_dir.resolve() or runs.is_run_dir(target)):
        raise ValueError(f"{target} is a run folder; summaries go to another folder")
    run = load_run(run_dir)
    regions = region_stats(run.steps, run.returns, run.total_steps, REGIONS)
    iterations = iteration_curve(run.steps, run.returns, run_iteration_ends(run))
    counts = run_label_counts(run_dir, run.total_steps)
    shares = read_cluster_shares(run_dir)
    runs.write_summary(run_dir, target, {
        "regions": _regions_csv(regions),
        "quantiles": _quantiles_csv(regions),
        "curve": _curve_csv(bin_stats(run.steps, run.returns, run.total_steps, CURVE_BINS)),
        "iterations": _iterations_csv(iterations),
        "labels": None if counts is None else labels_csv(counts),
        "shares": None if shares is None else _shares_csv(shares),
    })
    return target


def _num(x: float) -> str:
    """A float that reads back to the same bits; empty for NaN."""
    return "" if np.isnan(x) else repr(float(x))


def _csv(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return out.getvalue()


def _regions_csv(stats: BinStats) -> str:
    edges = stats.edges
    rows = [[str(r), f"{edges[r]:.10g}", f"{edges[r + 1]:.10g}", str(int(stats.episodes[r])),
             _num(stats.median[r]), _num(stats.q25[r]), _num(stats.q75[r]), _num(stats.mean[r])]
            for r in range(stats.bins)]
    return _csv(REGION_COLUMNS, rows)


def _quantiles_csv(stats: BinStats) -> str:
    assert stats.quantiles is not None
    rows = [[str(r), *(_num(v) for v in stats.quantiles[r])] for r in range(stats.bins)]
    return _csv(QUANTILE_COLUMNS, rows)


def _curve_csv(stats: BinStats) -> str:
    ends = stats.edges[1:]
    rows = [[f"{ends[b]:.10g}", _num(stats.median[b]), _num(stats.q25[b]), _num(stats.q75[b]),
             _num(stats.mean[b]), str(int(stats.episodes[b]))] for b in range(stats.bins)]
    return _csv(CURVE_COLUMNS, rows)


def _iterations_csv(curve: IterationCurve) -> str:
    rows = [[str(int(end)), str(int(n)), _num(mean)]
            for end, n, mean in zip(curve.end_steps, curve.episodes, curve.reward_mean,
                                    strict=True)]
    return _csv(ITERATION_COLUMNS, rows)


def _shares_csv(shares: ClusterShares) -> str:
    def share(x: float) -> str:
        return "" if np.isnan(x) else f"{x:.4g}"

    rows = [[str(int(step)), name, share(shares.buffer[i, j]), share(shares.sampled[i, j])]
            for i, step in enumerate(shares.steps) for j, name in enumerate(shares.clusters)
            if shares.buffer[i, j] > 0 or shares.sampled[i, j] > 0]
    return _csv(SHARE_COLUMNS, rows)
