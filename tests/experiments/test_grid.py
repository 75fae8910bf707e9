"""xaer grid: the plan of runs, skipping complete runs, resuming interrupted ones."""

import sys
from pathlib import Path

import pytest

from xaer.experiments import runs
from xaer.experiments.config import ConfigError
from xaer.experiments.grid import auto_algos, main, parse_seeds, plan, run_grid
from xaer.experiments.train import train

TINY = {"num_envs": 16, "buffer_size": 512, "learning_starts": 128, "batch_size": 32,
        "log_interval": 128, "checkpoint_interval": 256, "tensorboard": False,
        "progress": False, "threads": 1, "agent": {"hidden_sizes": [16]}}


def test_plan_names_and_auto_algos(tmp_path):
    grid = plan(["xaer/GridDrive-Easy-v0", "xaer/GraphDrive-Hard-Sparse-v0"], "auto",
                ["baseline", "how+why-sans-simplicity"], [0, 1], 1000, tmp_path)
    names = [r.run_dir.name for r in grid]
    assert len(names) == 1 * 2 * 2 + 2 * 2 * 2
    assert names[0] == "GridDrive-Easy-v0__dqn__baseline__seed0"
    assert "GraphDrive-Hard-Sparse-v0__sac__how+why-sans-simplicity__seed1" in names
    sans = [r.config for r in grid if r.config.variant == "how+why-sans-simplicity"]
    assert all(c.replay == "how+why" and c.cluster_priority is None for c in sans)
    assert all(r.config.total_steps == 1000 and r.run_dir.parent == tmp_path for r in grid)
    assert auto_algos("xaer/GraphDrive-Easy-v0") == ("td3", "sac")


def test_plan_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown variant"):
        plan(["xaer/GridDrive-Easy-v0"], "auto", ["best"], [0], 10, tmp_path)
    with pytest.raises(ConfigError, match="--algos auto knows"):
        plan(["CartPole-v1"], "auto", ["how"], [0], 10, tmp_path)
    with pytest.raises(ConfigError, match="the grid sets seed itself"):
        plan(["CartPole-v1"], ["dqn"], ["how"], [0], 10, tmp_path, {"seed": 3})
    with pytest.raises(ConfigError, match="same run twice"):
        plan(["CartPole-v1"], ["dqn"], ["how"], [0, 0], 10, tmp_path)
    assert parse_seeds("3") == [0, 1, 2] and parse_seeds("4,7") == [4, 7]
    with pytest.raises(ConfigError, match="--seeds"):
        parse_seeds("x")


def test_skip_complete_and_resume_interrupted(tmp_path):
    grid = plan(["xaer/GridDrive-Easy-v0"], "auto", ["baseline", "how+why"], [0], 512,
                tmp_path / "grid", TINY)
    interrupted = grid[1]
    train(interrupted.config, interrupted.run_dir, stop_at=256)
    outcomes = run_grid(grid)
    assert outcomes == {grid[0].run_dir: "trained, complete",
                        grid[1].run_dir: "resumed, complete"}
    reference = train(interrupted.config, tmp_path / "reference")
    assert ((interrupted.run_dir / runs.EPISODES).read_text()
            == (reference / runs.EPISODES).read_text())
    assert set(run_grid(grid).values()) == {"skipped (complete)"}


def test_command_line_with_worker_processes(tmp_path, capsys):
    root = tmp_path / "grid"
    argv = ["--tasks", "xaer/GridDrive-Easy-v0", "--variants", "how,why", "--seeds", "1",
            "--steps", "256", "--workers", "2", "--root", str(root)]
    argv += [arg for k, v in TINY.items() if k != "agent" for arg in ("--set", f"{k}={v}")]
    argv += ["--set", "agent={hidden_sizes: [16]}"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "2 of 2 runs ok" in out
    for variant in ("how", "why"):
        run_dir = Path(root) / f"GridDrive-Easy-v0__dqn__{variant}__seed0"
        assert runs.is_complete(run_dir)
        assert runs.read_config(run_dir).agent["hidden_sizes"] == [16]
    assert main([*argv, "--dry-run"]) == 0
    assert capsys.readouterr().out.count(": complete") == 2
    assert main(["--tasks", "CartPole-v1", "--steps", "10", "--root", str(root)]) == 2
    assert "--algos auto knows" in capsys.readouterr().err


def test_a_failing_run_is_reported_and_the_others_go_on(tmp_path):
    bad = plan(["xaer/GridDrive-Easy-v0"], ["td3"], ["how"], [0], 256, tmp_path, TINY)
    good = plan(["xaer/GridDrive-Easy-v0"], ["dqn"], ["how"], [0], 256, tmp_path, TINY)
    outcomes = run_grid(bad + good)
    assert outcomes[bad[0].run_dir].startswith("failed: TrainError: algo 'td3' needs")
    assert outcomes[good[0].run_dir] == "trained, complete"


def test_ray_backend_options_are_checked_before_anything_runs(tmp_path, capsys, monkeypatch):
    root = tmp_path / "grid"
    argv = ["--tasks", "xaer/GridDrive-Easy-v0", "--variants", "how", "--steps", "256",
            "--root", str(root)]
    assert main([*argv, "--backend", "ray", "--cpus-per-run", "0"]) == 2
    assert "--cpus-per-run must be > 0" in capsys.readouterr().err
    assert main([*argv, "--backend", "ray", "--gpus-per-run", "-1"]) == 2
    assert "--gpus-per-run must be >= 0" in capsys.readouterr().err
    assert main([*argv, "--cpus-per-run", "2", "--address", "auto"]) == 2
    assert "--address, --cpus-per-run belong(s) to --backend ray" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    assert main([*argv, "--backend", "ray"]) == 2
    err = capsys.readouterr().err
    assert "needs Ray Tune, which is not installed" in err and 'pip install "xaer[ray]"' in err
    assert not root.exists()
