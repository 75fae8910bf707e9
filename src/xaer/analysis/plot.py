"""Learning curves per task (one line per variant, median return with its IQR band, or mean
return with the range of the seeds' means, each legend saying which band it shows), and each
cluster's share of the buffer and of the sampled batches over training; step axes in
engineering notation (100k, 1M).

Run folders are binned from their episodes; summary folders plot their ``curve.csv`` (100
bins, which a plot holding summaries then uses for run folders too). A line pooling several
run folders takes the quantiles of all their episodes in a bin; one pooling summaries
averages the runs' bin quantiles weighted by their episode counts (a summary does not hold the
episodes themselves)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from xaer.analysis.grouping import (
    LABEL_AUTO,
    cell_title,
    group_runs,
    ordered_cells,
    ordered_tasks,
)
from xaer.analysis.results import BinStats, Result, RunCurve
from xaer.analysis.scoring import bin_stats
from xaer.analysis.summary import CURVE_BINS, ClusterShares, read_cluster_shares

TOP_CLUSTERS = 7  # clusters drawn by name; the rest are stacked as "other"
OTHER = "other"


def binned_curve(
    runs: Sequence[Result], bins: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(bin centres, median, q25, q75) of episode returns pooled over runs, per step bin.

    Empty bins are NaN, so a plotted line shows a gap rather than an invented value. Where a
    summary is among ``runs``, the bins are the summaries' own (``bins`` is not used).
    """
    if all(isinstance(r, RunCurve) for r in runs):
        total = max(r.total_steps for r in runs)
        steps = np.concatenate([r.steps for r in runs])  # type: ignore[union-attr]
        returns = np.concatenate([r.returns for r in runs])  # type: ignore[union-attr]
        stats = bin_stats(steps, returns, total, bins)
    else:
        stats = _pooled_curve(runs)
    centres = (np.arange(stats.bins) + 0.5) * stats.total_steps / stats.bins
    return centres, stats.median, stats.q25, stats.q75


def binned_mean_curve(
    runs: Sequence[Result], bins: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(bin centres, mean, lowest seed mean, highest seed mean) of episode returns per step bin.

    The mean pools every episode of the runs in the bin (exact from summaries too: their bin
    means weighted by episode counts); the band spans the runs' own bin means, so it shows how
    far seeds disagree where a median is pinned (say at a -1 violation). Empty bins are NaN.
    """
    if not all(isinstance(r, RunCurve) for r in runs):
        bins = CURVE_BINS
    parts = [r.curve if not isinstance(r, RunCurve) else
             bin_stats(r.steps, r.returns, r.total_steps, bins) for r in runs]
    if len({(p.total_steps, p.bins) for p in parts}) != 1:
        raise ValueError("runs pooled into one mean curve must share total_steps and bins, got "
                         f"{sorted({(p.total_steps, p.bins) for p in parts})}")
    means = np.stack([p.mean for p in parts])
    counts = np.stack([p.episodes for p in parts]).astype(np.float64)
    total = counts.sum(axis=0)
    with np.errstate(invalid="ignore"):
        pooled = np.where(total > 0, np.nansum(means * counts, axis=0) / np.maximum(total, 1),
                          np.nan)
    seen = np.isfinite(means).any(axis=0)
    low = np.full(parts[0].bins, np.nan)
    high = np.full(parts[0].bins, np.nan)
    low[seen] = np.nanmin(means[:, seen], axis=0)
    high[seen] = np.nanmax(means[:, seen], axis=0)
    centres = (np.arange(parts[0].bins) + 0.5) * parts[0].total_steps / parts[0].bins
    return centres, pooled, low, high


def _pooled_curve(runs: Sequence[Result]) -> BinStats:
    """Bin statistics of runs that include summaries: count-weighted averages of quantiles."""
    totals = {r.total_steps for r in runs}
    if len(totals) != 1:
        raise ValueError(f"a curve pooling summaries needs one total_steps, got {sorted(totals)}")
    parts = [bin_stats(r.steps, r.returns, r.total_steps, CURVE_BINS)
             if isinstance(r, RunCurve) else r.curve for r in runs]
    if len(parts) == 1:
        return parts[0]
    if len({p.bins for p in parts}) != 1:
        raise ValueError("summaries pooled into one curve must share their bins")
    counts = np.stack([p.episodes for p in parts]).astype(np.float64)
    total = counts.sum(axis=0)
    weights = counts / np.maximum(total, 1)

    def average(name: str) -> np.ndarray:
        values = np.stack([getattr(p, name) for p in parts])
        return np.where(total > 0, np.nansum(values * weights, axis=0), np.nan)

    return BinStats(parts[0].total_steps, total.astype(np.int64), average("mean"),
                    average("median"), average("q25"), average("q75"))


def _figure(rows: int, cols: int, width: float, height: float) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    return fig, axes


def _save(fig: Any, out: str | Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")  # legends placed outside stay whole
    plt.close(fig)
    return out


LONG_LABEL = 45  # legend entries longer than this go below the panel


CURVE_MEASURES = ("median", "mean")
# what the shaded band around each line is, by measure (binned_curve, binned_mean_curve)
BAND_LABELS = {
    "median": "band: IQR (25th–75th percentile) of episode returns",
    "mean": "band: min–max of seed means",
}


def steps_formatter() -> Any:
    """Tick labels for environment steps in engineering notation: 0, 500k, 1M, 2.5M."""
    from matplotlib.ticker import EngFormatter

    return EngFormatter(sep="")


def plot_runs(runs: Sequence[Result], out: str | Path, bins: int = 40,
              label_by: str = LABEL_AUTO, measure: str = "median") -> Path:
    """Write one panel of learning curves per task to ``out`` (PNG, SVG or PDF, by suffix):
    ``measure`` "median" (with the IQR band) or "mean" (with the range of the seeds' means),
    the band named in each legend (``BAND_LABELS``). Where summaries are among ``runs``,
    every line has their bins, for comparable lines."""
    if not runs:
        raise ValueError("no runs to plot")
    if measure not in CURVE_MEASURES:
        raise ValueError(f"measure must be one of {CURVE_MEASURES}, got {measure!r}")
    from matplotlib.patches import Patch

    curve = binned_curve if measure == "median" else binned_mean_curve
    if not all(isinstance(r, RunCurve) for r in runs):
        bins = CURVE_BINS
    groups = group_runs(runs, label_by)
    tasks = ordered_tasks(groups)
    cols = min(3, len(tasks))
    fig, axes = _figure(math.ceil(len(tasks) / cols), cols, 5.2, 3.6)
    for ax, task in zip(axes.flat, tasks, strict=False):
        for cell in ordered_cells(groups[task]):
            x, centre, low, high = curve(groups[task][cell], bins)
            seeds = len(groups[task][cell])
            (line,) = ax.plot(x, centre,
                              label=f"{cell_title(cell)} ({seeds} seed{'s' * (seeds > 1)})")
            ax.fill_between(x, low, high, color=line.get_color(), alpha=0.2, linewidth=0)
        ax.set_title(task)
        ax.set_xlabel("environment steps")
        ax.xaxis.set_major_formatter(steps_formatter())
        ax.set_ylabel(f"{measure} episode return")
        ax.grid(alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        below = max(len(label) for label in labels) > LONG_LABEL
        handles.append(Patch(facecolor="0.5", alpha=0.3, linewidth=0))
        labels.append(BAND_LABELS[measure])
        if below:  # below the panel, not over it
            ax.legend(handles, labels, fontsize="small", loc="upper left",
                      bbox_to_anchor=(0.0, -0.22))
        else:
            ax.legend(handles, labels, fontsize="small")
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    return _save(fig, out)


def mean_shares(shares: Sequence[ClusterShares]) -> ClusterShares:
    """Several seeds' cluster shares on the steps of the longest one, averaged over the seeds
    that have reached each step."""
    longest = max(shares, key=lambda s: s.steps[-1] if len(s.steps) else -1)
    steps = longest.steps
    names = tuple(sorted({n for s in shares for n in s.clusters}))
    out = np.full((2, len(shares), len(steps), len(names)), np.nan)
    for i, s in enumerate(shares):
        if not len(s.steps):
            continue
        for j, name in enumerate(names):
            for k, table in enumerate((s.buffer, s.sampled)):
                if name in s.clusters:
                    column = table[:, s.clusters.index(name)]
                else:  # a cluster this seed never had: share 0 wherever shares are defined
                    column = np.where(np.isnan(table).all(axis=1), np.nan, 0.0)
                out[k, i, :, j] = np.interp(steps, s.steps, column, left=np.nan, right=np.nan)
    seen = np.isfinite(out).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nansum(out, axis=1) / seen
    return ClusterShares(steps, names, mean[0], mean[1])


def plot_cluster_shares(runs: Sequence[Result], out: str | Path,
                        label_by: str = LABEL_AUTO) -> Path:
    """Write, per task and cell, stacked areas of each cluster's share of the buffer and of the
    sampled batches over training (the largest clusters by name, the rest as "other")."""
    groups = group_runs(runs, label_by)
    panels: list[tuple[str, ClusterShares]] = []
    for task in ordered_tasks(groups):
        for cell in ordered_cells(groups[task]):
            shares = [read_cluster_shares(r.path) for r in groups[task][cell]]
            found = [s for s in shares if s is not None and len(s.steps)]
            if found and any(len(s.clusters) > 1 for s in found):  # one cluster: nothing to show
                panels.append((f"{task}: {cell_title(cell)} ({len(found)} seed"
                               f"{'s' * (len(found) > 1)})", mean_shares(found)))
    if not panels:
        raise ValueError("no cluster statistics to plot (no clusters.csv with more than one "
                         "cluster in these folders)")
    weight: dict[str, float] = {}
    for _, s in panels:
        for j, name in enumerate(s.clusters):
            both = np.concatenate([s.buffer[:, j], s.sampled[:, j]])
            weight[name] = max(weight.get(name, 0.0), float(np.nan_to_num(np.nanmean(both))))
    ranked = sorted(weight, key=lambda n: -weight[n])
    named = ranked[:TOP_CLUSTERS] if len(ranked) > TOP_CLUSTERS + 1 else ranked
    import matplotlib
    import matplotlib.pyplot as plt

    # the tab10 colormap's colours, as a list (its ListedColormap types them as any array)
    colours = dict(zip(named, matplotlib.color_sequences["tab10"], strict=False))
    colours[OTHER] = (0.6, 0.6, 0.6)
    fig, axes = _figure(len(panels), 2, 6.0, 2.8)
    for row, (title, s) in enumerate(panels):
        for ax, table, what in zip(axes[row], (s.buffer, s.sampled),
                                   ("buffer", "sampled batches"), strict=True):
            defined = ~np.isnan(table).all(axis=1)
            values = np.nan_to_num(table[defined])
            keys = [n for n in named if n in s.clusters]
            layers = [values[:, s.clusters.index(n)] for n in keys]
            rest = [j for j, n in enumerate(s.clusters) if n not in named]
            if rest:
                keys.append(OTHER)
                layers.append(values[:, rest].sum(axis=1))
            ax.stackplot(s.steps[defined], *layers, labels=keys,
                         colors=[colours[k] for k in keys], linewidth=0)
            ax.set_title(f"{title}\nshare of the {what}", fontsize="small")
            ax.set_xlabel("environment steps")
            ax.xaxis.set_major_formatter(steps_formatter())
            ax.set_ylim(0, 1)
            ax.grid(alpha=0.3)
    labels = [*named, OTHER] if len(ranked) > len(named) else named
    handles = [plt.Rectangle((0, 0), 1, 1, color=colours[k]) for k in labels]
    axes[0, -1].legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                       fontsize="small", title="cluster")
    return _save(fig, out)
