"""xaer grid with worker processes, driven as a user would from a terminal: Ctrl-C stops it
cleanly (no new run, running ones checkpoint, the command to continue), and a killed worker
fails its own run only."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from xaer.training import checkpoints, runs


def grid_command(root: Path, seeds: int, steps: str = "1.5e4") -> list[str]:
    return [sys.executable, "-m", "xaer", "grid", "--tasks", "CartPole-v1", "--algos", "dqn",
            "--variants", "baseline", "--seeds", str(seeds), "--steps", steps, "--workers", "2",
            "--root", str(root), "--set", "num_envs=4", "--set", "buffer_size=512",
            "--set", "learning_starts=128", "--set", "batch_size=32", "--set", "train_every=4",
            "--set", "tensorboard=false", "--set", "threads=1",
            "--set", "checkpoint_interval=2000", "--set", "agent={hidden_sizes: [16]}"]


def terminal_signals() -> None:
    """In the child, SIGINT as a terminal's shell leaves it (a background pytest, e.g. under
    nohup, starts with SIGINT ignored, which its children inherit)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for(condition, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.2)


def run_dirs(root: Path) -> list[Path]:
    return [root / f"CartPole-v1__dqn__baseline__seed{s}" for s in range(3)]


def started(path: Path) -> bool:
    return (path / runs.EPISODES).is_file() and (path / runs.EPISODES).stat().st_size > 200


def start_three_runs(root: Path, signals) -> subprocess.Popen:
    """A grid of three runs in a session of its own, with ``signals`` set in the child, once
    its first two runs are training."""
    grid = subprocess.Popen(grid_command(root, 3), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=signals)
    first, second, _ = run_dirs(root)
    wait_for(lambda: started(first) and started(second))
    return grid


def test_ctrl_c_stops_the_grid_and_the_same_command_continues_it(tmp_path):
    root = tmp_path / "g"
    first, second, third = run_dirs(root)
    grid = start_three_runs(root, terminal_signals)
    os.killpg(grid.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole group
    out, err = grid.communicate(timeout=120)
    assert grid.returncode == 130, err
    assert "Traceback" not in err and "continue with: xaer grid --tasks CartPole-v1" in err
    assert not third.exists()  # no run started after the Ctrl-C
    for run_dir in (first, second):
        status = runs.read_status(run_dir)
        assert not status.complete and checkpoints.has_checkpoint(run_dir)
        assert "stopped at step" in out
    again = subprocess.run(grid_command(root, 3), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert all(runs.is_complete(d) for d in (first, second, third))
    assert again.stdout.count("resumed, complete") == 2


def background_signals() -> None:
    """In the child, SIGINT as a shell leaves a command started with `&`: ignored."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_a_grid_started_in_the_background_still_stops_at_sigint(tmp_path):
    """`xaer grid ... &` inherits SIGINT ignored; a SIGINT to its workers alone still stops
    the grid: the runs checkpoint and no new run starts."""
    root = tmp_path / "g"
    first, second, third = run_dirs(root)
    grid = start_three_runs(root, background_signals)
    for run_dir in (first, second):  # the workers only, as `kill -INT <worker>` would
        os.kill(int((run_dir / runs.LOCK).read_text()), signal.SIGINT)
    out, err = grid.communicate(timeout=120)
    assert grid.returncode == 130, err
    assert not third.exists()  # no run started after the workers stopped
    assert out.count("stopped at step") == 2


def test_a_killed_worker_fails_its_own_run_only(tmp_path):
    root = tmp_path / "g"
    first, second, _ = run_dirs(root)
    grid = subprocess.Popen(grid_command(root, 2, "2.5e4"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    wait_for(lambda: started(first) and started(second))
    victim = int((first / runs.LOCK).read_text())  # the worker holding the run's lock
    os.kill(victim, signal.SIGKILL)
    out, err = grid.communicate(timeout=300)
    assert grid.returncode == 1, err
    assert f"{first}: failed: its worker process died (exit code -9)" in out
    assert f"{second}: trained, complete" in out and runs.is_complete(second)
    assert "1 of 2 runs ok" in out
