"""IQM and probability of improvement with bootstrap CIs (rliable), cells and arms."""

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
import yaml

from xaer import commands as cli
from xaer.analysis import stats
from xaer.analysis.results import load_results
from xaer.analysis.scoring import score_paper
from xaer.analysis.summary import summarize

TASK = "xaer/GridDrive-Medium-v0"
REPS = 300  # enough for the properties tested; the command's default is 2000


def write_run(folder: Path, variant, seed, level, total=100_000, **fields):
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
    assert by["how+why"].score == score_paper([r for r in runs if r.variant == "how+why"])
    md = stats.stats_table(cells)
    lines = md.splitlines()
    assert lines[0] == ("| task | variant | seeds | measure | pooled | IQM [95% CI] | "
                        "P(> baseline) [95% CI] | p | notes |")
    # one row per cell and measure: score, region median, best mean, AUC, final 10%
    assert [line.split(" | ")[3] for line in lines[2:17]] == [
        "paper score", "region median", "best mean", "AUC", "final 10%"] * 3
    assert lines[2].startswith("| DQN Grid Medium | baseline | 3 | paper score | ")
    assert lines[2].endswith("| — | — | few |")
    # how+why: every seed above every baseline seed; exact p of 3 against 3 is 2/20
    assert lines[12].endswith("| 1.00 [1.00, 1.00] | 0.100 | few, separated |")
    assert by["how+why"].measures["final"].p == pytest.approx(0.1)
    assert by["why"].measures["score"].p == 1.0
    assert "- separated: complete separation" in md and "- few: fewer than 5 seeds" in md
    only = stats.study_stats(runs, reps=REPS, measures=("final",))
    assert list(only[0].measures) == ["score", "final"]
    with pytest.raises(ValueError, match="unknown measure\\(s\\) peak"):
        stats.study_stats(runs, reps=REPS, measures=("peak",))


def test_permutation_p_is_exact():
    x, y = np.array([5.0, 6.0, 7.0]), np.array([1.0, 2.0, 3.0])
    assert stats.permutation_p(x, y) == pytest.approx(2 / 20)
    assert stats.permutation_p(y, x) == pytest.approx(2 / 20)
    five = np.arange(5.0)
    assert stats.permutation_p(five + 10, five) == pytest.approx(2 / 252)
    assert stats.permutation_p(five, five) == 1.0
    # against scipy's exact Mann-Whitney test where there are no ties
    import scipy.stats as st
    a, b = np.array([0.3, 1.2, 2.2, 0.9]), np.array([1.1, 2.5, 3.1, 2.8, 1.9])
    want = st.mannwhitneyu(a, b, alternative="two-sided", method="exact").pvalue
    assert stats.permutation_p(a, b) == pytest.approx(want)
    # past the exact limit: seeded random relabellings, close to the exact value
    assert stats.permutation_p(a, b, exact_limit=10) == pytest.approx(want, abs=0.01)


def test_final_measure_reads_the_last_tenth_of_the_steps():
    bins = stats.BinStats(1000, np.array([0] * 17 + [5, 3, 1]), np.arange(20.0),
                          np.arange(20.0), np.arange(20.0), np.arange(20.0))
    assert stats.final_measure(bins) == pytest.approx((3 * 18 + 1 * 19) / 4)
    empty = stats.BinStats(1000, np.array([1] * 18 + [0, 0]), np.arange(20.0),
                           np.arange(20.0), np.arange(20.0), np.arange(20.0))
    with pytest.raises(ValueError, match="no episode ended in the last 10% of the steps"):
        stats.final_measure(empty)


def test_notes_say_what_the_intervals_cannot():
    def measured(values, baseline):
        return stats.MeasureStats(0.0, stats.Interval(0, 0, 0), stats.Interval(0.5, 0, 1), 1.0,
                                  tuple(values), tuple(baseline))

    assert measured([1.0, 2, 3, 4, 5], [0.5, 2.5, 3, 4, 6]).notes == []
    assert measured([1.0, 1, 1, 1, 1], [0.5, 2.5, 3, 4, 6]).notes == ["equal"]
    assert measured([7.0, 8, 9, 10, 11], [0.5, 2.5, 3, 4, 6]).notes == ["separated"]
    assert measured([1.0, 2], [3.0, 4]).notes == ["few", "separated"]
    assert measured([1.0], [3.0]).notes == ["one seed", "separated"]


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
    assert "--measures, --baseline-variant, --baseline-arm, --reps, --holm and --tally go " \
        "with" in capsys.readouterr().err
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


def test_arms_of_one_variant_compared_with_the_named_baseline_arm(tmp_path: Path, capsys):
    study(tmp_path / "fp32", {"how+why": [1.0, 2.0, 3.0]}, agent={"precision": "fp32"})
    study(tmp_path / "bf16", {"how+why": [5.0, 6.0, 7.0]}, agent={"precision": "bf16"})
    runs = load_results([tmp_path / "fp32", tmp_path / "bf16"])
    cells = stats.study_stats(runs, baseline_variant="how+why", label_by="agent.precision",
                              baseline_arm={"agent.precision": "fp32"}, reps=REPS)
    by = {c.title: c for c in cells}
    assert by["how+why [agent.precision=fp32]"].improvement is None  # the baseline itself
    assert by["how+why [agent.precision=bf16]"].improvement.estimate == 1.0
    flipped = stats.study_stats(runs, baseline_variant="how+why", label_by="agent.precision",
                                baseline_arm={"agent.precision": "bf16"}, reps=REPS)
    assert {c.title: c for c in flipped}["how+why [agent.precision=fp32]"] \
        .improvement.estimate == 0.0
    with pytest.raises(ValueError, match="no baseline arm with agent.precision=fp64"):
        stats.study_stats(runs, baseline_variant="how+why", label_by="agent.precision",
                          baseline_arm={"agent.precision": "fp64"}, reps=REPS)
    args = ["table", str(tmp_path), "--stats", "--reps", "200", "--baseline-variant", "how+why",
            "--label-by", "agent.precision"]
    assert cli.main([*args, "--baseline-arm", "agent.precision=fp32"]) == 0
    assert "P(> how+why [agent.precision=fp32])" in capsys.readouterr().out
    assert cli.main([*args, "--baseline-arm", "agent.precision=fp64"]) == 2
    assert "no baseline arm with agent.precision=fp64" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main([*args, "--baseline-arm", "agent.precision"])
    assert "--baseline-arm wants FIELD=VALUE" in capsys.readouterr().err


def test_a_run_without_episodes_is_named(tmp_path: Path):
    study(tmp_path, {"baseline": [1.0], "how+why": [2.0]})
    (tmp_path / "how+why-0" / "episodes.csv").write_text("step,return,length\n")
    with pytest.raises(ValueError, match="how\\+why-0: no finished episodes"):
        stats.study_stats(load_results([tmp_path]), reps=REPS)


def test_area_under_the_curve_rewards_learning_early(tmp_path: Path, capsys):
    """A late peak wins the paper's score, an early plateau wins the AUC; both from summaries."""
    for seed in range(3):
        steps = np.arange(0, 100_000, 200)
        late = np.where(steps >= 90_000, 20.0, 0.0) + 0.01 * seed
        early = np.full(len(steps), 5.0) + 0.01 * seed
        for variant, returns in (("baseline", late), ("how+why", early)):
            folder = write_run(tmp_path / "runs" / f"{variant}-{seed}", variant, seed, 0.0)
            lines = ["step,return,length"] + [f"{s},{r:.7g},5" for s, r in zip(
                steps, returns, strict=True)]
            (folder / "episodes.csv").write_text("\n".join(lines) + "\n")
            summarize(folder, tmp_path / "results")
    for root in ("runs", "results"):
        cells = stats.study_stats(load_results([tmp_path / root]), reps=REPS)
        base, xa = cells
        assert base.measures["auc"].pooled == pytest.approx(2.01)  # 2/20 at 20
        assert xa.measures["auc"].pooled == pytest.approx(5.01)
        assert base.measures["auc"].iqm.estimate == pytest.approx(2.01)
        assert xa.improvement == stats.Interval(0.0, 0.0, 0.0)  # by the paper's score
        assert xa.measures["median"].improvement == stats.Interval(0.0, 0.0, 0.0)
        assert xa.measures["auc"].improvement == stats.Interval(1.0, 1.0, 1.0)  # by the AUC
        # the late peak is where the baseline ends: it leads by the final 10%
        assert xa.measures["final"].improvement == stats.Interval(0.0, 0.0, 0.0)
        assert base.measures["auc"].improvement is None
    md = stats.stats_table(cells)
    assert "| DQN Grid Medium | how+why | 3 | AUC | 5.01 | 5.01 [5.00, 5.02] | 1.00 [1.00, 1.00] " \
        "| 0.100 | few, separated |" in md
    holm = stats.stats_table(cells, holm_adjusted=True)
    assert holm.splitlines()[0].endswith("| p | p (Holm) | notes |")
    # 5 measures, one comparison each, every p = 0.1: Holm multiplies the smallest by 5 (0.5)
    assert "| 0.100 | 0.500 | few, separated |" in holm
    assert "over the 5 p-values of this table" in holm
    assert cli.main(["table", str(tmp_path / "results"), "--stats", "--measures", "score,auc",
                     "--reps", "50"]) == 0
    out = capsys.readouterr().out
    assert "| AUC |" in out and "| best mean |" not in out
    with pytest.raises(SystemExit):
        cli.main(["table", str(tmp_path / "results"), "--measures", "auc"])
    assert "--measures, --baseline-variant, --baseline-arm, --reps, --holm and --tally go " \
        "with" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["table", str(tmp_path / "results"), "--stats", "--mean"])
    assert "--stats reports the best mean already" in capsys.readouterr().err


def test_table_warns_where_a_cell_mixes_commits_or_cpus(tmp_path: Path, capsys):
    study(tmp_path, {"baseline": [1.0, 2.0], "how+why": [3.0, 4.0]})
    for i, (commit, cpu) in enumerate([("a" * 40, "CPU A"), ("b" * 40, "CPU A")]):
        status = tmp_path / f"how+why-{i}" / "status.json"
        data = json.loads(status.read_text())
        status.write_text(json.dumps({**data, "provenance": [
            {"from_step": 0, "git_commit": commit, "cpu": cpu}]}))
    assert cli.main(["table", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "warning: DQN Grid Medium, HOW+WHY: its runs mix git commits (aaaaaaaaaaaa, " \
        "bbbbbbbbbbbb)" in err
    assert "CPU types" not in err and "baseline" not in err


def test_holm_adjusts_step_down():
    adjusted = stats.holm([0.01, 0.04, 0.03, 0.005])
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1, then never decreasing
    np.testing.assert_allclose(adjusted, [0.03, 0.06, 0.06, 0.02])
    assert stats.holm([0.5, 0.9]).tolist() == [1.0, 1.0]
    assert len(stats.holm([])) == 0


def test_an_older_td3_record_is_not_pooled_with_today_s_default(tmp_path: Path):
    """A TD3 run written before target_update existed ran with delayed target updates: its
    arm says so, apart from a run with today's default."""
    old = write_run(tmp_path / "old" / "how+why-0", "how+why", 0, 1.0, algo="td3",
                    env_id="xaer/GraphDrive-Medium-v0")
    new = write_run(tmp_path / "new" / "how+why-0", "how+why", 0, 2.0, algo="td3",
                    env_id="xaer/GraphDrive-Medium-v0", agent={"target_update": "every_step"})
    from xaer.analysis.grouping import full_config

    runs = load_results([old, new])
    assert [full_config(r)["agent"]["target_update"] for r in runs] == ["delayed",
                                                                        "every_step"]


def test_an_arm_of_its_own_setting_meets_the_closest_baseline(tmp_path: Path):
    """Baselines told apart by num_envs; a how+why arm that also changes xi meets the baseline
    it shares num_envs with, not none."""
    study(tmp_path / "a", {"baseline": [1.0, 2.0, 3.0]}, num_envs=64)
    study(tmp_path / "b", {"baseline": [10.0, 11.0, 12.0]}, num_envs=1)
    study(tmp_path / "c", {"how+why": [5.0, 6.0, 7.0]}, num_envs=64, xi=3)
    cells = stats.study_stats(load_results([tmp_path / "a", tmp_path / "b", tmp_path / "c"]),
                              label_by="num_envs,xi", reps=REPS)
    xa = next(c for c in cells if c.variant == "how+why")
    assert xa.improvement.estimate == 1.0  # against num_envs=64 (1-3), not num_envs=1 (10-12)


def test_tally_counts_every_comparison_by_every_measure(tmp_path: Path, capsys):
    study(tmp_path, {"baseline": [1.0, 2.0, 3.0, 4.0, 5.0], "how+why": [6.0, 7.0, 8.0, 9.0, 10.0],
                     "why": [1.1, 2.1, 3.1, 4.1, 5.1], "how": [-5.0, -4.0, -3.0, -2.0, -1.0]})
    cells = stats.study_stats(load_results([tmp_path]), reps=REPS)
    (row,) = stats.tally(cells)
    # 3 cells × 5 measures; how+why ahead and how behind by all five (p = 0.008 each, Holm:
    # 10 of 15 tests at 0.008 × at most 15 = 0.12 > 0.05... so the adjustment keeps none);
    # why overlaps the baseline
    assert (row.algo, row.comparisons, row.tests) == ("DQN", 3, 15)
    assert (row.ahead, row.behind, row.not_separable) == (5, 5, 5)
    assert (row.every_seed_above, row.every_seed_below) == (5, 5)
    assert (row.ahead_holm, row.behind_holm) == (0, 0)
    assert cli.main(["table", str(tmp_path), "--stats", "--tally", "--reps", "50"]) == 0
    out = capsys.readouterr().out
    assert "| DQN | 3 | 15 | 5 | 5 | 5 | 0 | 0 | 5 | 5 |" in out and "15 in all" in out
