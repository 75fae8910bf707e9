"""xaer bench train: a smoke run with tiny budgets (no timing asserted) and its report."""

import pytest

from xaer.bench.train import Measurement, main, report


def test_report_ratios_and_projection():
    ms = [Measurement("XADQN HOW+WHY", "dqn", "xaer/GridDrive-Hard-v0", 30_000, 1.0, 40_000.0),
          Measurement("SB3 DQN", "dqn", "xaer/GridDrive-Hard-v0", 1_000, 1.0)]
    lines = report(ms).splitlines()
    assert lines[2] == "| GridDrive-Hard-v0 | XADQN HOW+WHY | 30,000 | 30.0x | 40,000 | 0.4 h |"
    assert lines[3] == "| GridDrive-Hard-v0 | SB3 DQN | 1,000 | 1.0x | - | 11.1 h |"


def test_smoke(capsys):
    pytest.importorskip("stable_baselines3")
    argv = ["--algos", "dqn", "--xaer-steps", "256", "--sb3-steps", "128",
            "--learning-starts", "256", "--num-envs", "64", "--threads", "1", "--repeats", "2"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    for name in ("XADQN HOW+WHY", "XADQN HOW+WHY, expected-value head", "SB3 DQN"):
        assert f"| GridDrive-Hard-v0 | {name} |" in out


def test_bad_algos():
    with pytest.raises(SystemExit):
        main(["--algos", "ppo"])
