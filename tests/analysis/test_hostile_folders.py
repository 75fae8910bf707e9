"""Run folders from anyone, read by score, table and plot: every malformed file is one line
naming the file (exit status 2), never a traceback, and what is read stays bounded."""

import json
import re
from pathlib import Path

import pytest
import yaml

from xaer import commands as cli

ROWS = "step,return,length\n" + "".join(f"{s},{s / 10},5\n" for s in range(10, 1001, 10))



@pytest.fixture(autouse=True)
def _memory_bounded(memory_limit):
    """Every test here runs within 1,024 MB of address space above the process's own (the
    bomb tests within far less): a reader that expanded a hostile file would fail here."""
    with memory_limit(1024):
        yield


def run_folder(folder: Path) -> Path:
    folder.mkdir(parents=True)
    config = {"env_id": "xaer/GridDrive-Medium-v0", "algo": "dqn", "variant": "baseline",
              "seed": 0, "total_steps": 1000}
    (folder / "config.yaml").write_text(yaml.safe_dump(config))
    (folder / "episodes.csv").write_text(ROWS)
    (folder / "status.json").write_text(json.dumps(
        {"steps_done": 1000, "total_steps": 1000, "complete": True}))
    return folder


def replace(name, old, new):
    def edit(folder):
        path = folder / name
        path.write_bytes(path.read_bytes().replace(old.encode(), new))
    return edit


CASES = [
    (replace("episodes.csv", "20,2.0,5", b"20," + b"9" * 200_000 + b",5"),
     r"episodes.csv, line 3: not CSV \(field larger than field limit"),  # _csv.Error
    (replace("config.yaml", "seed: 0", b"seed: .inf"), r"config.yaml: seed must be a "
                                                        r"non-negative whole number, got inf"),
    (replace("config.yaml", "seed: 0", b"seed: [1]"), r"seed must be a non-negative whole"),
    (replace("config.yaml", "variant: baseline", b"variant: [1]"),  # a TypeError
     r"config.yaml: variant must be a non-empty string, got \[1\]"),
    (replace("config.yaml", "seed: 0", b"seed: " + b"[" * 5000 + b"]" * 5000),  # RecursionError
     r"config.yaml is not valid YAML for xaer: .*nested more than 32 levels"),
    (replace("config.yaml", "variant: baseline", b"variant: !!python/object:os.system x"),
     r"config.yaml is not valid YAML for xaer: could not determine a constructor"),
    (replace("status.json", '"complete": true', b'"complete": true, "provenance": {"a": 1}'),
     r"status.json is malformed: it needs a list of objects as provenance"),  # AttributeError
    (replace("episodes.csv", "20,2.0,5", b"-20,2.0,5"),
     r"episodes.csv, row 3: step must be a non-negative whole number"),
    (replace("episodes.csv", "20,2.0,5", b"20,2.\xff0,5"), r"episodes.csv is not UTF-8 text"),
    (replace("episodes.csv", "1000,100.0,5", b"1000,100.0,5\n2000,1,5"),
     r"episodes.csv, row 102: step is beyond the run's last step \(1,000\)"),
    (replace("episodes.csv", "20,2.0,5", b"20,1e308,5"),
     r"episodes.csv, row 3: return must lie within ±1e\+15"),
    (replace("episodes.csv", "20,2.0,5", b"20,2.0,1e308"),
     r"episodes.csv, row 3: length must be a whole number of steps within the run"),
    (replace("status.json", "1000,", b"1e400,"), r"status.json is malformed: it needs a "
                                                  r"non-negative integer steps_done, got inf"),
    (replace("status.json", "{", b"[" * 100_000), r"status.json is not valid JSON"),
]


@pytest.mark.parametrize(("edit", "message"), CASES)
def test_a_malformed_file_is_one_line_naming_it(tmp_path, capsys, memory_limit, edit,
                                                 message):
    folder = run_folder(tmp_path / "run")
    for argv in (["score", str(folder)], ["table", str(folder)],
                 ["plot", str(folder), "--out", str(tmp_path / "p.png")]):
        assert cli.main(argv) == 0  # the folder as written is fine (and warms up)
    capsys.readouterr()
    edit(folder)
    for argv in (["score", str(folder)], ["table", str(folder), "--complete-only"],
                 ["plot", str(folder), "--out", str(tmp_path / "p.png")]):
        with memory_limit(300):
            status = cli.main(argv)
        err = capsys.readouterr().err
        assert status == 2 and err.count("\n") == 1 and re.search(message, err), (argv, err)
