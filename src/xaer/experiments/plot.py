"""Learning curves per task: one line per variant, median return with its IQR band."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from xaer.experiments.results import RunCurve, find_runs, load_run
from xaer.experiments.table import ROW_ORDER, VARIANTS, group_runs


def binned_curve(
    runs: Sequence[RunCurve], bins: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(bin centres, median, q25, q75) of episode returns pooled over runs, per step bin.

    Empty bins are NaN, so a plotted line shows a gap rather than an invented value.
    """
    total = max(r.total_steps for r in runs)
    steps = np.concatenate([r.steps for r in runs])
    returns = np.concatenate([r.returns for r in runs])
    which = np.minimum(steps * bins // total, bins - 1)
    centres = (np.arange(bins) + 0.5) * total / bins
    stats = np.full((3, bins), np.nan)
    for b in np.unique(which):
        stats[:, b] = np.percentile(returns[which == b], [50, 25, 75])
    return centres, stats[0], stats[1], stats[2]


def plot_runs(runs: Sequence[RunCurve], out: str | Path, bins: int = 40) -> Path:
    """Write one panel per task to ``out`` (PNG, SVG or PDF, by suffix)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not runs:
        raise ValueError("no runs to plot")
    groups = group_runs(runs)
    tasks = [t for t in ROW_ORDER if t in groups] + sorted(t for t in groups if t not in ROW_ORDER)
    cols = min(3, len(tasks))
    rows = math.ceil(len(tasks) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.6 * rows), squeeze=False)
    for ax, task in zip(axes.flat, tasks, strict=False):
        variants = [v for v in VARIANTS if v in groups[task]]
        variants += sorted(set(groups[task]) - set(VARIANTS))
        for variant in variants:
            x, median, q25, q75 = binned_curve(groups[task][variant], bins)
            seeds = len(groups[task][variant])
            (line,) = ax.plot(x, median, label=f"{variant} ({seeds} seed{'s' * (seeds > 1)})")
            ax.fill_between(x, q25, q75, color=line.get_color(), alpha=0.2, linewidth=0)
        ax.set_title(task)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("episode return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv: Sequence[str] | None = None, prog: str = "xaer plot") -> int:
    """``xaer plot RUNS_ROOT --out FILE.png``."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__)
    parser.add_argument("root", help="folder holding run folders (searched recursively)")
    parser.add_argument("--out", required=True, help="image file to write (.png, .svg, .pdf)")
    parser.add_argument("--bins", type=int, default=40, help="step bins along the x axis")
    args = parser.parse_args(argv)
    if args.bins < 1:
        parser.error("--bins must be at least 1")
    paths = find_runs(args.root)
    if not paths:
        parser.error(f"no run folders under {args.root}")
    print(plot_runs([load_run(p) for p in paths], args.out, args.bins))
    return 0
