"""Scoring protocol, the results table and the plots, on synthetic run folders."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from xaer import commands as cli
from xaer.analysis import grouping, plot, scoring, table
from xaer.analysis.results import load_run
from xaer.analysis.scoring import score_returns, score_runs
from xaer.commands import plot as plot_command
from xaer.commands import score as score_command
from xaer.commands import table as table_command
from xaer.training.runs import find_runs


def write_run(folder: Path, env_id, algo, variant, seed, steps, returns, total, complete=True):
    folder.mkdir(parents=True)
    config = {"env_id": env_id, "algo": algo, "variant": variant,
              "seed": seed, "total_steps": total}
    (folder / "config.yaml").write_text(yaml.safe_dump(config))
    lines = ["step,return,length,moving_forward"]
    lines += [f"{s},{r},5,3" for s, r in zip(steps, returns, strict=True)]
    (folder / "episodes.csv").write_text("\n".join(lines) + "\n")
    status = {"steps_done": total if complete else int(steps[-1]), "total_steps": total,
              "complete": complete}
    (folder / "status.json").write_text(json.dumps(status))
    return folder


def test_best_region_by_median_with_iqr():
    # 4 regions of 25 steps; region 2 (steps 50..74) has the highest median
    steps = np.array([5, 10, 30, 40, 55, 60, 65, 70, 80, 99, 100])
    returns = np.array([1, 2, 3, 3, 7, 9, 8, 10, 4, 4, 6.0])
    score = score_returns(steps, returns, total_steps=100, regions=4)
    assert score.region == 2
    assert score.median == 8.5
    assert (score.q25, score.q75) == (7.75, 9.25)
    assert score.episodes == 4
    assert str(score) == "8.50 (7.75–9.25)"


def test_last_step_belongs_to_last_region_and_median_beats_mean():
    steps = np.array([0, 1, 2, 99, 100])
    returns = np.array([0, 0, 100.0, 1, 1])  # region 0 mean 33 but median 0
    score = score_returns(steps, returns, total_steps=100, regions=20)
    assert score.region == 19 and score.median == 1.0


def test_bad_input():
    with pytest.raises(ValueError, match="no finished episodes"):
        score_returns(np.array([]), np.array([]), 10)
    with pytest.raises(ValueError, match="equal-length"):
        score_returns(np.array([1, 2]), np.array([1.0]), 10)
    with pytest.raises(ValueError, match="total_steps"):
        score_returns(np.array([1]), np.array([1.0]), 0)


def _grid(root: Path, scale: int = 1):
    """Two seeds of two variants that learn linearly, and a sparse run of two episodes, over
    1000 steps times ``scale`` (100: about 100 training iterations of 1024 steps)."""
    rng = np.random.default_rng(0)
    total = 1000 * scale
    for seed in range(2):
        for variant, level in (("baseline", 2.0), ("how+why", 3.0)):
            steps = np.sort(rng.integers(0, total, 200))
            returns = level * steps / total + rng.normal(0, 0.1, 200)
            write_run(root / f"grid-medium-{variant}-{seed}", "xaer/GridDrive-Medium-v0", "dqn",
                      variant, seed, steps, returns, total)
    write_run(root / "sparse", "xaer/GraphDrive-Hard-Sparse-v0", "sac", "why", 0,
              np.array([10, 900]) * scale, np.array([0.5, 1.5]), total, complete=False)


def test_pooled_seeds_and_table(tmp_path: Path, capsys):
    _grid(tmp_path, scale=100)
    runs = [load_run(p) for p in find_runs(tmp_path)]
    assert len(runs) == 5
    baseline = [r for r in runs if r.variant == "baseline"]
    pooled = score_runs(baseline)
    assert pooled.episodes == sum(int((r.steps >= 95_000).sum()) for r in baseline)
    assert 1.8 < pooled.median < 2.1
    # the paper's score: the last chunk of iterations, its mean returns smoothed over the last
    # 100 episodes (about half the run): near the level reached three quarters of the way
    paper = scoring.score_paper(baseline)
    assert paper.chunk == 19 and 1.3 < paper.median < 1.7 and not paper.approximate
    md = table.results_table(runs)
    lines = md.splitlines()
    assert lines[0].startswith("| task | seeds | steps (ours / paper) | baseline (ours) | "
                               "baseline (paper) |")
    medium = next(line for line in lines if line.startswith("| DQN Grid Medium |"))
    # both budgets: ours (10^5 steps a run) beside the paper's 4·10^7
    assert medium.startswith("| DQN Grid Medium | 2 | 1·10⁵ / 4·10⁷ | ")
    assert "7.99" in medium and "11.62" in medium
    assert medium.count("**") == 2  # the best variant is bold
    assert any(line.startswith("| SAC Graph Hard (sparse) | 1 | 1·10⁵ / 4·10⁷ |")
               for line in lines)
    # the legend: what a cell holds, both budgets, and what the variants are (baseline = PER)
    legend = lines[lines.index("") + 1:]
    assert legend[0].startswith("- ours: the paper's score of our runs, seeds pooled: the "
                                "median, then in brackets the interquartile range (25%–75%)")
    assert any(line.startswith("- paper: the figure of the paper's Table I") for line in legend)
    assert "- steps: each run's budget of environment steps, ours / the paper's (40,000,000 " \
           "a run); scores at different budgets are not comparable" in legend
    assert legend[-3:] == [
        "- baseline: PER (prioritized experience replay, no explanations)",
        "- WHY: XAER, clustered by WHY (one cluster per explanation label)",
        "- HOW+WHY: XAER, clustered by HOW and WHY (two clusters per label)"]
    assert not any(line.startswith("- mean:") for line in legend)  # only with --mean
    assert table_command.main([str(tmp_path)]) == 0
    assert "DQN Grid Medium" in capsys.readouterr().out


def test_task_titles():
    assert grouping.task_title("dqn", "xaer/GridDrive-Easy-v0") == "DQN Grid Easy"
    title = grouping.task_title("td3", "xaer/GraphDrive-Medium-Sparse-v0")
    assert title == "TD3 Graph Medium (sparse)"


def test_score_command(tmp_path: Path, capsys):
    _grid(tmp_path)
    assert score_command.main([str(tmp_path / "sparse"), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    # one iteration ends at step 1 (no episode yet), the next at the end: (0.5 + 1.5) / 2
    assert record["median"] == 1.0 and record["iterations"] == 1
    assert record["region_median"]["median"] == 1.5 and record["complete"] is False
    assert score_command.main([str(tmp_path / "sparse"), "--iteration-steps", "500", "--json"]) == 0
    # ends at 1, 501, 1000: 0.5, then (0.5 + 1.5) / 2 padded to the earlier episode: median 0.75
    assert json.loads(capsys.readouterr().out)["median"] == 0.75
    with pytest.raises(SystemExit):
        score_command.main([str(tmp_path / "sparse"), "--iteration-steps", "0"])
    assert cli.main(["score", str(tmp_path / "empty-nothing")]) == 2
    assert "no such folder" in capsys.readouterr().err


def test_plot_writes_png(tmp_path: Path):
    _grid(tmp_path / "runs")
    out = tmp_path / "curves.png"
    assert plot_command.main([str(tmp_path / "runs"), "--out", str(out), "--bins", "10"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    x, median, q25, q75 = plot.binned_curve([load_run(tmp_path / "runs" / "sparse")], 10)
    assert np.isnan(median[1]) and median[0] == 0.5 and median[9] == 1.5


def _summaries(tmp_path: Path, scale: int = 1) -> tuple[Path, Path]:
    """The grid's run folders and a folder of their summaries."""
    from xaer.analysis.summary import summarize

    _grid(tmp_path / "runs", scale)
    for path in find_runs(tmp_path / "runs"):
        summarize(path, tmp_path / "results")
    return tmp_path / "runs", tmp_path / "results"


def test_score_and_table_accept_summaries(tmp_path: Path, capsys):
    runs, results = _summaries(tmp_path, scale=100)
    assert score_command.main([str(runs)]) == 0
    from_runs = capsys.readouterr().out.replace(str(runs), "ROOT")
    assert score_command.main([str(results)]) == 0
    assert capsys.readouterr().out.replace(str(results), "ROOT") == from_runs
    assert "best mean" in from_runs
    # about 10 episodes a region: pooled seeds from summaries are exact too
    assert table_command.main([str(results)]) == 0
    summary_table = capsys.readouterr().out.replace(str(results), "ROOT")
    assert table_command.main([str(runs)]) == 0
    assert capsys.readouterr().out.replace(str(runs), "ROOT") == summary_table
    assert table_command.main([str(results), "--mean"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| task | seeds | steps (ours / paper) | baseline (ours) | "
                               "baseline (mean) | baseline (paper) | WHY (ours) | WHY (mean) | "
                               "WHY (paper) |")
    medium = next(line for line in lines if line.startswith("| DQN Grid Medium |"))
    baseline = [load_run(p) for p in find_runs(runs) if "baseline" in p.name]
    mean = scoring.best_mean(scoring.pooled_region_stats(baseline))
    assert medium.split(" | ")[4] == f"{mean.mean:.2f}"
    assert any(line.startswith("- mean: the best region mean") for line in lines)


def test_plot_accepts_summaries(tmp_path: Path):
    from xaer.analysis.results import load_result

    runs, results = _summaries(tmp_path)
    out = tmp_path / "from-summaries.png"
    assert plot_command.main([str(results), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    run = load_run(runs / "grid-medium-baseline-0")
    summary = load_result(results / "grid-medium-baseline-0")
    x, median, q25, q75 = plot.binned_curve([summary], 10)  # a summary keeps its own 100 bins
    expected = scoring.bin_stats(run.steps, run.returns, run.total_steps, 100)
    np.testing.assert_array_equal(median, expected.median)
    np.testing.assert_array_equal(q25, expected.q25)
    np.testing.assert_allclose(x, (np.arange(100) + 0.5) * 10)
    # two seeds from summaries: bin quantiles averaged by episode counts
    other = load_result(results / "grid-medium-baseline-1")
    _, pooled, _, _ = plot.binned_curve([summary, other], 10)
    both = np.isfinite(summary.curve.median) & np.isfinite(other.curve.median)
    w = summary.curve.episodes / (summary.curve.episodes + other.curve.episodes)
    np.testing.assert_allclose(pooled[both], (w * summary.curve.median
                                              + (1 - w) * other.curve.median)[both])


def test_mean_curve_pools_episodes_and_spans_seed_means(tmp_path: Path):
    from xaer.analysis.results import load_result

    runs, results = _summaries(tmp_path)
    pair = [load_run(runs / f"grid-medium-how+why-{seed}") for seed in range(2)]
    x, mean, low, high = plot.binned_mean_curve(pair, 10)
    steps = np.concatenate([r.steps for r in pair])
    returns = np.concatenate([r.returns for r in pair])
    in_bin = np.minimum(steps * 10 // 1000, 9) == 3
    assert mean[3] == pytest.approx(returns[in_bin].mean())
    seed_means = [r.returns[np.minimum(r.steps * 10 // 1000, 9) == 3].mean() for r in pair]
    assert (low[3], high[3]) == pytest.approx((min(seed_means), max(seed_means)))
    np.testing.assert_allclose(x, (np.arange(10) + 0.5) * 100)
    # from summaries: the same pooled mean on their 100 bins, exact
    summaries = [load_result(results / f"grid-medium-how+why-{seed}") for seed in range(2)]
    _, from_summaries, _, _ = plot.binned_mean_curve(summaries, 10)
    _, from_runs, _, _ = plot.binned_mean_curve(pair, 100)
    np.testing.assert_allclose(from_summaries, from_runs, equal_nan=True)
    # a sparse run: empty bins are gaps, not zeros
    _, sparse, lo, _ = plot.binned_mean_curve([load_run(runs / "sparse")], 10)
    assert sparse[0] == 0.5 and np.isnan(sparse[1]) and np.isnan(lo[1]) and sparse[9] == 1.5
    out = tmp_path / "means.png"
    assert plot_command.main([str(results), "--mean", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit):
        plot_command.main([str(results), "--mean", "--clusters", "--out", str(out)])
    with pytest.raises(ValueError, match="measure must be one of"):
        plot.plot_runs(pair, out, measure="mode")


def test_cluster_share_plot(tmp_path: Path):
    runs, results = _summaries(tmp_path)
    clusters = ["step,cluster,size,priority_mass,p_cluster,samples"]
    for k, step in enumerate(range(100, 1001, 100)):
        for i, name in enumerate(["moving_forward", "ticket", "stop", *"abcdefgh"]):
            clusters.append(f"{step},{name},{10 * (i + 1)},1.0,0.1,{k * (12 - i)}")
    for seed in range(2):
        path = runs / f"grid-medium-how+why-{seed}" / "clusters.csv"
        path.write_text("\n".join(clusters) + "\n")
    from xaer.analysis.summary import summarize

    for seed in range(2):
        summarize(runs / f"grid-medium-how+why-{seed}", results)
    for root in (runs, results):
        out = tmp_path / f"shares-{root.name}.png"
        assert plot_command.main([str(root), "--clusters", "--out", str(out)]) == 0
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    shares = plot.mean_shares([s for s in (
        plot.read_cluster_shares(runs / f"grid-medium-how+why-{seed}") for seed in range(2)) if s])
    np.testing.assert_allclose(shares.buffer.sum(axis=1), 1.0)
    with pytest.raises(ValueError, match="no cluster statistics"):
        plot.plot_cluster_shares([load_run(runs / "sparse")], tmp_path / "none.png")
    with pytest.raises(SystemExit):
        plot_command.main([str(runs), "--clusters", "--bins", "5",
                           "--out", str(tmp_path / "x.png")])


def test_table1_has_every_row_and_variant_of_the_paper(tmp_path: Path, capsys):
    _grid(tmp_path, scale=100)
    runs = [load_run(p) for p in find_runs(tmp_path)]
    md = table.table1(runs)
    lines = md.splitlines()
    assert lines[0] == ("| task | steps (ours / paper) | baseline (ours) | baseline (paper) "
                        "| HOW (ours) | HOW (paper) | WHY (ours) | WHY (paper) | HOW+WHY (ours) "
                        "| HOW+WHY (paper) | HOW+WHY sans simp. (ours) | "
                        "HOW+WHY sans simp. (paper) |")
    rows = {line.split(" | ")[0][2:]: line.split(" | ")[2:] for line in lines[2:]
            if line.startswith("| ")}
    assert list(rows) == list(grouping.ROW_ORDER)  # all 15 rows, in the paper's order
    budgets = {line.split(" | ")[0][2:]: line.split(" | ")[1] for line in lines[2:]
               if line.startswith("| ")}
    assert budgets["DQN Grid Medium"] == "1·10⁵ / 4·10⁷"
    assert budgets["DQN Grid Easy"] == "— / 4·10⁷"  # no runs of ours, the paper's budget
    legend = lines[lines.index("") + 1:]
    assert legend[0].endswith("; then the number of seeds; the best of a row in bold")
    assert "- baseline: PER (prioritized experience replay, no explanations)" in legend
    assert legend[-1].startswith("- HOW+WHY sans simp.: ")
    medium = rows["DQN Grid Medium"]
    assert medium[0].endswith(", 2 seeds") and not medium[0].startswith("**")
    assert medium[6].startswith("**") and medium[6].endswith(", 2 seeds**")  # ours: best
    assert medium[1] == "7.99" and medium[7] == "**11.62**"  # the paper's best is bold too
    assert medium[2] == "—" and rows["DQN Grid Easy"][0] == "—"
    assert rows["SAC Graph Hard (sparse)"][4].endswith(", 1 seed**")
    with_stats = table.table1(runs, with_stats=True, reps=100)
    line = next(x for x in with_stats.splitlines() if x.startswith("| DQN Grid Medium |"))
    assert "; IQM " in line and ", P 1.00 (p 0.333)" in line  # 2 against 2 seeds
    assert table_command.main([str(tmp_path), "--table1"]) == 0
    assert "| TD3 Graph Hard | — / 4·10⁷ | — | -0.01 |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        table_command.main([str(tmp_path), "--table1", "--labels"])


def test_table_goes_into_its_block_of_a_markdown_file(tmp_path: Path, capsys):
    _grid(tmp_path / "runs")
    doc = tmp_path / "doc.md"
    begin, end = table.block_markers("table1")
    doc.write_text(f"# Study\n\nbefore\n{begin}\nan old table\n{end}\nafter\n")
    argv = [str(tmp_path / "runs"), "--table1", "--into", str(doc), "--block", "table1"]
    assert table_command.main(argv) == 0
    printed = capsys.readouterr().out.strip()
    text = doc.read_text()
    assert text == f"# Study\n\nbefore\n{begin}\n{printed}\n{end}\nafter\n"
    assert table_command.main(argv) == 0 and doc.read_text() == text  # again: the same file
    for broken in ("no markers\n", f"{end}\n{begin}\n", f"{begin}\n{begin}\n{end}\n"):
        doc.write_text(broken)
        with pytest.raises(SystemExit):
            table_command.main(argv)
        assert "must hold the lines" in capsys.readouterr().err
        assert doc.read_text() == broken  # left as it was
    with pytest.raises(SystemExit):
        table_command.main([str(tmp_path / "runs"), "--into", str(doc)])  # no --block


def test_incomplete_runs_are_listed_and_can_be_left_out(tmp_path: Path, capsys):
    _grid(tmp_path)
    assert table_command.main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Incomplete runs, included above (--complete-only leaves them out):" in out
    assert f"- {tmp_path / 'sparse'}: incomplete: 900/1,000 steps" in out
    assert table_command.main([str(tmp_path), "--complete-only"]) == 0
    out = capsys.readouterr().out
    assert "SAC Graph Hard (sparse)" not in out and "Incomplete" not in out


@pytest.mark.parametrize(("edit", "message"), [
    (lambda f: (f / "episodes.csv").write_text("step,return,length\n10,nan,5\n"),
     r"episodes.csv, row 2: step, return and length must be finite numbers"),
    (lambda f: (f / "status.json").write_text("[1, 2]"),
     r"status.json is malformed: it needs a non-negative integer steps_done"),
    (lambda f: (f / "status.json").write_text("{"), r"status.json is not valid JSON"),
    (lambda f: (f / "config.yaml").write_text(
        (f / "config.yaml").read_text().replace("total_steps: 1000", "total_steps: 1e400")),
     r"total_steps must be a positive whole number, got '1e400'"),
])
def test_bad_numbers_are_clear_errors(tmp_path: Path, capsys, edit, message):
    _grid(tmp_path)
    edit(tmp_path / "grid-medium-baseline-0")
    for command in (["table"], ["score"], ["plot", "--out", str(tmp_path / "p.png")]):
        args = [*command[:1], str(tmp_path / "grid-medium-baseline-0"), *command[1:]]
        assert cli.main(args) == 2
        err = capsys.readouterr().err
        assert re.search(message, err), err


def test_bad_numbers_in_a_summary(tmp_path: Path, capsys):
    from xaer.analysis.summary import summarize

    _grid(tmp_path / "runs")
    summary = summarize(tmp_path / "runs" / "grid-medium-baseline-0", tmp_path / "results")
    text = (summary / "regions.csv").read_text().splitlines()
    cells_ = text[5].split(",")
    cells_[7] = "nan"  # a region with episodes gets a NaN mean
    (summary / "regions.csv").write_text("\n".join(text[:5] + [",".join(cells_)] + text[6:]) + "\n")
    assert cli.main(["table", str(summary)]) == 2
    assert "regions.csv, row 6: mean must be finite where episodes ended" in \
        capsys.readouterr().err


# -- the paper's own statistic -----------------------------------------------------------------


def _authors_chunks(values, max_plot_size=20):
    """The authors' plotting loop, restated: one iterator shared by every plot point, each
    taking values until it holds data_per_plotpoint + 1 of them."""
    length = len(values)
    if length > max_plot_size:
        plot_size, per_point = max_plot_size, length // max_plot_size
    else:
        plot_size, per_point = length, 1
    it = iter(values)
    chunks = []
    for _ in range(plot_size):
        taken = []
        for value in it:
            taken.append(value)
            if len(taken) > per_point:
                break
        if taken:
            chunks.append(taken)
    return chunks


@pytest.mark.parametrize("n", [1, 2, 3, 19, 20, 21, 40, 41, 45, 99, 100, 977, 4883])
def test_paper_chunks_cut_as_the_authors_loop_does(n):
    values = np.arange(n, dtype=np.float64)
    ours = scoring.paper_chunks(values)
    theirs = _authors_chunks(list(values))
    assert [c.tolist() for c in ours] == theirs
    assert len(ours) <= 20 and np.concatenate(ours).tolist() == values.tolist()


def test_iteration_means_are_padded_to_the_last_100_episodes():
    steps = np.array([1, 2, 3, 4, 5, 6])
    returns = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    # three episodes of smoothing: an iteration of two episodes takes one earlier one too
    curve = scoring.iteration_curve(steps, returns, np.array([0, 2, 4, 6, 8]), smoothing=3)
    assert curve.episodes.tolist() == [0, 2, 2, 2, 0]
    np.testing.assert_allclose(curve.reward_mean, [np.nan, 1.5, 3.0, 5.0, 5.0], equal_nan=True)
    # an iteration with more episodes than the smoothing takes all of its own, no more
    curve = scoring.iteration_curve(steps, returns, np.array([3, 6]), smoothing=2)
    np.testing.assert_allclose(curve.reward_mean, [2.0, 5.0])
    with pytest.raises(ValueError, match="in the order the episodes ended"):
        scoring.iteration_curve(np.array([2, 1]), np.array([0.0, 1.0]), np.array([2]))


def test_iterations_start_at_the_first_gradient_step():
    assert scoring.first_iteration_end(16_384, 64) == 16_384
    assert scoring.first_iteration_end(16_385, 64) == 16_448
    assert scoring.first_iteration_end(16_384, 1) == 16_384
    assert scoring.first_iteration_end(0, 64) == 64
    ends = scoring.iteration_ends(5_000_000, 16_384)
    assert ends[0] == 16_384 and np.all(np.diff(ends)[:-1] == 1024) and ends[-1] == 5_000_000
    assert len(ends) == 4868
    assert scoring.iteration_ends(100, 16_384).tolist() == [100]
    with pytest.raises(ValueError, match="must be positive"):
        scoring.iteration_ends(100, 10, iteration_steps=0)


def test_paper_score_of_integer_returns_need_not_be_an_integer():
    """Sparse tasks return whole numbers; their iteration means, and the paper's score, are
    fractions (the paper reports -0.09 and 2.65 on them)."""
    rng = np.random.default_rng(1)
    steps = np.sort(rng.integers(0, 200_000, 3000))
    returns = rng.integers(-1, 3, 3000).astype(np.float64)
    curve = scoring.iteration_curve(steps, returns, scoring.iteration_ends(200_000, 1024))
    score = scoring.paper_score([curve])
    assert score.median != round(score.median)
    values = curve.reward_mean[np.isfinite(curve.reward_mean)]
    chunk = scoring.paper_chunks(values)[score.chunk]
    assert (score.q25, score.median, score.q75) == tuple(np.quantile(chunk, [0.25, 0.5, 0.75]))
    assert score.iterations == len(chunk) == len(values) // 20 + 1


def test_the_best_chunk_is_chosen_by_medians_rounded_as_printed():
    """Two chunks whose medians differ only past the second decimal: the first wins, as
    the authors' code takes the argmax of the rounded medians."""
    first, second = np.full(3, 1.001), np.full(3, 1.004)
    values = np.concatenate([first, second, np.zeros(3 * 18)])  # 60 values: 20 chunks of 3
    curve = scoring.IterationCurve(np.arange(1, 61), np.ones(60, dtype=np.int64), values)
    score = scoring.paper_score([curve])
    assert score.chunk == 0 and score.median == 1.001 and str(score) == "1.00 (1.00–1.00)"


def test_seeds_pool_chunk_by_chunk():
    a = scoring.IterationCurve(np.arange(1, 41), np.ones(40, np.int64), np.arange(40.0))
    b = scoring.IterationCurve(np.arange(1, 41), np.ones(40, np.int64), np.arange(40.0) + 100)
    pooled = scoring.paper_score([a, b])
    # 40 iterations: 13 chunks of 3, then iteration 39 alone; pooled: 39 and 139
    assert pooled.chunk == 13 and pooled.iterations == 2 and pooled.median == 89.0
    assert scoring.paper_score([a]).median == 39.0


def test_an_older_summary_is_scored_from_its_curve_and_marked(tmp_path: Path, capsys):
    from xaer.analysis.results import load_result

    runs, results = _summaries(tmp_path, scale=100)
    exact = load_result(results / "grid-medium-how+why-0")
    (results / "grid-medium-how+why-0" / "iterations.csv").unlink()
    older = load_result(results / "grid-medium-how+why-0")
    assert older.iterations is None
    approx = scoring.score_paper([older])
    truth = scoring.score_paper([exact])
    assert approx.approximate and str(approx).startswith("≈") and not truth.approximate
    assert approx.median == pytest.approx(truth.median, abs=0.1)  # a smooth curve
    assert table_command.main([str(results)]) == 0
    out = capsys.readouterr().out
    assert "≈" in out and "made before iteration curves were kept" in out


def test_a_malformed_iteration_curve_is_named(tmp_path: Path):
    from xaer.analysis.results import load_result

    _, results = _summaries(tmp_path)
    path = results / "sparse" / "iterations.csv"
    for text, problem in (("end_step,episodes,reward_mean\n0,1,1.0\n", "end_step must be"),
                          ("end_step,episodes,reward_mean\n5,1,1.0\n5,1,1.0\n", "must increase"),
                          ("end_step,episodes,reward_mean\n5,-1,1.0\n", "non-negative count"),
                          ("end_step,episodes,reward_mean\n5,1,\n", "finite once an episode"),
                          ("end_step,episodes\n5,1\n", "missing columns")):
        path.write_text(text)
        with pytest.raises(ValueError, match=problem):
            load_result(results / "sparse")
