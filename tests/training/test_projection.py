"""A run starts by printing its budget and, once it has been timed on this machine, its
projected wall time."""

import re

import pytest

from xaer.commands.train import main
from xaer.training import projection
from xaer.training.projection import WallClock, budget_line, clock_text
from xaer.training.train import resume, train

from .test_train import cartpole

PROJECTED = re.compile(r"projected wall time: (.+) to step 1,200 \((.+) left\), at ([\d,]+) env "
                       r"steps/s measured over (.+) of learning on this machine")


def test_a_run_prints_its_budget_then_its_measured_projection(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(projection, "CALIBRATION_S", 0.0)
    train(cartpole(progress=True), tmp_path / "run")
    err = capsys.readouterr().err
    lines = [line.strip("\r") for line in err.replace("\r", "\n").splitlines()]
    budget = [line for line in lines if line.startswith("budget:")]
    assert budget == ["budget: 1,200 env steps; 4 env(s), learning from step 128; the projected "
                      "wall time follows after 0 s of learning on this machine"]
    found = [PROJECTED.search(line) for line in lines if "projected wall time:" in line]
    assert len(found) == 1 and found[0], err  # printed once
    assert int(found[0].group(3).replace(",", "")) > 0  # this run's own rate
    assert err.index("budget:") < err.index("projected wall time:")


def test_a_resumed_run_says_how_far_it_is_and_quiet_runs_say_nothing(tmp_path, capsys):
    run_dir = train(cartpole(), tmp_path / "run", stop_at=400)  # progress false: silent
    assert "budget" not in capsys.readouterr().err
    resume(run_dir, settings={"progress": True}, stop_at=800)
    assert ("budget: 1,200 env steps, 400 done, this stretch to step 800 (stop_at); 4 env(s), "
            "learning;") in capsys.readouterr().err


def test_the_command_line_names_the_default_budget(tmp_path, capsys):
    config = cartpole(total_steps=40_000_000)
    assert budget_line(config, 0, 40_000_000).startswith(
        "budget: 40,000,000 env steps (the default, the paper's budget: --steps sets it); ")
    argv = ["--env", "CartPole-v1", "--algo", "dqn", "--replay", "per", "--steps", "200",
            "--num-envs", "4", "--buffer-size", "256", "--learning-starts", "64",
            "--batch-size", "32", "--tensorboard", "false", "--run-dir", str(tmp_path / "r")]
    assert main(argv) == 0
    assert "budget: 200 env steps; 4 env(s), learning from step 64;" in capsys.readouterr().err


def test_a_run_that_never_learns_is_timed_collecting(monkeypatch):
    config = cartpole(total_steps=100, learning_starts=256)
    assert "no gradient step before step 100 (learning_starts 256)" in budget_line(config, 0, 100)
    said = []
    clock = WallClock(config, 0, 100, write=said.append)
    monkeypatch.setattr(projection, "CALIBRATION_S", 0.0)
    for steps in (4, 8, 12):
        clock.tick(steps)
    assert len(said) == 1 and "to step 100" in said[0] and "of collecting" in said[0]


@pytest.mark.parametrize(("seconds", "text"), [(0.4, "0 s"), (42, "42 s"), (420, "7 min"),
                                               (3 * 3600 + 300, "3 h 05 min"),
                                               (52 * 3600, "2 d 4 h")])
def test_clock_text(seconds, text):
    assert clock_text(seconds) == text
