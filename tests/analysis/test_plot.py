"""What curves.png says about itself: the band named in every legend, steps in engineering
notation on the x axis (100k, 1M rather than 100000)."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from xaer.analysis import plot
from xaer.analysis.results import load_run
from xaer.training.runs import find_runs

TOTAL = 2_000_000


def _run(folder: Path, variant: str, seed: int) -> None:
    folder.mkdir(parents=True)
    config = {"env_id": "xaer/GridDrive-Medium-v0", "algo": "dqn", "variant": variant,
              "seed": seed, "total_steps": TOTAL}
    (folder / "config.yaml").write_text(yaml.safe_dump(config))
    steps = np.linspace(1_000, TOTAL, 200).astype(int)
    returns = steps / TOTAL + 0.1 * seed + np.sin(steps / 1e5)
    lines = ["step,return,length,moving_forward"]
    lines += [f"{s},{r},5,3" for s, r in zip(steps, returns, strict=True)]
    (folder / "episodes.csv").write_text("\n".join(lines) + "\n")
    (folder / "status.json").write_text(json.dumps(
        {"steps_done": TOTAL, "total_steps": TOTAL, "complete": True}))


@pytest.fixture
def runs(tmp_path: Path) -> list:
    for variant in ("baseline", "how+why"):
        for seed in range(2):
            _run(tmp_path / f"grid-{variant}-{seed}", variant, seed)
    return [load_run(p) for p in find_runs(tmp_path)]


def test_steps_formatter_is_engineering_notation():
    formatter = plot.steps_formatter()
    assert [formatter(x) for x in (0, 50, 1_000, 100_000, 500_000, 1e6, 2.5e6, 4e7)] == [
        "0", "50", "1k", "100k", "500k", "1M", "2.5M", "40M"]


@pytest.mark.parametrize("measure", plot.CURVE_MEASURES)
def test_curves_name_their_band_and_format_steps(runs, tmp_path: Path, monkeypatch, measure):
    figures = []
    save = plot._save

    def keep(fig, out):
        figures.append(fig)
        ax = fig.axes[0]
        fig.canvas.draw()  # tick labels exist once drawn
        figures.append([t.get_text() for t in ax.get_xticklabels()])
        return save(fig, out)

    monkeypatch.setattr(plot, "_save", keep)
    out = plot.plot_runs(runs, tmp_path / "curves.png", bins=20, measure=measure)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fig, ticks = figures
    ax = fig.axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend[-1] == plot.BAND_LABELS[measure]
    assert {"median": "IQR", "mean": "min–max of seed means"}[measure] in legend[-1]
    assert sum("seeds)" in t for t in legend) == 2  # the two variants, then the band
    assert ax.xaxis.get_major_formatter()(100_000) == "100k"
    shown = [t.replace("\N{MINUS SIGN}", "-") for t in ticks if t]
    assert "1M" in shown and all(len(t) <= 5 for t in shown), shown
    assert not any("00000" in t for t in shown)
