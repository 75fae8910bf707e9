"""xaer grid: the plan of runs, skipping complete runs, resuming interrupted ones."""

import sys
import time
from pathlib import Path

import pytest

from xaer.commands.grid import main, parse_seeds
from xaer.grid import local
from xaer.grid.local import (
    Progress,
    auto_algos,
    machine_plan,
    plan,
    run_grid,
    steps_left,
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
            "--root", str(root), "--set", "learning_starts=256"]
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


def test_workers_auto_prints_the_plan_and_the_steps_left(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("os.cpu_count", lambda: 4)
    root = tmp_path / "g"
    argv = ["--tasks", "xaer/GraphDrive-Easy-v0", "--algos", "sac", "--variants", "baseline",
            "--seeds", "3", "--steps", "1e6", "--workers", "auto", "--root", str(root),
            "--dry-run"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "plan: 3 run(s) to do, 3 worker(s) × 1 torch thread(s) on 4 core(s)" in out
    assert f"3 runs under {root}, 3,000,000 env steps to go" in out
    assert "projected wall time" not in out  # nothing measured, nothing projected
    assert main([*argv[:-3], "--root", str(root), "--workers", "auto", "--set", "threads=2",
                 "--dry-run"]) == 0
    assert "2 worker(s) × 2 torch thread(s)" in capsys.readouterr().out


def test_steps_left_counts_what_each_run_has_done(tmp_path):
    grid = plan(["xaer/GridDrive-Easy-v0"], ["dqn"], ["baseline"], [0, 1], 2_000_000, tmp_path)
    assert steps_left(grid) == 4_000_000
    grid[0].run_dir.mkdir(parents=True)
    runs.write_status(grid[0].run_dir, 1_500_000, 2_000_000, complete=False)
    assert steps_left(grid) == 2_500_000
    assert not hasattr(local, "REFERENCE_RATES")  # no other machine's rates


class Clock:
    """A monotonic clock the test moves by hand."""

    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


def _episodes(run_dir, *steps):
    run_dir.mkdir(exist_ok=True)
    (run_dir / runs.EPISODES).write_text(
        "step,return,length\n" + "".join(f"{s},1,5\n" for s in steps))


def test_the_grid_projects_its_time_from_its_own_measured_rates(tmp_path):
    """No projection before CALIBRATION_S; then the steps every unfinished run has left at
    the running runs' rates (each measured from its learning_starts on), side by side."""
    grid = plan(["xaer/GridDrive-Easy-v0"], ["dqn"], ["baseline", "how", "why"], [0], 100_000,
                tmp_path, {"learning_starts": 1000})
    said = []
    progress = Progress(3, 0, live=False, workers=2)
    progress.clock = clock = Clock()
    progress.report = said.append
    progress.expect(grid)
    with progress:
        first, second, third = (cell.run_dir for cell in grid)
        progress.start(first, 100_000)
        progress.start(second, 100_000)
        _episodes(first, 500)  # collecting, before learning_starts: not timed
        _episodes(second, 2000)
        progress.readings()
        clock.now += 10
        _episodes(first, 1000)  # reaches learning_starts: timed from here
        _episodes(second, 2000, 12_000)  # 1,000 steps/s
        progress.readings()
        assert progress.projection() is None  # the grid has not been timed long enough yet
        clock.now += progress.CALIBRATION_S
        _episodes(first, 1000, 61_000)  # 1,000 steps/s since it began learning
        _episodes(second, 2000, 72_000)
        seconds, rate = progress.projection()
        # left: 39,000 + 28,000 + 100,000 (the third, queued) at 2 x 1,000 steps/s
        assert rate == pytest.approx(2000.0)
        assert seconds == pytest.approx(167_000 / 2000.0)
        progress._announce()
        assert said == ["projected wall time: about 1 min left, at 2,000 env steps/s (2 "
                        "worker(s)) measured over the grid's first 1 min on this machine"]
        progress._announce()
        assert len(said) == 1  # once
        assert "(grid: about 1 min left)" in progress.line()
        progress.finish(first)
        progress.finish(second)
        progress.start(third, 100_000)
        assert progress.projection() is None  # the running run has no rate yet


def test_the_bar_of_runs_done_ends_full(tmp_path):
    """The last runs' outcomes reach the bar of runs done when the grid ends, even when its
    thread drew for the last time before they finished."""
    import io

    out = io.StringIO()
    progress = Progress(2, 60, live=True, file=out)
    progress.POLL = 3600.0  # the thread never draws again
    a, b = tmp_path / "a", tmp_path / "b"
    with progress:
        progress.start(a, 100)
        progress.start(b, 100)
        progress.draw()
        progress.finish(a)
        progress.finish(b)
    text = out.getvalue()
    assert "runs done:   0%" in text and "0/2" in text
    last = text[text.rindex("runs done"):].split("\r")[0].split("\n")[0]
    assert last.startswith("runs done: 100%") and "2/2" in last


def test_a_grid_that_would_learn_nothing_is_refused(tmp_path, capsys):
    argv = ["--tasks", "CartPole-v1", "--algos", "dqn", "--variants", "baseline", "--steps",
            "2000", "--root", str(tmp_path / "g")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "CartPole-v1__dqn__baseline__seed0: total_steps 2,000 ends before learning_starts " \
           "16,384" in err and "--set learning_starts=N" in err
    assert not (tmp_path / "g").exists()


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
    from xaer.grid.local import Progress

    run_dir = tmp_path / "r"
    run_dir.mkdir()
    assert runs.last_episode_step(run_dir) == 0
    (run_dir / runs.EPISODES).write_text("step,return,length\n100,1,5\n2500,1,5\n")
    assert runs.last_episode_step(run_dir) == 2500
    progress = Progress(3, 0)
    progress.start(run_dir, 10_000)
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
