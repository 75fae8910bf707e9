"""The learning evidence (``xaer.bench.learning_evidence``). Slow (``-m slow``): DQN on CartPole-v1,
SAC and TD3 on Pendulum-v1 reach their targets, each run beside Stable-Baselines3 with the
zoo's tuned settings on the same budget and seed. Fast: the command's argument checks, the
evaluation and the table."""

from pathlib import Path

import numpy as np
import pytest
import torch

from xaer.bench.learning_evidence import TASKS, compare, table


@pytest.mark.slow
@pytest.mark.parametrize("name", list(TASKS))
def test_reaches_target_beside_sb3(name: str, tmp_path: Path) -> None:
    threads = torch.get_num_threads()
    try:
        row = compare(name, seed=0, run_root=tmp_path, threads=1)
    finally:
        torch.set_num_threads(threads)
    print("\n" + table([row]))
    assert row["xaer"]["eval_mean"] >= TASKS[name].target


def test_evidence_command_rejects_bad_arguments(capsys: pytest.CaptureFixture) -> None:
    from xaer.commands.bench_evidence import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--tasks", "dqn-atari"])
    assert exit_info.value.code == 2
    assert "unknown task(s) ['dqn-atari']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--seeds", "zero"])
    assert "--seeds must be comma-separated integers" in capsys.readouterr().err


def test_evaluation_and_table() -> None:
    from xaer.bench.learning_evidence import EVAL_EPISODES, evaluate

    returns = evaluate(lambda obs: np.zeros(len(obs), np.int64), "CartPole-v1")
    # Always pushing left ends a CartPole episode after a handful of steps, every time.
    assert returns.shape == (EVAL_EPISODES,) and (returns > 5).all() and (returns < 20).all()
    np.testing.assert_array_equal(
        returns, evaluate(lambda obs: np.zeros(len(obs), np.int64), "CartPole-v1"))
    row = {"task": "dqn-cartpole", "seed": 0, "steps": 50_000, "target": 475.0,
           "xaer": {"eval_mean": 500.0, "eval_std": 0.0, "train_last10": 480.0, "seconds": 10},
           "sb3": {"eval_mean": 490.5, "eval_std": 2.25, "train_last10": 470.0, "seconds": 12}}
    assert table([row]).splitlines()[-1] == (
        "| dqn-cartpole | 0 | 50,000 | 475 | 500.0 ± 0.0 | 490.5 ± 2.2 | 480.0 | 470.0 | 10 | 12 |"
    )
