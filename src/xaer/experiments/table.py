"""The paper's Table I layout: tasks × variants, our scores beside the paper's."""

from __future__ import annotations

import argparse
from collections import defaultdict
from collections.abc import Sequence

from xaer.experiments.results import RunCurve, find_runs, load_run
from xaer.experiments.scoring import REGIONS, Score, score_runs

VARIANTS = ("baseline", "how", "why", "how+why", "how+why-sans-simplicity")
VARIANT_TITLES = ("baseline", "HOW", "WHY", "HOW+WHY", "HOW+WHY sans simp.")

# Table I of the paper: median of the best region per (task, variant).
PAPER_TABLE: dict[str, tuple[float, float, float, float, float]] = {
    "DQN Grid Easy": (17.13, 14.84, 13.68, 14.70, 14.88),
    "DQN Grid Medium": (7.99, 7.59, 8.06, 11.62, 9.21),
    "DQN Grid Hard": (1.99, 1.97, 1.75, 3.14, 0.95),
    "TD3 Graph Easy": (75.48, 0.0, 88.75, 103.72, 84.23),
    "TD3 Graph Medium": (75.48, 41.31, 64.8, 78.34, 69.36),
    "TD3 Graph Hard": (-0.01, -0.01, 20.65, 14.54, 10.31),
    "TD3 Graph Easy (sparse)": (2.65, -0.04, 2.61, 2.55, 2.47),
    "TD3 Graph Medium (sparse)": (0.34, -0.04, 2.54, 2.75, 1.84),
    "TD3 Graph Hard (sparse)": (-0.03, -0.04, -0.04, -0.05, -0.05),
    "SAC Graph Easy": (65.9, 79.46, 138.81, 141.11, 116.39),
    "SAC Graph Medium": (65.78, 76.61, 112.16, 111.4, 97.81),
    "SAC Graph Hard": (26.85, 22.92, 32.14, 32.58, 17.85),
    "SAC Graph Easy (sparse)": (3.57, 3.07, 4.82, 4.83, 2.01),
    "SAC Graph Medium (sparse)": (2.61, 2.66, 2.64, 2.47, 2.31),
    "SAC Graph Hard (sparse)": (1.15, 1.53, 1.11, -0.09, 0.81),
}
ROW_ORDER = tuple(PAPER_TABLE)


def task_title(algo: str, env_id: str) -> str:
    """The paper's row name of an (algo, env id) pair, e.g. 'DQN Grid Medium'."""
    name = env_id.split("/")[-1].rsplit("-v", 1)[0]
    family, _, rest = name.partition("-")
    short = {"GridDrive": "Grid", "GraphDrive": "Graph"}.get(family, family)
    sparse = rest.endswith("-Sparse")
    level = rest.removesuffix("-Sparse")
    title = f"{algo.upper()} {short} {level}".strip()
    return f"{title} (sparse)" if sparse else title


def group_runs(runs: Sequence[RunCurve]) -> dict[str, dict[str, list[RunCurve]]]:
    """Runs by task title, then by variant."""
    groups: dict[str, dict[str, list[RunCurve]]] = defaultdict(lambda: defaultdict(list))
    for run in runs:
        groups[task_title(run.algo, run.env_id)][run.variant].append(run)
    return groups


def results_table(runs: Sequence[RunCurve], regions: int = REGIONS) -> str:
    """Markdown table: one row per task, for each variant ours (pooled over seeds) | paper."""
    groups = group_runs(runs)
    order = [t for t in ROW_ORDER if t in groups] + sorted(t for t in groups if t not in ROW_ORDER)
    variants = [v for v in VARIANTS if any(v in groups[t] for t in order)]
    variants += sorted({v for t in order for v in groups[t]} - set(VARIANTS))
    titles = [VARIANT_TITLES[VARIANTS.index(v)] if v in VARIANTS else v for v in variants]
    head = "| task | seeds | " + " | ".join(f"{t} (ours) | {t} (paper)" for t in titles) + " |"
    rule = "|---|---|" + "---|---|" * len(variants)
    lines = [head, rule]
    for task in order:
        seeds = sorted({r.seed for rs in groups[task].values() for r in rs})
        cells = []
        scores: dict[str, Score] = {
            v: score_runs(groups[task][v], regions) for v in variants if v in groups[task]
        }
        best = max(scores.values(), key=lambda s: s.median).median if scores else None
        for v in variants:
            if v in scores:
                text = str(scores[v])
                cells.append(f"**{text}**" if scores[v].median == best else text)
            else:
                cells.append("—")
            paper = PAPER_TABLE.get(task)
            cells.append(f"{paper[VARIANTS.index(v)]:.2f}" if paper and v in VARIANTS else "—")
        lines.append(f"| {task} | {len(seeds)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None, prog: str = "xaer table") -> int:
    """``xaer table RUNS_ROOT``: print the Table I layout for every run under the folder."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__)
    parser.add_argument("root", help="folder holding run folders (searched recursively)")
    parser.add_argument("--regions", type=int, default=REGIONS)
    parser.add_argument("--out", help="also write the markdown table to this file")
    args = parser.parse_args(argv)
    paths = find_runs(args.root)
    if not paths:
        parser.error(f"no run folders under {args.root}")
    table = results_table([load_run(p) for p in paths], args.regions)
    print(table)
    if args.out:
        with open(args.out, "w") as f:
            f.write(table + "\n")
    return 0
