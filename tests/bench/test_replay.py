"""Smoke test of ``xaer bench replay`` on tiny buffers (figures are not checked: timing
belongs to the benchmark, not to pass/fail tests)."""

import json

import pytest

from xaer.bench.replay import format_table, run
from xaer.commands.bench_replay import main

pytest.importorskip("cpprb")  # a dev extra: the peer the benchmark measures against


def test_run_reports_every_buffer_against_cpprb():
    result = run(capacity=2**8, obs_dim=4, n_labels=5, rounds=1, seconds=0.01)
    rows = result["rows"]
    assert rows["cpprb PrioritizedReplayBuffer"]["add_ratio"] == 1.0
    assert {"xaer PrioritizedReplayBuffer", "xaer XAReplayBuffer why, 5 clusters",
            "xaer XAReplayBuffer how+why, 10 clusters", "NumPy uniform ring (floor)",
            "xaer SSET, 3 event tables", "xaer SSET+PER, 3 event tables"} <= set(rows)
    assert all(r["add_per_s"] > 0 and r["cycles_per_s"] > 0 for r in rows.values())
    assert "| buffer |" in format_table(result)


def test_main_writes_json(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["--capacities", "8", "--rounds", "1", "--seconds", "0.01", "--obs-dim", "4",
                 "--labels", "3", "--json", str(out)]) == 0
    assert json.loads(out.read_text())[0]["capacity"] == 256
    assert "capacity 2^8" in capsys.readouterr().out
