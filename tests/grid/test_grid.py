"""xaer grid: the plan of runs, skipping complete runs, resuming interrupted ones."""

import sys
import time
from pathlib import Path

import pytest

from xaer.grid.local import (
    REFERENCE_RATES,
    auto_algos,
    machine_plan,
    main,
    parse_seeds,
    plan,
    projected_hours,
    run_grid,
)
from xaer.training import runs
from xaer.training.config import ConfigError
from xaer.training.train import train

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
    assert all((c.replay_options.scheme, c.replay_options.cluster_priority) == ("how+why", None)
               for c in sans)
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


@pytest.mark.parametrize(("runs_left", "cores", "expected"),
                         [(10, 2, (2, 1)), (1, 2, (1, 2)), (3, 8, (3, 2)), (0, 4, (1, 4)),
                          (5, 1, (1, 1))])
def test_machine_plan_fills_the_cores_without_oversubscription(runs_left, cores, expected):
    workers, threads = machine_plan(runs_left, cores)
    assert (workers, threads) == expected and workers * threads <= max(cores, 1)


def test_workers_auto_prints_the_plan_and_a_projection(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("os.cpu_count", lambda: 4)
    root = tmp_path / "g"
    argv = ["--tasks", "xaer/GraphDrive-Easy-v0", "--algos", "sac", "--variants", "baseline",
            "--seeds", "3", "--steps", "1e6", "--workers", "auto", "--root", str(root),
            "--dry-run"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "plan: 3 run(s) to do, 3 worker(s) × 1 torch thread(s) on 4 core(s)" in out
    rate = REFERENCE_RATES[("sac", "modern")]
    assert f"projected wall time: about {1e6 / rate / 3600:.1f} h" in out
    assert main([*argv[:-3], "--root", str(root), "--workers", "auto", "--set", "threads=2",
                 "--dry-run"]) == 0
    assert "2 worker(s) × 2 torch thread(s)" in capsys.readouterr().out


def test_projection_counts_the_steps_left(tmp_path):
    grid = plan(["xaer/GridDrive-Easy-v0"], ["dqn"], ["baseline"], [0, 1], 2_000_000, tmp_path)
    rate = REFERENCE_RATES[("dqn", "modern")]
    assert projected_hours(grid, 2) == pytest.approx(2e6 / rate / 3600)
    assert projected_hours(grid, 1) == pytest.approx(4e6 / rate / 3600)
    grid[0].run_dir.mkdir(parents=True)
    runs.write_status(grid[0].run_dir, 1_500_000, 2_000_000, complete=False)
    assert projected_hours(grid, 1) == pytest.approx(2.5e6 / rate / 3600)


@pytest.mark.parametrize(("value", "message"), [("0", "--workers must be >= 1"),
                                                ("many", "--workers takes a positive count")])
def test_bad_workers(tmp_path, capsys, value, message):
    argv = ["--tasks", "xaer/GridDrive-Easy-v0", "--steps", "1e3", "--workers", value,
            "--root", str(tmp_path)]
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_a_finished_run_of_other_settings_is_reported_not_skipped(tmp_path, capsys):
    root = tmp_path / "g"
    argv = ["--tasks", "CartPole-v1", "--algos", "dqn", "--variants", "baseline", "--seeds", "1",
            "--steps", "256", "--root", str(root), "--set", "num_envs=16",
            "--set", "buffer_size=512", "--set", "learning_starts=128", "--set", "batch_size=32",
            "--set", "tensorboard=false", "--set", "threads=1",
            "--set", "agent={hidden_sizes: [16]}"]
    assert main(argv) == 0
    capsys.readouterr()
    run_dir = root / "CartPole-v1__dqn__baseline__seed0"
    before = (run_dir / runs.EPISODES).read_bytes()
    longer = [a if a != "256" else "512" for a in argv]
    assert main(longer) == 1
    out = capsys.readouterr().out
    assert "differs: total_steps 256 → 512 (rerun with --force to replace it)" in out
    assert (run_dir / runs.EPISODES).read_bytes() == before
    assert main([*longer, "--dry-run"]) == 0
    assert "complete, differs: total_steps 256 → 512" in capsys.readouterr().out
    assert main([*longer, "--force"]) == 0
    assert "replaced (total_steps 256 → 512), complete" in capsys.readouterr().out
    assert runs.read_config(run_dir).total_steps == 512 and runs.is_complete(run_dir)
    assert main(longer) == 0  # the same settings now: skipped
    assert "skipped (complete)" in capsys.readouterr().out


def test_progress_lines_of_the_running_runs(tmp_path, capsys):
    from xaer.grid.local import Progress, last_step

    run_dir = tmp_path / "r"
    run_dir.mkdir()
    assert last_step(run_dir) == 0
    (run_dir / runs.EPISODES).write_text("step,return,length\n100,1,5\n2500,1,5\n")
    assert last_step(run_dir) == 2500
    progress = Progress(3, 0)
    progress.running[run_dir] = 10_000
    progress.line()
    (run_dir / runs.EPISODES).write_text("step,return,length\n100,1,5\n5000,1,5\n")
    line = progress.line()
    assert line.startswith("progress: 0 of 3 runs done; r 5,000/10,000 (")
    assert "steps/s" in line and "left)" in line
    assert "(0 steps/s)" not in line


def test_live_bars_on_a_terminal(tmp_path):
    """On a terminal the grid draws one bar per running run under a bar of runs done, and
    run outcomes are written above the bars."""
    import io

    from xaer.grid.local import Progress

    run_dir = tmp_path / "GridDrive-Easy-v0__dqn__baseline__seed0"
    run_dir.mkdir()
    (run_dir / runs.EPISODES).write_text("step,return,length\n2000,1,5\n")
    out = io.StringIO()
    progress = Progress(2, 60, live=True, file=out)
    progress.POLL = 0.01
    progress.running[run_dir] = 10_000
    with progress:
        time.sleep(0.1)
        (run_dir / runs.EPISODES).write_text("step,return,length\n2000,1,5\n6000,1,5\n")
        time.sleep(0.2)
        progress.report(f"{run_dir}: trained, complete")
        progress.running.pop(run_dir)
        progress.done = 1
        time.sleep(0.1)
    text = out.getvalue()
    assert "runs done" in text and "1/2" in text
    assert run_dir.name in text and "6.00k/10.0k" in text and "step/s" in text
    assert f"{run_dir}: trained, complete\n" in text
    assert Progress(2, 60, file=io.StringIO()).live is False  # not a terminal: plain lines


def test_progress_lines_from_the_command_line(tmp_path, capsys):
    argv = ["--tasks", "CartPole-v1", "--algos", "dqn", "--variants", "baseline", "--seeds", "1",
            "--steps", "2e3", "--root", str(tmp_path / "g"), "--set", "num_envs=4",
            "--set", "buffer_size=512", "--set", "learning_starts=128", "--set", "batch_size=32",
            "--set", "tensorboard=false", "--set", "threads=1", "--progress-every", "0.05",
            "--set", "agent={hidden_sizes: [16]}"]
    assert main(argv) == 0
    assert "progress: 0 of 1 runs done; CartPole-v1__dqn__baseline__seed0 " in \
        capsys.readouterr().out
