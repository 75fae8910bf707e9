"""Run folders from anyone (docs/training.md, "what is safe to open"), under a memory limit:
one writer per run (and per grid root), nothing opened through a link, bounded readers, rows
never merged, status by schema, one-line errors, full disks, signals, resume settings."""

import json
import os
import re
import shutil

import pytest

from xaer.commands.grid import main as grid_main
from xaer.commands.train import main as train_main
from xaer.training import checkpoints, runs
from xaer.training.builders import TrainError
from xaer.training.train import resume, run_one, train

from .test_train import cartpole as train_cartpole


@pytest.fixture(autouse=True)
def _memory_bounded(memory_limit):
    """Every test here runs within 1,536 MB of address space above the process's own (the
    bomb tests within far less): a reader that expanded a hostile file would fail here."""
    with memory_limit(1536):
        yield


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
    assert runs.read_status(run_dir).steps_done == 200  # nothing written meanwhile
    resume(run_dir)  # the lock is free again
    assert runs.is_complete(run_dir)


def test_a_grid_cell_never_clears_a_run_another_process_is_training(tmp_path):
    """A run started by another process (config.yaml written, no checkpoint yet) is what
    run_one clears and restarts once that process has stopped, and never while it holds the
    folder; a run of other settings is replaced under the same rule."""
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    shutil.rmtree(checkpoints.checkpoint_path(run_dir).parent)  # as if stopped before the first one
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    for config in (cartpole(), cartpole(seed=0, buffer_size=2048)):
        with runs.run_lock(run_dir, "train or resume"), pytest.raises(runs.RunBusyError):
            run_one(config, run_dir, force=True)
        assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()} == before
    assert run_one(cartpole(), run_dir) == "trained, complete"  # the folder is free again
    assert runs.is_complete(run_dir)


def test_a_second_grid_on_the_same_root_is_refused(tmp_path, capsys):
    argv = ["--tasks", "CartPole-v1", "--algos", "dqn", "--variants", "baseline", "--seeds", "1",
            "--steps", "1e3", "--root", str(tmp_path), "--set", "learning_starts=256"]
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


@pytest.mark.parametrize("where", ["evaluation-run.csv", "run/evaluation.csv"])
def test_evaluate_writes_no_evaluation_csv_through_a_link(tmp_path, capsys, monkeypatch,
                                                          where):
    """A link where evaluate writes by default (the working directory's
    evaluation-<run>.csv) is refused, and so is one where older versions wrote (the run
    folder's evaluation.csv: a run folder holding a link is refused as a whole)."""
    from xaer.commands.evaluate import main as evaluate_main

    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    victim = tmp_path / "victim"
    victim.write_text("precious\n")
    (tmp_path / where).symlink_to(victim)
    monkeypatch.chdir(tmp_path)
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


def _cli(argv, capsys):
    """``xaer ARGV``'s exit status and its stderr; a SystemExit counts as the status."""
    from xaer.commands import main as xaer_main

    try:
        status = xaer_main(argv)
    except SystemExit as stop:
        status = stop.code
    return status, capsys.readouterr().err


def _commands(run_dir, tmp_path):
    return [["score", str(run_dir)], ["table", str(run_dir)],
            ["plot", str(run_dir), "--out", str(tmp_path / "curve.png")],
            ["evaluate", str(run_dir), "--episodes", "1", "--out",
             str(tmp_path / "evaluation.csv")],
            ["render", "--policy", str(run_dir), "--out", str(tmp_path / "frames/")],
            ["train", "--resume", str(run_dir)]]


BILLION_LAUGHS = ("env_kwargs: {a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol], "
                  + ", ".join(f"{chr(98 + i)}: &{chr(98 + i)} [" + ", ".join(
                      [f"*{chr(97 + i)}"] * 9) + "]" for i in range(8)) + "}\n")


def test_a_yaml_alias_bomb_is_refused_by_every_command(tmp_path, memory_limit, capsys):
    """config.yaml with nested aliases (9^9 strings from 600 bytes): every command that reads
    it refuses the aliases in one line, within 300 MB of its baseline."""
    run_dir = train(cartpole(total_steps=200), tmp_path / "run")
    for argv in _commands(run_dir, tmp_path):  # each works on the real folder, and warms up
        assert _cli(argv, capsys)[0] == 0, argv
    text = (run_dir / runs.CONFIG).read_text()
    assert "env_kwargs: {}\n" in text and len(BILLION_LAUGHS) < 700
    (run_dir / runs.CONFIG).write_text(text.replace("env_kwargs: {}\n", BILLION_LAUGHS))
    for argv in _commands(run_dir, tmp_path):
        with memory_limit(300):
            status, err = _cli(argv, capsys)
        assert status == 2, argv
        assert "aliases (*name) are not accepted" in err and err.count("\n") == 1, (argv, err)


def test_a_pickle_memo_bomb_in_a_checkpoint_is_refused(tmp_path, memory_limit, capsys):
    """A checkpoint whose config.env_kwargs is one list referred to twice at each of 40
    levels (2^40 strings once expanded, a few KB on disk), with a valid checksum: refused
    before anything copies or prints it."""
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    payload = checkpoints.load_checkpoint(run_dir)
    bomb = ["lol"]
    for _ in range(40):
        bomb = [bomb, bomb]
    payload["config"]["env_kwargs"] = {"k": bomb}
    checkpoints.save_checkpoint(run_dir, {k: v for k, v in payload.items()
                                   if k not in ("format", "version")})
    with memory_limit(300):
        with pytest.raises(runs.CheckpointError, match="refers to one container from several"):
            resume(run_dir)
        for argv in _commands(run_dir, tmp_path)[3:]:
            status, err = _cli(argv, capsys)
            assert status in (1, 2) and "refers to one container" in err, (argv, err)


@pytest.mark.parametrize("record", ["data.pkl", "storage"])
def test_a_deflated_record_is_refused_unread(tmp_path, memory_limit, record):
    """A checkpoint whose pickle or largest storage record is deflated from 512 MB more
    (0.5 MB more file, a valid checksum): torch inflates the pickle whole; xaer refuses either
    from the archive's directory, unread."""
    import hashlib
    import io
    import zipfile

    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    path = checkpoints.checkpoint_path(run_dir)
    data = path.read_bytes().partition(b"\n")[2]
    crafted = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as src, \
            zipfile.ZipFile(crafted, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as dst:
        records = [info for info in src.infolist() if "/data/" in info.filename]
        biggest = max(records, key=lambda info: info.file_size).filename
        if record == "data.pkl":
            biggest = next(i.filename for i in src.infolist() if i.filename.endswith(record))
        for info in src.infolist():
            if info.filename == biggest:  # the record, then 512 MB of zeros, deflated
                with dst.open(biggest, "w", force_zip64=True) as f:
                    f.write(src.read(biggest))
                    for _ in range(512):
                        f.write(bytes(1 << 20))
            else:
                dst.writestr(info, src.read(info), zipfile.ZIP_STORED)
    body = crafted.getvalue()
    assert len(body) < len(data) + (1 << 20)
    path.write_bytes(checkpoints.HEADER + hashlib.sha256(body).hexdigest().encode() + b"\n" + body)
    with memory_limit(300), pytest.raises(runs.CheckpointError, match="compressed entry"):
        checkpoints.load_checkpoint(run_dir)


def test_a_checkpoint_larger_than_the_memory_left_is_refused_unread(tmp_path, monkeypatch):
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    monkeypatch.setattr(checkpoints.folder_io, "available_memory", lambda: 3000)
    with pytest.raises(runs.CheckpointError, match="more than 1/3 of the memory this machine"):
        checkpoints.load_checkpoint(run_dir)


def _crashed_past_its_checkpoint(tmp_path):
    """A run stopped at 400 whose episodes.csv then gained rows past its checkpoint, as a run
    that went on and was killed before the next checkpoint leaves it."""
    run_dir = train(cartpole(total_steps=800), tmp_path / "run", stop_at=400)
    with open(run_dir / runs.EPISODES, "a") as f:
        f.write("404,11,11\n" * 30)
    return run_dir


def _lose_a_row(run_dir):
    """Drop an early row of episodes.csv whose length is no multiple of the 10 bytes of the
    rows after the checkpoint, so that the recorded cut lands inside a row."""
    lines = (run_dir / runs.EPISODES).read_text().splitlines(keepends=True)
    lost = next(i for i in range(1, len(lines)) if len(lines[i]) % 10)
    (run_dir / runs.EPISODES).write_text("".join(lines[:lost] + lines[lost + 1:]))


def _change_a_row(run_dir):
    """Change one digit of the first row's return (the file keeps its length)."""
    path = run_dir / runs.EPISODES
    header, first, rest = path.read_text().split("\n", 2)
    step, ret, length = first.split(",")[:3]
    ret = ret[:-1] + str((int(ret[-1]) + 1) % 10)
    path.write_text("\n".join([header, ",".join([step, ret, length, *first.split(",")[3:]]),
                               rest]))


def _drop_prefix_records(run_dir):
    """Rewrite the latest checkpoint as xaer wrote them before they recorded row counts and
    digests."""
    payload = checkpoints.load_checkpoint(run_dir)
    checkpoints.save_checkpoint(run_dir, {k: v for k, v in payload.items()
                                   if k not in ("format", "version", "log_prefixes")})


def test_resume_refuses_a_cut_inside_a_row(tmp_path):
    """Rows lost before the checkpoint's byte offset: cutting there would merge two rows (a
    19-field row that score would take); refused, naming the file, the file untouched; the
    same for a checkpoint from before the prefix records."""
    for old in (False, True):
        run_dir = _crashed_past_its_checkpoint(tmp_path / str(old))
        if old:
            _drop_prefix_records(run_dir)
        _lose_a_row(run_dir)
        before = (run_dir / runs.EPISODES).read_bytes()
        with pytest.raises(runs.CheckpointError, match=r"episodes\.csv: the checkpoint's cut at "
                                                       r"byte [\d,]+ falls inside a row"):
            resume(run_dir)
        assert (run_dir / runs.EPISODES).read_bytes() == before


def test_resume_refuses_a_prefix_other_than_the_checkpoint_s(tmp_path):
    """A row changed before the cut (the cut still on a row boundary): the checkpoint's row
    count and SHA-256 of the kept prefix do not match; refused. A checkpoint without those
    records has the boundary check only and resumes (docs/training.md)."""
    run_dir = _crashed_past_its_checkpoint(tmp_path / "new")
    _change_a_row(run_dir)
    with pytest.raises(runs.CheckpointError, match=r"episodes\.csv: its first [\d,]+ bytes are "
                                                   r"not the \d+ rows the checkpoint recorded"):
        resume(run_dir)
    run_dir = _crashed_past_its_checkpoint(tmp_path / "old")
    _drop_prefix_records(run_dir)
    _change_a_row(run_dir)
    resume(run_dir)
    assert runs.is_complete(run_dir)


def test_analysis_refuses_a_merged_row(tmp_path):
    from xaer.analysis.results import load_run

    run_dir = train(cartpole(), tmp_path / "run", stop_at=400)
    lines = (run_dir / runs.EPISODES).read_text().splitlines(keepends=True)
    lines[2] = lines[2].rstrip("\n") + lines.pop(3)  # two rows merged into one
    (run_dir / runs.EPISODES).write_text("".join(lines))
    with pytest.raises(ValueError, match=r"episodes\.csv, line 3: 5 fields where the header "
                                         r"has 3"):
        load_run(run_dir)


def test_prefix_records_hold_across_resumes(tmp_path):
    run_dir = train(cartpole(total_steps=800), tmp_path / "run", stop_at=200)
    resume(run_dir, stop_at=400)
    resume(run_dir, stop_at=600)
    payload = checkpoints.load_checkpoint(run_dir)
    rows = len((run_dir / runs.EPISODES).read_text().splitlines()) - 1
    assert payload["log_prefixes"]["episodes"]["rows"] == rows
    resume(run_dir)
    assert runs.is_complete(run_dir)


def _edit_status(run_dir, **fields):
    status = json.loads((run_dir / runs.STATUS).read_text())
    (run_dir / runs.STATUS).write_text(json.dumps({**status, **fields}))


@pytest.mark.parametrize("fields,message", [
    ({"complete": "false"}, r"it needs a boolean complete \(true or false\), got 'false'"),
    ({"complete": True}, r"complete is true but steps_done is 200 of total_steps 400"),
    ({"steps_done": -4}, r"it needs a non-negative integer steps_done, got -4"),
    ({"steps_done": 2.5e2}, r"it needs a non-negative integer steps_done, got 250.0"),
    ({"total_steps": 20_000}, r"total_steps is 20,000 but the run's config.yaml says 400"),
    ({"provenance": {"cpu": "x"}}, r"it needs a list of objects as provenance"),
    ({"provenance": ["x"]}, r"it needs a list of objects as provenance"),
])
def test_status_is_read_by_schema(tmp_path, capsys, fields, message):
    """status.json's fields checked by type and against each other and the config, by resume
    and by every analysis command (table --complete-only counted a string "false" as
    complete; complete: true at 200 of 400 steps made --resume print complete, exit 0)."""
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    _edit_status(run_dir, **fields)
    with pytest.raises(runs.CheckpointError, match=message):
        resume(run_dir)
    assert _cli(["train", "--resume", str(run_dir)], capsys)[0] == 2
    for argv in (["table", str(run_dir), "--complete-only"], ["score", str(run_dir)]):
        status, err = _cli(argv, capsys)
        assert status == 2 and re.search(message, err) and err.count("\n") == 1, (argv, err)


def test_a_status_complete_ahead_of_its_checkpoint_is_refused(tmp_path, capsys):
    """steps_done and complete rewritten together (consistent by themselves): resume
    compares them with the checkpoint."""
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    _edit_status(run_dir, steps_done=400, complete=True)
    with pytest.raises(runs.CheckpointError, match=r"status.json says the run is complete, "
                                                   r"but its checkpoint is at step 200 of 400"):
        resume(run_dir)
    status, err = _cli(["train", "--resume", str(run_dir)], capsys)
    assert status == 2 and "but its checkpoint is at step 200" in err


SMALL_RUN = ["--env", "CartPole-v1", "--algo", "dqn", "--steps", "400", "--num-envs", "4",
             "--buffer-size", "1024", "--learning-starts", "128", "--batch-size", "32",
             "--train-every", "16", "--threads", "1", "--tensorboard", "false",
             "--progress", "false"]


@pytest.mark.parametrize("option,message", [
    (["--agent", "hidden_sizes=[100000000]"], r"hidden_sizes \[100000000\] alone"),
    (["--buffer-size", "1e11"], r"buffer_size 100000000000 alone"),
    (["--num-envs", "1e7"], r"num_envs must be at most 65,536"),
    (["--threads", "100000"], r"threads 100,000 is more than this machine's \d+ cores"),
    (["--steps", "-5"], r"total_steps must be >= 1, got -5"),
    (["--stop-at", "-5"], r"--stop-at must be a non-negative whole number of steps"),
])
def test_sizes_are_checked_before_anything_is_allocated(tmp_path, capsys, memory_limit,
                                                        option, message):
    """Networks of 10^8 units, 10^11 buffer slots, 10^7 envs, 10^5 threads: one line naming
    the field (a RuntimeError, MemoryError or libgomp abort before), within 500 MB."""
    argv = [*SMALL_RUN, "--run-dir", str(tmp_path / "run"), *option]
    with memory_limit(500):
        status = train_main(argv)
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and re.search(message, err), err
    assert not (tmp_path / "run" / runs.CONFIG).exists()


@pytest.mark.parametrize("delay", [1.0, 2.5])
def test_ctrl_c_while_starting_is_one_line(tmp_path, delay):
    """SIGINT while the command imports torch and builds its run: exit status 130, one line,
    no traceback (later, the loop's own handler stops with a checkpoint: exit status 0;
    before, in Python's import of xaer itself, Python's own traceback: docs/training.md)."""
    import signal
    import subprocess
    import sys
    import time

    process = subprocess.Popen([sys.executable, "-m", "xaer", "train", *SMALL_RUN,
                                "--run-dir", str(tmp_path / "run")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=120)
    assert "Traceback" not in err, err
    # 130, or killed by SIGINT (what a shell also reports as 130): CPython ends a process by
    # SIGINT when an interrupt passed through code run by PyRun_* (torch's import does), even
    # once caught
    assert process.returncode in (0, 130, -signal.SIGINT), (process.returncode, err)
    if process.returncode != 0:
        assert err.strip().splitlines()[-1].startswith("xaer train: interrupted")


def _disk_full_for(monkeypatch, suffix, code):
    """Make ``os.fsync`` fail with ``code`` (ENOSPC, EFBIG) for files whose name ends with
    ``suffix``, as a full disk does when the data reaches it."""
    import errno as errnos

    real = os.fsync

    def fsync(fd):
        if os.readlink(f"/proc/self/fd/{fd}").endswith(suffix):
            raise OSError(code, os.strerror(code))
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return errnos.errorcode[code]


@pytest.mark.parametrize("code", [28, 27])  # ENOSPC, EFBIG
@pytest.mark.parametrize("suffix", ["latest.pt.tmp", "status.json.tmp", "episodes.csv"])
def test_a_full_disk_names_the_file_and_leaves_no_temporary(tmp_path, monkeypatch, capsys,
                                                            code, suffix):
    """A write that fails (monkeypatched fsync raising ENOSPC or EFBIG): the error names the
    file, exit status 1; no temporary file stays behind; the last good checkpoint is intact
    and the run resumes once the disk has room."""
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    good = checkpoints.checkpoint_path(run_dir).read_bytes()
    with monkeypatch.context() as patch:
        _disk_full_for(patch, suffix, code)
        with pytest.raises(OSError, match=rf"\[Errno {code}\] .* writing {run_dir}/\S*{suffix}"):
            resume(run_dir)
        assert train_main(["--resume", str(run_dir)]) == 1
    err = capsys.readouterr().err
    assert f"[Errno {code}]" in err and suffix in err and err.count("\n") == 1, err
    assert not list(run_dir.rglob("*.tmp"))
    assert checkpoints.checkpoint_path(run_dir).read_bytes() == good
    resume(run_dir)
    assert runs.is_complete(run_dir)


def test_temporaries_left_by_a_killed_write_are_removed_at_the_next_start(tmp_path):
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    (run_dir / (runs.STATUS + ".tmp")).write_text("{")
    (checkpoints.checkpoint_path(run_dir).parent / "latest.pt.tmp").write_bytes(bytes(1 << 20))
    resume(run_dir)
    assert not list(run_dir.rglob("*.tmp")) and runs.is_complete(run_dir)


def _started(run_dir):
    path = run_dir / runs.EPISODES
    return path.is_file() and path.stat().st_size > 200


def _wait_for(condition, timeout=120.0):
    import time

    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.2)


def test_sigterm_stops_a_run_as_ctrl_c_does(tmp_path):
    """SIGTERM (a scheduler's stop, `kill`) stops the loop at its next step with a
    checkpoint and prints the command that continues the run (it used to kill the run
    without either)."""
    import signal
    import subprocess
    import sys

    run_dir = tmp_path / "run"
    argv = [arg if arg != "400" else "100000" for arg in SMALL_RUN]
    process = subprocess.Popen([sys.executable, "-m", "xaer", "train", *argv, "--run-dir",
                                str(run_dir)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    _wait_for(lambda: _started(run_dir))
    process.send_signal(signal.SIGTERM)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 0 and "Traceback" not in err, err
    assert f"stopped; continue with: xaer train --resume {run_dir}" in out
    status = runs.read_status(run_dir)
    assert not status.complete and 0 < status.steps_done < 100_000
    assert checkpoints.load_checkpoint(run_dir)["loop"]["steps_done"] == status.steps_done


def _gone(pid):
    """Whether process ``pid`` has exited (a zombie nobody reaps counts as exited)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return any(line.split()[1:2] == ["Z"] for line in f if line.startswith("State:"))
    except FileNotFoundError:
        return True


def test_grid_workers_stop_when_their_grid_dies(tmp_path):
    """kill -9 of a grid's parent process: its workers get SIGTERM from the kernel
    (PR_SET_PDEATHSIG), checkpoint and exit, instead of training on unowned."""
    import signal
    import subprocess
    import sys

    root = tmp_path / "g"
    run_dir = root / "CartPole-v1__dqn__baseline__seed0"
    grid = subprocess.Popen(
        [sys.executable, "-m", "xaer", "grid", "--tasks", "CartPole-v1", "--algos", "dqn",
         "--variants", "baseline", "--seeds", "1", "--steps", "1e6", "--workers", "2",
         "--root", str(root), "--progress-every", "0", "--set", "num_envs=4",
         "--set", "buffer_size=512", "--set", "learning_starts=128", "--set", "batch_size=32",
         "--set", "train_every=4", "--set", "tensorboard=false", "--set", "threads=1",
         "--set", "agent={hidden_sizes: [16]}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(lambda: _started(run_dir))
    worker = int((run_dir / runs.LOCK).read_text())
    assert worker != grid.pid
    grid.send_signal(signal.SIGKILL)
    grid.wait()
    _wait_for(lambda: _gone(worker), timeout=60)
    assert checkpoints.has_checkpoint(run_dir)
    status = runs.read_status(run_dir)
    assert not status.complete and status.steps_done > 0


def test_a_run_killed_in_its_first_checkpoint_write_is_trained_again(tmp_path, capsys):
    """config.yaml written, the first checkpoint not (killed while writing it): train
    names the command, and --resume trains the run from step 0, giving the same run."""
    whole = train(cartpole(), tmp_path / "whole")
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    shutil.rmtree(checkpoints.checkpoint_path(run_dir).parent)
    checkpoints.checkpoint_path(run_dir).parent.mkdir()
    (checkpoints.checkpoint_path(run_dir).parent / "latest.pt.tmp").write_bytes(b"half a checkp")
    with pytest.raises(TrainError, match=rf"stopped before its first checkpoint; xaer train "
                                         rf"--resume {run_dir} trains it again from step 0"):
        train(cartpole(), run_dir)
    assert train_main(["--resume", str(run_dir)]) == 0
    assert "400 of 400 steps, complete" in capsys.readouterr().out
    for name in (runs.EPISODES, runs.CLUSTERS):
        assert (run_dir / name).read_bytes() == (whole / name).read_bytes()
    assert [e["from_step"] for e in runs.read_status(run_dir).provenance] == [0, 0]


def test_a_changed_config_is_refused_naming_the_fields(tmp_path):
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    path = run_dir / runs.CONFIG
    text = path.read_text()
    assert "train_every: 16\n" in text and "  gamma: 0.99\n" in text
    path.write_text(text.replace("train_every: 16\n", "train_every: 32\n")
                    .replace("  gamma: 0.99\n", "  gamma: 0.9\n"))
    with pytest.raises(runs.CheckpointError, match=r"another config than \S+config.yaml "
                                                   r"\(train_every: 16 → 32; agent.gamma: "
                                                   r"0.99 → 0.9\)"):
        resume(run_dir)


def _saves(monkeypatch):
    """The steps of the checkpoints written from now on."""
    steps = []
    real = checkpoints.save_checkpoint

    def save(run_dir, state):
        steps.append(int(state["loop"]["steps_done"]))
        return real(run_dir, state)

    monkeypatch.setattr(checkpoints, "save_checkpoint", save)
    return steps


def test_run_settings_change_on_resume_and_are_recorded(tmp_path, capsys, monkeypatch):
    """threads, progress, tensorboard and the intervals may change on resume (flags or a
    config.yaml edited in them); config.yaml and the resume's provenance entry say so. Other
    fields, and another device, are refused naming them."""
    run_dir = train(cartpole(total_steps=800), tmp_path / "run", stop_at=200)
    with pytest.raises(SystemExit):
        train_main(["--resume", str(run_dir), "--seed", "3"])
    assert "--resume takes the run's own config" in capsys.readouterr().err
    assert train_main(["--resume", str(run_dir), "--device", "meta"]) == 2
    assert "device: " in capsys.readouterr().err
    steps = _saves(monkeypatch)
    assert train_main(["--resume", str(run_dir), "--stop-at", "400", "--log-interval", "100",
                       "--checkpoint-interval", "100"]) == 0
    assert steps == [300, 400]
    config = runs.read_config(run_dir)
    assert (config.log_interval, config.checkpoint_interval) == (100, 100)
    entry = runs.read_status(run_dir).provenance[-1]
    assert entry["settings"] == {"log_interval": [200, 100], "checkpoint_interval": [200, 100]}
    assert runs.read_metrics(run_dir)["step"].tolist() == [200, 300, 400]
    path = run_dir / runs.CONFIG  # by hand, as if a resume died before its checkpoint
    path.write_text(path.read_text().replace("log_interval: 100", "log_interval: 200"))
    resume(run_dir)
    assert runs.read_status(run_dir).provenance[-1]["settings"] == {"log_interval": [100,
                                                                                        200]}
    assert runs.is_complete(run_dir)


def test_no_checkpoint_is_written_twice(tmp_path, monkeypatch):
    """A checkpoint at stop_at is written once, not again by the stop; a resumed run writes
    its next one at the next interval, not a vector step after the checkpoint."""
    steps = _saves(monkeypatch)
    run_dir = train(cartpole(total_steps=800), tmp_path / "run", stop_at=200)
    assert steps == [200]
    resume(run_dir)
    assert steps == [200, 400, 600, 800]
