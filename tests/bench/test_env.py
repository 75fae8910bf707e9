"""Smoke test of ``xaer bench env`` with tiny step counts (no timing assertions)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from xaer.bench.env import (
    REFERENCE,
    _random_actions,
    check_targets,
    format_table,
    measure_single,
    measure_vector,
    run_bench,
)
from xaer.commands.bench_env import main
from xaer.envs.registration import task_ids


def test_measurements_are_positive() -> None:
    for rate in (
        measure_single("xaer/GridDrive-Hard-v0", seconds=0.01),
        measure_vector("xaer/GridDrive-Hard-v0", 8, seconds=0.01),
    ):
        assert rate.wall > 0 and rate.cpu > 0


def test_random_actions_fit_their_spaces() -> None:
    rng = np.random.default_rng(0)
    box = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    for space in (gym.spaces.Discrete(48), gym.spaces.MultiDiscrete([48, 48]), box):
        actions = _random_actions(space, 20, rng)
        assert len(actions) == 20 and all(space.contains(a) for a in actions)
    with pytest.raises(TypeError, match="draws"):
        _random_actions(gym.spaces.MultiBinary(3), 2, rng)


def test_table_ratios_and_targets() -> None:
    rows = [
        {"env": "xaer/GridDrive-Hard-v0", "reference": 254, "single": 2540.0,
         "single_cpu": 3000.0, "vector": {1: 100.0, 1024: 999_999.0},
         "vector_cpu": {1: 110.0, 1024: 1_500_000.0}},
        {"env": "xaer/GraphDrive-Easy-Sparse-v0", "reference": None, "single": "unavailable: x",
         "single_cpu": "unavailable: x", "vector": {1: 5.0, 1024: 7.0},
         "vector_cpu": {1: 6.0, 1024: 8.0}},
    ]
    table = format_table(rows, [1, 1024])
    assert (
        "| xaer/GridDrive-Hard-v0 | 2,540 | 10.0x | 100 | 999,999 | 3,937.0x | 254 | 3,000 | "
        "1,500,000 |" in table
    )
    assert "| xaer/GraphDrive-Easy-Sparse-v0 | n/a | - | 5 | 7 | - | - | n/a | 8 |" in table
    targets = check_targets(rows)
    assert targets[0].startswith("met ") and "2,540" in targets[0]
    assert targets[1].startswith("MISS") and "1,000,000" in targets[1]


def test_reference_covers_every_task() -> None:
    assert set(REFERENCE) == set(task_ids())
    assert REFERENCE["xaer/GraphDrive-Hard-Sparse-v0"] == REFERENCE["xaer/GraphDrive-Hard-v0"]


def test_targets_cover_both_families() -> None:
    rows = [
        {"env": "xaer/GraphDrive-Hard-v0", "reference": 1_868, "single": 20_000.0,
         "vector": {1024: 150_000.0}},
        {"env": "xaer/GridDrive-Hard-v0", "reference": 254, "single": 3_000.0,
         "vector": {1024: 1_200_000.0}},
    ]
    lines = check_targets(rows)
    assert lines[0].startswith("met  xaer/GraphDrive-Hard-v0 single >= 5x")
    assert lines[1].startswith("MISS xaer/GraphDrive-Hard-v0 vector n=1024 >= 200,000")
    assert lines[2].startswith("met  xaer/GridDrive-Hard-v0 single >= 10x")
    assert lines[3].startswith("met  xaer/GridDrive-Hard-v0 vector n=1024 >= 1,000,000")


def test_run_bench_reports_unavailable_envs_without_failing(monkeypatch) -> None:
    def broken(*args: object) -> float:
        raise ImportError("no such engine")

    monkeypatch.setattr("xaer.bench.env.measure_vector", broken)
    rows = run_bench(["xaer/GridDrive-Easy-v0"], [2], seconds=0.01, repeats=1)
    assert isinstance(rows[0]["single"], float)
    assert rows[0]["vector"][2].startswith("unavailable: ImportError")
    assert rows[0]["vector_cpu"][2].startswith("unavailable: ImportError")


def test_cli_prints_the_table_and_writes_json(tmp_path: Path, capsys) -> None:
    out = tmp_path / "bench.json"
    args = ["--envs", "xaer/GridDrive-Easy-v0", "--num-envs", "1", "4", "--seconds", "0.01",
            "--repeats", "1", "--json", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "| xaer/GridDrive-Easy-v0 |" in text
    assert "docs/design.md" in text and "NOT in this run" in text
    data = json.loads(out.read_text())
    assert data["rows"][0]["env"] == "xaer/GridDrive-Easy-v0"
    assert set(data["rows"][0]["vector"]) == {"1", "4"}


def test_cli_rejects_unknown_ids_and_bad_numbers() -> None:
    with pytest.raises(SystemExit):
        main(["--envs", "xaer/Nope-v0"])
    with pytest.raises(SystemExit):
        main(["--num-envs", "0"])
