"""Label rates per environment step: from run folders and summaries alike, pooled exactly."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from xaer import commands as cli
from xaer.analysis import label_rates
from xaer.analysis.results import load_result, load_results
from xaer.analysis.summary import summarize

TASK = "xaer/GraphDrive-Medium-v0"
LABELS = ("moving_forward", "not_following_regulation:has_stop_sign")


def write_run(folder: Path, variant: str, seed: int, violations: float, total=10_000):
    """A run whose episodes (length 10) carry a stop-sign ticket on a ``violations`` share of
    their steps in the first half of training and none in the second."""
    folder.mkdir(parents=True)
    config = {"env_id": TASK, "algo": "sac", "variant": variant, "seed": seed,
              "total_steps": total}
    (folder / "config.yaml").write_text(yaml.safe_dump(config))
    rows = ["step,return,length," + ",".join(LABELS)]
    for end in range(5, total, 10):  # ten episodes end inside each 100-step bin
        tickets = round(10 * violations) if end < total // 2 else 0
        rows.append(f"{end},1.0,10,{10 - tickets},{tickets}")
    (folder / "episodes.csv").write_text("\n".join(rows) + "\n")
    (folder / "status.json").write_text(json.dumps(
        {"steps_done": total, "total_steps": total, "complete": True}))
    return folder


def test_rates_per_thousand_steps_from_runs_and_summaries(tmp_path: Path):
    for seed, share in enumerate((0.1, 0.3)):
        write_run(tmp_path / "runs" / f"base-{seed}", "baseline", seed, share)
        write_run(tmp_path / "runs" / f"xa-{seed}", "how+why", seed, 0.0)
    for run in sorted((tmp_path / "runs").iterdir()):
        summarize(run, tmp_path / "results")
    counts = label_rates.read_label_counts(load_result(tmp_path / "results" / "base-1"))
    assert counts.labels == LABELS and counts.bins == label_rates.LABEL_BINS
    assert counts.steps.sum() == 10_000 and counts.counts[:, 1].sum() == 500 * 3
    for root in ("runs", "results"):
        base = [r for r in load_results([tmp_path / root]) if r.variant == "baseline"]
        rates = label_rates.label_rates(base)
        # seeds pooled: (0.1 + 0.3) / 2 of the first half's steps, none in the second
        assert rates["not_following_regulation:has_stop_sign"] == pytest.approx(100.0)
        assert rates["moving_forward"] == pytest.approx(900.0)
        late = label_rates.label_rates(base, last=0.5)
        assert late["not_following_regulation:has_stop_sign"] == 0
    md = label_rates.labels_table(load_results([tmp_path / "results"]), last=1.0)
    lines = md.splitlines()
    assert lines[0] == "| task | label | baseline (2 seeds) | HOW+WHY (2 seeds) |"
    assert lines[2] == "| SAC Graph Medium | moving_forward | 900.00 | 1000.00 |"
    assert lines[3] == ("| SAC Graph Medium | not_following_regulation:has_stop_sign | "
                        "100.00 | 0.00 |")


def test_labels_file_is_raw_sums_on_bin_edges(tmp_path: Path):
    run = write_run(tmp_path / "run", "baseline", 0, 0.2)
    text = (summarize(run, tmp_path / "out") / "labels.csv").read_text().splitlines()
    assert text[0] == "end_step,steps," + ",".join(LABELS)
    assert text[1] == "100,100,80,20" and text[-1] == "10000,100,100,0" and len(text) == 101
    counts = label_rates.run_label_counts(run, 10_000)
    np.testing.assert_array_equal(counts.counts.sum(axis=1), counts.steps)


def test_cli_and_errors(tmp_path: Path, capsys):
    write_run(tmp_path / "runs" / "base-0", "baseline", 0, 0.1)
    assert cli.main(["table", str(tmp_path / "runs"), "--labels", "--last", "0.5"]) == 0
    assert "| SAC Graph Medium | moving_forward | 1000.00 |" in capsys.readouterr().out
    for bad, message in ((["--last", "0.5"], "--last goes with --labels"),
                         (["--labels", "--stats"], "--labels is a table of its own"),
                         (["--labels", "--last", "1.5"], "--last must be a fraction")):
        with pytest.raises(SystemExit):
            cli.main(["table", str(tmp_path / "runs"), *bad])
        assert message in capsys.readouterr().err
    with pytest.raises(ValueError, match="last must be a fraction"):
        label_rates.label_rates(load_results([tmp_path / "runs"]), last=0)
    # a summary from before labels were kept names the fix
    summary = summarize(tmp_path / "runs" / "base-0", tmp_path / "results")
    (summary / "labels.csv").unlink()
    with pytest.raises(ValueError, match="summarize its run again"):
        label_rates.label_rates(load_results([tmp_path / "results"]))
    # a run without label columns writes no labels.csv
    plain = tmp_path / "plain"
    write_run(plain, "baseline", 0, 0.0)
    text = (plain / "episodes.csv").read_text().splitlines()
    (plain / "episodes.csv").write_text("\n".join(",".join(r.split(",")[:3]) for r in text))
    assert label_rates.run_label_counts(plain, 10_000) is None
    assert not (summarize(plain, tmp_path / "plain-out") / "labels.csv").exists()


def test_a_legend_under_each_task_says_what_its_labels_mean(tmp_path: Path, capsys):
    write_run(tmp_path / "runs" / "base-0", "baseline", 0, 0.1)
    md = label_rates.labels_table(load_results([tmp_path / "runs"]))
    lines = md.splitlines()
    start = lines.index("What the labels of SAC Graph Medium mean (culture medium):")
    assert lines[start + 1:] == [
        "- moving_forward: a legal move onto a road not visited before; the reward grows with "
        "speed (sparse GraphDrive: any legal move outside a junction, reward 0)",
        "- not_following_regulation:has_stop_sign: ticket citing the stop sign, which asks for "
        "a full stop (emergency vehicles exempt); reward -1, the episode ends"]
    # the command adds what the variants are: baseline is PER
    assert cli.main(["table", str(tmp_path / "runs"), "--labels"]) == 0
    out = capsys.readouterr().out
    assert "\n\n- baseline: PER (prioritized experience replay, no explanations)" in out


def test_the_legend_reads_the_culture_a_run_was_given(tmp_path: Path, monkeypatch):
    import shutil
    from importlib import resources

    mine = tmp_path / "mine.yaml"
    shutil.copy(resources.files("xaer.cultures") / "data" / "medium.yaml", mine)
    mine.write_text(mine.read_text().replace(
        "the stop sign, which asks for a full stop (emergency vehicles exempt)",
        "my own stop rule").replace("name: medium", "name: mine"))
    run = write_run(tmp_path / "runs" / "base-0", "baseline", 0, 0.1)
    config = yaml.safe_load((run / "config.yaml").read_text())
    config["env_kwargs"] = {"culture": str(mine)}
    (run / "config.yaml").write_text(yaml.safe_dump(config))
    result = load_results([tmp_path / "runs"])[0]
    assert label_rates.result_culture(result).name == "mine"
    md = label_rates.labels_table([result])
    assert "What the labels of SAC Graph Medium mean (culture mine):" in md
    assert "- not_following_regulation:has_stop_sign: ticket citing my own stop rule;" in md
    mine.unlink()  # a culture file gone: the label is still listed, by its key
    assert label_rates.result_culture(result) is None
    md = label_rates.labels_table([result])
    assert "What the labels of SAC Graph Medium mean:" in md
    assert ("- not_following_regulation:has_stop_sign: ticket whose explanation names the "
            "culture's argument 'has_stop_sign'") in md
