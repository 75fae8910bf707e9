"""Run folders under concurrency and planted links: one writer per run (and per grid root),
no file written through a symbolic link."""

import os
import shutil

import pytest

from xaer.grid.local import main as grid_main
from xaer.training import runs
from xaer.training.train import resume, run_one, train
from xaer.training.train_cli import main as train_main

from .test_train import cartpole as train_cartpole


def cartpole(**fields):
    """test_train's CartPole run, 400 steps, a checkpoint every 200."""
    return train_cartpole(**{"total_steps": 400, "checkpoint_interval": 200, **fields})


def test_a_second_writer_is_refused_with_the_holder_s_pid(tmp_path, capsys):
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    with runs.run_lock(run_dir):
        assert (run_dir / runs.LOCK).read_text().strip() == str(os.getpid())
        with pytest.raises(runs.RunBusyError, match=rf"in use by process {os.getpid()}"):
            resume(run_dir)
        assert train_main(["--resume", str(run_dir)]) == 1
        assert f"is in use by process {os.getpid()}" in capsys.readouterr().err
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    # a second train into a folder another one is starting
    with runs.run_lock(fresh), pytest.raises(runs.RunBusyError):
        train(cartpole(), fresh)
    assert not (fresh / runs.CONFIG).exists()
    assert runs.read_status(run_dir)["steps_done"] == 200  # nothing written meanwhile
    resume(run_dir)  # the lock is free again
    assert runs.is_complete(run_dir)


def test_a_grid_cell_never_clears_a_run_another_process_is_training(tmp_path):
    """A run started by another process (config.yaml written, no checkpoint yet) is what
    run_one clears and restarts once that process has stopped, and never while it holds the
    folder; a run of other settings is replaced under the same rule."""
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    shutil.rmtree(runs.checkpoint_path(run_dir).parent)  # as if stopped before the first one
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    for config in (cartpole(), cartpole(seed=0, buffer_size=2048)):
        with runs.run_lock(run_dir, "train or resume"), pytest.raises(runs.RunBusyError):
            run_one(config, run_dir, force=True)
        assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()} == before
    assert run_one(cartpole(), run_dir) == "trained, complete"  # the folder is free again
    assert runs.is_complete(run_dir)


def test_a_second_grid_on_the_same_root_is_refused(tmp_path, capsys):
    argv = ["--tasks", "CartPole-v1", "--algos", "dqn", "--variants", "baseline", "--seeds", "1",
            "--steps", "1e3", "--root", str(tmp_path)]
    with runs.run_lock(tmp_path, "grid"):
        assert grid_main(argv) == 1
    assert f"in use by process {os.getpid()} (another xaer grid)" in capsys.readouterr().err


@pytest.mark.parametrize("name", [runs.EPISODES, runs.METRICS, runs.STATUS, runs.CLUSTERS])
def test_no_file_is_written_through_a_link(tmp_path, name):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / name).symlink_to(victim)
    with pytest.raises(runs.LinkError, match="is a symbolic link"):
        train(cartpole(), run_dir)
    assert victim.read_text() == "precious\n"


def test_resume_refuses_a_link_planted_after_the_checkpoint(tmp_path):
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    victim = tmp_path / "victim.csv"
    victim.write_text("step,return,length\n" + "1,2,3\n" * 100)
    (run_dir / runs.EPISODES).unlink()
    (run_dir / runs.EPISODES).symlink_to(victim)
    before = victim.read_text()
    with pytest.raises(runs.LinkError):
        resume(run_dir)
    assert victim.read_text() == before
