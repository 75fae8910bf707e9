"""Summary folders: what they hold, that they score exactly as their runs, and their sizes."""

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import yaml

from xaer import commands as cli
from xaer.analysis import scoring, table
from xaer.analysis.results import (
    load_result,
    load_results,
    load_run,
    load_summary,
)
from xaer.analysis.scoring import (
    best_mean,
    best_region,
    bin_stats,
    pooled_region_stats,
    region_stats,
    result_region_stats,
    score_runs,
)
from xaer.analysis.summary import cluster_shares, read_cluster_shares, summarize
from xaer.commands import score as score_command
from xaer.training.config import TrainConfig
from xaer.training.runs import find_results

TASK = "xaer/GridDrive-Medium-v0"


def write_run(folder: Path, steps, returns, total, variant="how+why", seed=0, clusters=None,
              complete=True, **fields):
    """A run folder as training writes it: config, episodes, status and (optionally) clusters."""
    folder.mkdir(parents=True)
    config = {"env_id": TASK, "algo": "dqn", "variant": variant,
              "seed": seed, "total_steps": total, **fields}
    (folder / "config.yaml").write_text(yaml.safe_dump(config))
    lines = ["step,return,length,moving_forward"]
    lines += [f"{s},{r:.7g},5,3" for s, r in zip(steps, returns, strict=True)]
    (folder / "episodes.csv").write_text("\n".join(lines) + "\n")
    done = total if complete else int(steps[-1])
    (folder / "status.json").write_text(json.dumps(
        {"steps_done": done, "total_steps": total, "complete": complete}))
    if clusters is not None:
        (folder / "clusters.csv").write_text(clusters)
    return folder


def clusters_csv(steps, names, rng):
    """clusters.csv rows with growing sizes and cumulative sample counts."""
    rows = ["step,cluster,size,priority_mass,p_cluster,samples"]
    drawn = np.zeros(len(names), dtype=np.int64)
    for step in steps:
        sizes = rng.integers(1, 1000, len(names))
        drawn += rng.integers(0, 300, len(names))
        rows += [f"{step},{n},{s},{s / 2:.7g},0.1,{d}" for n, s, d in zip(names, sizes, drawn,
                                                                         strict=True)]
    return "\n".join(rows) + "\n"


def big_run(folder: Path, seed=0, episodes=20_000, total=1_000_000, variant="how+why", **kw):
    rng = np.random.default_rng(seed)
    steps = np.sort(rng.integers(0, total, episodes))
    returns = np.where(rng.random(episodes) < 0.3, -1.0, rng.normal(5 * steps / total, 2.0))
    names = [f"label_{i}" for i in range(15)]
    logged = np.arange(10_000, total + 1, 10_000)
    return write_run(folder, steps, returns, total, variant=variant, seed=seed,
                     clusters=clusters_csv(logged, names, rng), **kw)


def test_summary_folder_holds_compact_files_and_scores_exactly(tmp_path: Path, capsys):
    run = big_run(tmp_path / "runs" / "medium-seed0")
    out = summarize(run, tmp_path / "results")
    assert out == tmp_path / "results" / "medium-seed0"
    assert sorted(p.name for p in out.iterdir()) == [
        "clusters.csv", "config.yaml", "curve.csv", "iterations.csv", "labels.csv",
        "quantiles.csv", "regions.csv", "status.json"]
    assert (out / "config.yaml").read_bytes() == (run / "config.yaml").read_bytes()
    assert (out / "status.json").read_bytes() == (run / "status.json").read_bytes()
    sizes = {p.name: p.stat().st_size for p in out.iterdir()}
    assert max(sizes.values()) < 1_000_000
    # 20,000 episodes and 100 cluster snapshots: ~60 KB, and ~30 KB of 977 iterations
    assert sum(sizes.values()) < 130_000
    assert (run / "episodes.csv").stat().st_size > 10 * sizes["regions.csv"]

    full, summary = load_run(run), load_result(out)
    assert summary.variant == "how+why" and summary.complete and summary.total_steps == 1_000_000
    # the same score to the last bit, from the same function, for run and summary
    assert score_runs([summary]) == score_runs([full])
    assert scoring.score_paper([summary]) == scoring.score_paper([full])
    assert not scoring.score_paper([summary]).approximate
    assert best_mean(result_region_stats(summary)) == best_mean(result_region_stats(full))
    stats = region_stats(full.steps, full.returns, full.total_steps)
    for name in ("episodes", "median", "q25", "q75", "mean", "quantiles"):
        np.testing.assert_array_equal(getattr(summary.regions, name), getattr(stats, name))
    # and so does `xaer score`
    assert score_command.main([str(run), "--json"]) == 0
    assert score_command.main([str(out), "--json"]) == 0
    a, b = (json.loads(line) for line in capsys.readouterr().out.splitlines())
    assert a.pop("run") != b.pop("run") and a == b
    assert {"median", "q25", "q75", "chunk", "iterations", "approximate", "region_median",
            "best_mean"} <= set(a)


def test_regions_and_curve_files(tmp_path: Path):
    steps = np.array([0, 4, 5, 9, 10, 50, 99, 100])
    returns = np.array([1.0, 3.0, 2.0, 4.0, 7.0, -1.0, 0.5, 0.25])
    out = summarize(write_run(tmp_path / "run", steps, returns, 100), tmp_path / "results")
    regions = (out / "regions.csv").read_text().splitlines()
    assert regions[0] == "region,start_step,end_step,episodes,median,q25,q75,mean"
    assert len(regions) == 21
    assert regions[1] == "0,0,5,2,2.0,1.5,2.5,2.0"   # steps 0 and 4
    assert regions[2] == "1,5,10,2,3.0,2.5,3.5,3.0"  # steps 5 and 9
    assert regions[4] == "3,15,20,0,,,,"             # an empty region: no statistics
    assert regions[20] == "19,95,100,2,0.375,0.3125,0.4375,0.375"  # 99 and the last step
    curve = (out / "curve.csv").read_text().splitlines()
    assert curve[0] == "end_step,median,q25,q75,mean,count" and len(curve) == 101
    assert curve[1] == "1,1.0,1.0,1.0,1.0,1" and curve[5] == "5,3.0,3.0,3.0,3.0,1"
    summary = load_summary(out)
    expected = bin_stats(steps, returns, 100, 100)
    np.testing.assert_array_equal(summary.curve.median, expected.median)
    np.testing.assert_array_equal(summary.curve.episodes, expected.episodes)
    assert not (out / "clusters.csv").exists()  # the run logged no clusters


def test_partial_run_summarizes_and_rescoring_replaces_it(tmp_path: Path):
    run = write_run(tmp_path / "run", np.array([1, 2, 30]), np.array([1.0, 2.0, 0.0]), 1000,
                    complete=False)
    out = summarize(run, tmp_path / "results")
    summary = load_result(out)
    assert not summary.complete and summary.steps_done == 30
    assert score_runs([summary]).median == 1.0
    with open(run / "episodes.csv", "a") as f:
        f.write("990,9.5,5,3\n")
    summarize(run, tmp_path / "results")
    assert score_runs([load_result(out)]).median == 9.5


def test_pooled_summaries_are_exact_in_small_regions_and_close_in_large(tmp_path: Path):
    rng = np.random.default_rng(3)
    for seed in range(3):  # ~50 episodes a region: every episode is kept
        steps = np.sort(rng.integers(0, 10_000, 1000))
        write_run(tmp_path / "small" / f"s{seed}", steps, rng.normal(seed, 1.0, 1000), 10_000,
                  seed=seed)
    for seed in range(3):
        big_run(tmp_path / "big" / f"s{seed}", seed=seed)
    for name in ("small", "big"):
        runs = [load_run(p) for p in find_results(tmp_path / name)]
        for run in runs:
            summarize(run.path, tmp_path / f"{name}-results")
        summaries = [load_result(p) for p in find_results(tmp_path / f"{name}-results")]
        exact, pooled = pooled_region_stats(runs), pooled_region_stats(summaries)
        np.testing.assert_array_equal(pooled.episodes, exact.episodes)
        np.testing.assert_allclose(pooled.mean, exact.mean, rtol=1e-12)
        if name == "small":
            assert score_runs(summaries) == score_runs(runs)
            assert table.results_table(summaries) == table.results_table(runs)
        else:  # 1000 episodes a region, kept at 101 ranks: within a small part of the IQR
            a, b = score_runs(summaries), score_runs(runs)
            assert a.region == b.region
            iqr = b.q75 - b.q25
            assert max(abs(a.median - b.median), abs(a.q25 - b.q25),
                       abs(a.q75 - b.q75)) < 0.02 * iqr


def test_cluster_shares_from_counts():
    steps = np.array([10, 10, 20, 20, 30, 30, 30])
    names = np.array(["a", "b", "a", "b", "a", "b", "c"])
    sizes = np.array([3, 1, 6, 2, 5, 3, 2.0])
    samples = np.array([0, 0, 30, 10, 40, 30, 10.0])
    shares = cluster_shares(steps, names, sizes, samples)
    assert shares.clusters == ("a", "b", "c")
    np.testing.assert_array_equal(shares.steps, [10, 20, 30])
    np.testing.assert_allclose(shares.buffer, [[0.75, 0.25, 0], [0.75, 0.25, 0], [0.5, 0.3, 0.2]])
    # nothing sampled by step 10: undefined; then increases 30:10, then 10:20:10
    assert np.isnan(shares.sampled[0]).all()
    np.testing.assert_allclose(shares.sampled[1:], [[0.75, 0.25, 0], [0.25, 0.5, 0.25]])
    # kept at fewer steps, a share covers everything sampled since the last kept step
    two = cluster_shares(steps, names, sizes, samples, max_steps=2)
    np.testing.assert_array_equal(two.steps, [10, 30])
    np.testing.assert_allclose(two.sampled[1], [0.5, 0.375, 0.125])


def test_summary_cluster_shares_match_the_run_and_are_subsampled(tmp_path: Path):
    run = big_run(tmp_path / "run")  # 100 logged steps of 15 clusters
    out = summarize(run, tmp_path / "results")
    from_run, from_summary = read_cluster_shares(run), read_cluster_shares(out)
    assert from_run is not None and from_summary is not None
    assert from_summary.clusters == from_run.clusters
    np.testing.assert_array_equal(from_summary.steps, from_run.steps)
    np.testing.assert_allclose(from_summary.buffer, from_run.buffer, rtol=1e-3)
    np.testing.assert_allclose(from_summary.sampled, from_run.sampled, rtol=1e-3)
    np.testing.assert_allclose(from_summary.buffer.sum(axis=1), 1.0, rtol=1e-3)
    rng = np.random.default_rng(0)
    long = write_run(tmp_path / "long", np.array([5]), np.array([1.0]), 10**6,
                     clusters=clusters_csv(np.arange(1000, 10**6 + 1, 1000), ["x", "y"], rng))
    shares = read_cluster_shares(summarize(long, tmp_path / "results"))
    assert shares is not None and len(shares.steps) == 100 and shares.steps[-1] == 10**6


def test_config_trains_again_and_cli(tmp_path: Path, capsys):
    run = tmp_path / "runs" / "r"
    write_run(run, np.array([5, 50]), np.array([1.0, 2.0]), 100)
    config = TrainConfig(env_id=TASK, algo="dqn", variant="how+why", seed=3, total_steps=100)
    config.to_yaml(run / "config.yaml")
    assert cli.main(["summarize", str(tmp_path / "runs"), "--out", str(tmp_path / "res")]) == 0
    assert "r ->" in capsys.readouterr().out
    again = TrainConfig.from_yaml(tmp_path / "res" / "r" / "config.yaml")
    assert again == TrainConfig.from_yaml(run / "config.yaml")


def test_errors_name_the_problem(tmp_path: Path):
    (tmp_path / "neither").mkdir()
    (tmp_path / "neither" / "config.yaml").write_text("env_id: x\nalgo: dqn\ntotal_steps: 9\n")
    with pytest.raises(ValueError, match="neither a run folder .* nor a summary folder"):
        load_result(tmp_path / "neither")
    with pytest.raises(ValueError, match="not a run folder"):
        summarize(tmp_path / "neither", tmp_path / "results")
    run = write_run(tmp_path / "runs" / "r", np.array([5]), np.array([1.0]), 100)
    out = summarize(run, tmp_path / "results")
    with pytest.raises(ValueError, match="a summary folder already"):
        summarize(out, tmp_path / "again")
    with pytest.raises(ValueError, match="is a run folder"):
        summarize(run, tmp_path / "runs")  # would overwrite the run itself
    with pytest.raises(ValueError, match="summary of 20 regions"):
        result_region_stats(load_result(out), regions=10)
    with pytest.raises(ValueError, match="is a summary of"):
        load_results([tmp_path / "runs", tmp_path / "results"])  # the seed would count twice
    assert cli.main(["score", str(out), "--regions", "10"]) == 2


def test_score_text_shows_best_mean_beside_a_pinned_median(tmp_path: Path, capsys):
    steps = np.repeat(np.arange(0, 100, 5), 10)  # 10 episodes in each of the 20 regions
    returns = np.tile([-1.0] * 7 + [9.0] * 3, 20)  # most end in a -1 violation
    returns[-3:] = 12.0
    out = summarize(write_run(tmp_path / "run", steps, returns, 100), tmp_path / "res")
    stats = result_region_stats(load_result(out))
    assert best_region(stats).median == -1.0  # pinned: every region's median is -1
    assert asdict(best_mean(stats)) == {"mean": 2.9, "region": 19, "episodes": 10}
    assert score_command.main([str(out)]) == 0
    line = capsys.readouterr().out
    assert "region median -1.00 (-1.00–6.50) (region 1/20)  |  best mean 2.90 (region 20)" in line
    # the paper's score averages each iteration's episodes, so it is not pinned at -1
    assert line.split(": paper score ")[1].startswith("2.02 (2.01–2.04)  chunk 1, 2 iterations")


def test_a_summary_never_lands_outside_out(tmp_path: Path):
    run = write_run(tmp_path / "a" / "run", np.array([10, 500]), np.array([1.0, 2.0]), 1000)
    (run / "sub").mkdir()
    out = tmp_path / "results"
    target = summarize(run / "sub" / "..", out)  # the run folder, named ".." in the path
    assert target == out / "run" and (target / "regions.csv").is_file()
    assert not (tmp_path / "regions.csv").exists()
    (out / "linked").symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    linked = write_run(tmp_path / "b" / "linked", np.array([10]), np.array([1.0]), 1000)
    with pytest.raises(ValueError, match="would not be a folder of"):
        summarize(linked, out)
    assert not (tmp_path / "elsewhere").exists()
