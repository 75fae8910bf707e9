"""xaer grid --backend ray on a local Ray: resume, retry after a killed trial, skip, Ctrl-C."""

import os
import signal
import socket
import threading
import time
from pathlib import Path

import pytest

from xaer.commands.grid import main
from xaer.grid.local import plan
from xaer.training import checkpoints, runs
from xaer.training.train import resume, train

ray = pytest.importorskip("ray")
ray_backend = pytest.importorskip("xaer.grid.ray_backend")

TINY = {"num_envs": 16, "buffer_size": 512, "learning_starts": 128, "batch_size": 32,
        "log_interval": 256, "checkpoint_interval": 512, "tensorboard": False,
        "progress": False, "threads": 1, "agent": {"hidden_sizes": [16]}}
TASK = "xaer/GridDrive-Easy-v0"


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray instance of two CPUs for this module's grids."""
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield
    ray.shutdown()


def _trial_processes(run_name: str) -> list[int]:
    """PIDs of this test's Ray trial workers running ``run_name`` (by their working folder,
    which Tune names after the trial); only descendants of this process are considered."""
    parents, cmds, cwds = {}, {}, {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                parents[int(entry)] = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                cmds[int(entry)] = f.read().decode(errors="replace")
            cwds[int(entry)] = os.readlink(f"/proc/{entry}/cwd")
        except OSError:
            continue

    def mine(pid: int) -> bool:
        while pid in parents and pid > 1:
            pid = parents[pid]
            if pid == os.getpid():
                return True
        return False

    return [pid for pid, cmd in cmds.items()
            if cmd.startswith("ray::ImplicitFunc") and Path(cwds[pid]).name.startswith(run_name)
            and mine(pid)]


def _when(condition, action, timeout: float = 600.0) -> threading.Thread:
    """Run ``action`` in a thread as soon as ``condition()`` holds (polled every 10 ms)."""

    def watch() -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                action()
                return
            time.sleep(0.01)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def _without_rate(path: Path) -> list[str]:
    return [line.rsplit(",", 1)[0] for line in path.read_text().splitlines()]


@pytest.mark.slow  # minutes of Ray trials (make test-slow)
def test_resumed_and_killed_trials_equal_uninterrupted_runs(local_ray, tmp_path, capsys):
    root = tmp_path / "grid"
    grid = plan([TASK], ["dqn"], ["how", "how+why"], [0], 8192, root, TINY)
    stopped, killed = grid
    train(stopped.config, stopped.run_dir, stop_at=1024)  # an earlier, interrupted pass
    kills: list[int] = []

    def kill() -> None:  # the worker dies mid-run, after its first checkpoint
        for pid in _trial_processes(killed.run_dir.name):
            os.kill(pid, signal.SIGKILL)
            kills.append(pid)

    watcher = _when(lambda: checkpoints.has_checkpoint(killed.run_dir)
                    and _trial_processes(killed.run_dir.name), kill)
    outcomes = ray_backend.run_grid_ray(grid, cpus_per_run=1, retries=1)
    watcher.join(1)
    assert kills, "the trial was never killed"
    assert outcomes == {stopped.run_dir: "resumed, complete",
                        killed.run_dir: "resumed, complete"}
    out = capsys.readouterr().out
    assert "trial failed, retrying" in out
    # the TensorBoard hint names the runs' folder, not Tune's records
    assert f"TensorBoard of the runs: tensorboard --logdir {root}" in out
    assert "To visualize your results with TensorBoard" not in out
    for cell in grid:
        reference = train(cell.config, tmp_path / "reference" / cell.run_dir.name)
        assert ((cell.run_dir / runs.EPISODES).read_text()
                == (reference / runs.EPISODES).read_text())
        assert (_without_rate(cell.run_dir / runs.METRICS)
                == _without_rate(reference / runs.METRICS))
    # the same command again: every run is complete, no trial starts
    argv = ["--tasks", TASK, "--algos", "dqn", "--variants", "how,how+why", "--seeds", "1",
            "--steps", "8192", "--root", str(root), "--backend", "ray", "--cpus-per-run", "1"]
    argv += [arg for k, v in TINY.items() if k != "agent" for arg in ("--set", f"{k}={v}")]
    argv += ["--set", "agent={hidden_sizes: [16]}"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("skipped (complete)") == 2 and "2 of 2 runs ok" in out


@pytest.mark.slow  # minutes of Ray trials (make test-slow)
def test_ctrl_c_checkpoints_every_running_run(local_ray, tmp_path, capsys):
    # two CPUs, one per trial: two runs train, the third waits for a free CPU
    # runs long enough to be interrupted, short enough that a missed interrupt fails the test
    # instead of hanging it
    grid = plan([TASK], ["dqn"], ["how", "why", "how+why"], [0], 10**5, tmp_path / "grid",
                TINY)
    interrupted_at = []

    def interrupt() -> None:
        interrupted_at.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C reaches the driver only

    _when(lambda: sum(checkpoints.has_checkpoint(c.run_dir) for c in grid) == 2, interrupt)
    with pytest.raises(KeyboardInterrupt):
        ray_backend.run_grid_ray(grid, cpus_per_run=1)
    # stopped, not run to their end (no timing here: the runs' status says it)
    assert interrupted_at
    out, err = capsys.readouterr()
    assert "every running run writes a checkpoint" in err
    assert out.count("trained, stopped at step") == 2
    assert out.count(ray_backend.NOT_STARTED) == 1
    running = [c for c in grid if c.run_dir.exists()]
    assert len(running) == 2  # the waiting trial returned without touching its folder
    for cell in running:
        status = runs.read_status(cell.run_dir)
        assert checkpoints.has_checkpoint(cell.run_dir)
        assert not status.complete and status.steps_done >= 512
    # a stopped run goes on from its checkpoint (as the same command would resume it)
    done = runs.read_status(running[0].run_dir).steps_done
    resume(running[0].run_dir, stop_at=done + 256)
    assert runs.read_status(running[0].run_dir).steps_done == done + 256


def test_unreachable_address_writes_nothing(tmp_path, capsys, monkeypatch):
    root = tmp_path / "grid"
    argv = ["--tasks", TASK, "--variants", "how", "--steps", "256", "--root", str(root),
            "--backend", "ray", "--set", "learning_starts=256"]
    monkeypatch.setattr(ray, "is_initialized", lambda: False)  # whatever ran before
    port = _closed_port()
    assert main([*argv, "--address", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert f"cannot reach a Ray cluster at --address 127.0.0.1:{port}" in err
    assert main([*argv, "--address", "nowhere"]) == 2
    assert "--address expects auto or HOST:PORT" in capsys.readouterr().err
    assert not root.exists()


def _closed_port() -> int:
    """A local TCP port with nothing listening on it."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
