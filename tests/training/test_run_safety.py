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


def _plant(run_dir, name, tmp_path):
    """Put a link at ``run_dir/name`` to a victim (a copy of what was there, or a file);
    return the victim's contents, to compare after."""
    target = run_dir / name
    victim = tmp_path / ("victim-" + name.replace("/", "-"))
    if target.is_dir():
        shutil.copytree(target, victim)
        shutil.rmtree(target)
    elif target.exists():
        shutil.copyfile(target, victim)
        target.unlink()
    else:
        target.parent.mkdir(parents=True, exist_ok=True)
        victim.write_text("precious\n")
    target.symlink_to(victim, target_is_directory=victim.is_dir())
    return _contents(victim)


def _contents(path):
    if path.is_dir():
        return {p.relative_to(path): p.read_bytes() for p in sorted(path.rglob("*"))
                if p.is_file()}
    return path.read_bytes()


FOLDER_ENTRIES = [runs.EPISODES, runs.CLUSTERS, runs.METRICS, runs.STATUS, runs.CONFIG,
                  runs.LOCK, runs.CHECKPOINTS, f"{runs.CHECKPOINTS}/{runs.LATEST}",
                  f"{runs.CHECKPOINTS}/{runs.PREVIOUS}", f"{runs.CHECKPOINTS}/latest.pt.tmp",
                  runs.STATUS + ".tmp", runs.CONFIG + ".tmp", runs.TENSORBOARD,
                  f"{runs.TENSORBOARD}/events.out.tfevents.0", "evaluation.csv"]


@pytest.mark.parametrize("name", FOLDER_ENTRIES)
def test_resume_opens_nothing_through_a_link(tmp_path, name):
    """Every file and folder a run folder holds, a link in its place: resume (and the
    command line, exit 1) refuses before it reads or writes through it."""
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    (run_dir / runs.TENSORBOARD).mkdir()
    before = _plant(run_dir, name, tmp_path)
    with pytest.raises(runs.LinkError, match="is a symbolic link"):
        resume(run_dir)
    assert train_main(["--resume", str(run_dir)]) == 1
    assert _contents(tmp_path / ("victim-" + name.replace("/", "-"))) == before


@pytest.mark.parametrize("name", [runs.CHECKPOINTS, runs.TENSORBOARD, runs.LOCK,
                                  runs.STATUS + ".tmp", runs.CONFIG + ".tmp"])
def test_a_new_run_writes_no_folder_through_a_link(tmp_path, name):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (tmp_path / "victim").mkdir()
    (tmp_path / "victim" / runs.LATEST).write_text("precious\n")
    target = tmp_path / "victim" if name in (runs.CHECKPOINTS, runs.TENSORBOARD) else \
        tmp_path / "victim" / runs.LATEST
    (run_dir / name).symlink_to(target)
    with pytest.raises(runs.LinkError, match="is a symbolic link"):
        train(cartpole(), run_dir)
    assert [p.name for p in (tmp_path / "victim").iterdir()] == [runs.LATEST]
    assert (tmp_path / "victim" / runs.LATEST).read_text() == "precious\n"


def test_evaluate_writes_no_evaluation_csv_through_a_link(tmp_path, capsys):
    from xaer.training.evaluate import main as evaluate_main

    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    (run_dir / "evaluation.csv").symlink_to(victim)
    with pytest.raises(SystemExit) as stop:
        evaluate_main([str(run_dir), "--episodes", "1"])
    assert stop.value.code == 1 and "is a symbolic link" in capsys.readouterr().err
    assert victim.read_text() == "precious\n"


@pytest.mark.parametrize("name", [runs.CONFIG, runs.EPISODES, runs.STATUS, runs.CLUSTERS])
def test_analysis_reads_nothing_through_a_link(tmp_path, name):
    from xaer.analysis.results import load_run
    from xaer.analysis.summary import read_cluster_shares

    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    _plant(run_dir, name, tmp_path)
    with pytest.raises(runs.LinkError, match="is a symbolic link"):
        load_run(run_dir)
        read_cluster_shares(run_dir)
