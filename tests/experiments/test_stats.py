"""IQM and probability of improvement with bootstrap CIs (rliable), cells and arms."""

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
import yaml

from xaer import cli
from xaer.experiments import stats
from xaer.experiments.results import load_results
from xaer.experiments.scoring import score_runs
from xaer.experiments.summary import summarize

TASK = "xaer/GridDrive-Medium-v0"
REPS = 300  # enough for the properties tested; the command's default is 2000


def write_run(folder: Path, variant, seed, level, total=1000, **fields):
    """A run whose every episode returns about ``level`` (plus a little seeded noise)."""
    folder.mkdir(parents=True)
    config = {"env_id": TASK, "algo": "dqn", "variant": variant,
              "seed": seed, "total_steps": total, "xi": None, "num_envs": 64, **fields}
    (folder / "config.yaml").write_text(yaml.safe_dump(config))
    rng = np.random.default_rng([seed, int(level * 1000) + 10**6])  # same seed and level: same data
    steps = np.sort(rng.integers(0, total, 200))
    returns = level + rng.normal(0, 0.01, 200)
    lines = ["step,return,length"] + [f"{s},{r:.7g},5" for s, r in zip(steps, returns,
                                                                        strict=True)]
    (folder / "episodes.csv").write_text("\n".join(lines) + "\n")
    (folder / "status.json").write_text(json.dumps(
        {"steps_done": total, "total_steps": total, "complete": True}))
    return folder


def study(root: Path, levels: dict[str, list[float]], **fields) -> Path:
    for variant, per_seed in levels.items():
        for seed, level in enumerate(per_seed):
            write_run(root / f"{variant}-{seed}", variant, seed, level, **fields)
    return root


def test_iqm_is_the_25_percent_trimmed_mean_with_a_ci_around_it():
    x = np.array([3.0, -1.0, 10.0, 2.5, 4.0, 7.0, 0.0, 100.0])
    interval = stats.iqm_interval(x, reps=REPS)
    assert interval.estimate == pytest.approx(scipy.stats.trim_mean(x, 0.25))
    assert interval.low <= interval.estimate <= interval.high
    assert interval.high < 100  # the outlier is trimmed from the estimate
    # a fixed bootstrap seed: the same figures every call, and the caller's RNG untouched
    np.random.seed(123)  # noqa: NPY002 - the legacy global generator rliable draws from
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    assert stats.iqm_interval(x, reps=REPS) == interval
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002
    assert str(interval) == f"4.12 [{interval.low:.2f}, {interval.high:.2f}]"  # (2.5+3+4+7)/4


def test_probability_of_improvement():
    baseline = np.array([1.0, 2.0, 3.0])
    assert stats.improvement_interval(baseline + 10, baseline, reps=REPS) == \
        stats.Interval(1.0, 1.0, 1.0)
    same = stats.improvement_interval(baseline, baseline, reps=REPS)
    assert same.estimate == 0.5 and same.low <= 0.5 <= same.high
    assert stats.improvement_interval(baseline, baseline + 10, reps=REPS).estimate == 0.0
    # ties count half: P = (#x>y + #x=y / 2) / (n_x n_y)
    x, y = np.array([1.0, 2.0, 4.0]), np.array([2.0, 3.0])
    mixed = stats.improvement_interval(x, y, reps=REPS)
    assert mixed.estimate == pytest.approx((0.5 + 2) / 6)
    assert mixed.low <= mixed.estimate <= mixed.high


def test_study_table_compares_with_the_baseline(tmp_path: Path):
    study(tmp_path, {"baseline": [1.0, 2.0, 3.0], "how+why": [5.0, 6.0, 7.0],
                     "why": [1.0, 2.0, 3.0]})
    runs = load_results([tmp_path])
    cells = stats.study_stats(runs, reps=REPS)
    by = {c.variant: c for c in cells}
    assert [c.variant for c in cells] == ["baseline", "why", "how+why"]
    assert by["baseline"].improvement is None and by["baseline"].seeds == 3
    assert by["how+why"].improvement == stats.Interval(1.0, 1.0, 1.0)
    assert by["why"].improvement.estimate == 0.5  # the very same per-seed scores
    assert by["how+why"].iqm.estimate == pytest.approx(6.0, abs=0.01)
    # the pooled paper score is the table's
    assert by["how+why"].score == score_runs([r for r in runs if r.variant == "how+why"])
    md = stats.stats_table(cells)
    lines = md.splitlines()
    assert lines[0] == ("| task | variant | seeds | paper score | IQM [95% CI] | "
                        "P(> baseline) [95% CI] |")
    assert lines[2].startswith("| DQN Grid Medium | baseline | 3 | ") and lines[2].endswith("— |")
    assert lines[4].endswith("| 1.00 [1.00, 1.00] |")
    # with the mean measure, three more columns
    with_mean = stats.stats_table(stats.study_stats(runs, reps=REPS, mean=True))
    assert "best mean | IQM of means [95% CI] | P(> baseline) by mean [95% CI] |" in with_mean
    assert with_mean.splitlines()[4].endswith("| 1.00 [1.00, 1.00] |")


def test_other_baseline_variant_and_missing_baseline(tmp_path: Path):
    study(tmp_path, {"how": [1.0, 2.0], "how+why": [5.0, 6.0]})
    runs = load_results([tmp_path])
    with pytest.raises(ValueError, match="no runs of the baseline variant 'baseline'"):
        stats.study_stats(runs, reps=REPS)
    cells = stats.study_stats(runs, baseline_variant="how", reps=REPS)
    assert cells[1].variant == "how+why" and cells[1].improvement.estimate == 1.0
    assert "P(> how)" in stats.stats_table(cells, "how")


def test_arms_from_several_roots_are_told_apart(tmp_path: Path, capsys):
    study(tmp_path / "main", {"baseline": [1.0, 2.0, 3.0], "how+why": [-2.0, -1.0, 0.5]})
    study(tmp_path / "xi100", {"how+why": [5.0, 6.0, 7.0]}, xi=100)
    runs = load_results([tmp_path / "main", tmp_path / "xi100"])
    cells = stats.study_stats(runs, reps=REPS)
    # (xi unset resolves to the algorithm's default, 1)
    assert [c.title for c in cells] == ["baseline", "how+why [xi=1]", "how+why [xi=100]"]
    assert cells[1].improvement.estimate == 0.0 and cells[2].improvement.estimate == 1.0
    # naming the fields instead: every run is labelled by them
    named = stats.study_stats(runs, label_by="xi,num_envs", reps=REPS)
    assert [c.title for c in named] == ["baseline [xi=1, num_envs=64]",
                                       "how+why [xi=1, num_envs=64]",
                                       "how+why [xi=100, num_envs=64]"]
    with pytest.raises(ValueError, match="no config field named \\['nonsense'\\]"):
        stats.study_stats(runs, label_by="nonsense", reps=REPS)
    # through the command line, from summaries of the same runs
    for run in runs:
        summarize(run.path, tmp_path / "results" / run.path.parent.name)
    assert cli.main(["table", str(tmp_path / "results"), "--stats", "--reps", "200"]) == 0
    out = capsys.readouterr().out
    assert "| DQN Grid Medium | how+why [xi=100] | 3 |" in out and "1.00 [1.00, 1.00]" in out
    with pytest.raises(SystemExit):
        cli.main(["table", str(tmp_path / "results"), "--reps", "200"])
    assert "--baseline-variant and --reps go with --stats" in capsys.readouterr().err
    assert cli.main(["table", str(tmp_path / "results"), "--stats",
                     "--baseline-variant", "nope"]) == 2
    assert "no runs of the baseline variant 'nope'" in capsys.readouterr().err


def test_each_arm_meets_the_baseline_arm_it_agrees_with(tmp_path: Path):
    study(tmp_path / "a", {"baseline": [1.0, 2.0], "how+why": [3.0, 4.0]}, num_envs=64)
    study(tmp_path / "b", {"baseline": [10.0, 11.0], "how+why": [8.0, 9.0]}, num_envs=1)
    cells = stats.study_stats(load_results([tmp_path / "a", tmp_path / "b"]), reps=REPS)
    by = {c.title: c for c in cells}
    assert set(by) == {"baseline [num_envs=1]", "baseline [num_envs=64]",
                       "how+why [num_envs=1]", "how+why [num_envs=64]"}
    # each how+why arm beats its own baseline arm (64) or loses to it (1), never the other one
    assert by["how+why [num_envs=64]"].improvement.estimate == 1.0
    assert by["how+why [num_envs=1]"].improvement.estimate == 0.0


def test_a_run_without_episodes_is_named(tmp_path: Path):
    study(tmp_path, {"baseline": [1.0], "how+why": [2.0]})
    (tmp_path / "how+why-0" / "episodes.csv").write_text("step,return,length\n")
    with pytest.raises(ValueError, match="how\\+why-0: no finished episodes"):
        stats.study_stats(load_results([tmp_path]), reps=REPS)


def test_area_under_the_curve_rewards_learning_early(tmp_path: Path, capsys):
    """A late peak wins the paper's score, an early plateau wins the AUC; both from summaries."""
    for seed in range(3):
        steps = np.arange(0, 1000, 2)
        late = np.where(steps >= 900, 10.0, 0.0) + 0.01 * seed
        early = np.full(len(steps), 5.0) + 0.01 * seed
        for variant, returns in (("baseline", late), ("how+why", early)):
            folder = write_run(tmp_path / "runs" / f"{variant}-{seed}", variant, seed, 0.0)
            lines = ["step,return,length"] + [f"{s},{r:.7g},5" for s, r in zip(
                steps, returns, strict=True)]
            (folder / "episodes.csv").write_text("\n".join(lines) + "\n")
            summarize(folder, tmp_path / "results")
    for root in ("runs", "results"):
        cells = stats.study_stats(load_results([tmp_path / root]), reps=REPS, auc=True)
        base, xa = cells
        assert base.auc == pytest.approx(1.01) and xa.auc == pytest.approx(5.01)  # 2/20 at 10
        assert base.auc_iqm.estimate == pytest.approx(1.01)
        assert xa.improvement == stats.Interval(0.0, 0.0, 0.0)  # by the paper's score
        assert xa.auc_improvement == stats.Interval(1.0, 1.0, 1.0)  # by the AUC
        assert base.auc_improvement is None and xa.best_mean is None
    md = stats.stats_table(cells)
    assert md.splitlines()[0].endswith(
        "| AUC | IQM of AUCs [95% CI] | P(> baseline) by AUC [95% CI] |")
    assert md.splitlines()[3].endswith("| 5.01 | 5.01 [5.00, 5.02] | 1.00 [1.00, 1.00] |")
    assert cli.main(["table", str(tmp_path / "results"), "--stats", "--mean", "--auc",
                     "--reps", "50"]) == 0
    head = capsys.readouterr().out.splitlines()[0]
    assert "IQM of means" in head and "IQM of AUCs" in head
    with pytest.raises(SystemExit):
        cli.main(["table", str(tmp_path / "results"), "--auc"])
    assert "--auc, --baseline-variant and --reps go with --stats" in capsys.readouterr().err
