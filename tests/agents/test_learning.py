"""Learning checks. Fast: XADQN with the one-cluster scheme ("none") follows exactly the same
learning curve as DQN with PrioritizedReplayBuffer. Slow (``-m slow``): DQN on CartPole-v1,
SAC and TD3 on Pendulum-v1 reach their targets, each run beside Stable-Baselines3 with the
zoo's tuned settings on the same budget and seed (see ``xaer.agents.evidence``)."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from xaer.agents import make_agent
from xaer.agents.evidence import TASKS, compare, table
from xaer.replay import PrioritizedReplayBuffer, XAReplayBuffer


def dqn_per_curve(buffer_kind: str, steps: int = 600) -> tuple[list[float], list[np.ndarray]]:
    """Episode returns and every TD error of a short DQN run on CartPole with PER."""
    env = gym.make("CartPole-v1")
    agent = make_agent("dqn", env.observation_space, env.action_space, seed=3,
                       hidden_sizes=(32,), epsilon_decay_steps=300, target_update_interval=50,
                       v_min=0.0, v_max=50.0)
    if buffer_kind == "per":
        buffer = PrioritizedReplayBuffer(env.observation_space, env.action_space, 512, seed=3)
    else:
        buffer = XAReplayBuffer(env.observation_space, env.action_space, 512, scheme="none",
                                seed=3)
    obs, _ = env.reset(seed=3)
    returns, episode_return, td_errors = [], 0.0, []
    for step in range(steps):
        action = agent.act(obs[None], step)
        next_obs, reward, terminated, truncated, _ = env.step(int(action[0]))
        buffer.add(obs[None], action, np.array([reward], np.float32), next_obs[None],
                   np.array([terminated]))
        episode_return += float(reward)
        obs = next_obs
        if terminated or truncated:
            returns.append(episode_return)
            episode_return = 0.0
            obs, _ = env.reset()
        if step >= 64 and step % 2 == 0:
            batch = buffer.sample(32)
            td = agent.learn(batch, step)
            buffer.update_priorities(batch.indices, td)
            td_errors.append(td)
    return returns, td_errors


def test_xadqn_none_scheme_equals_dqn_per() -> None:
    per_returns, per_td = dqn_per_curve("per")
    xa_returns, xa_td = dqn_per_curve("xaer-none")
    assert len(per_returns) > 10 and len(per_td) == 268
    assert per_returns == xa_returns
    for a, b in zip(per_td, xa_td, strict=True):
        np.testing.assert_array_equal(a, b)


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
    from xaer.agents.evidence import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--tasks", "dqn-atari"])
    assert exit_info.value.code == 2
    assert "unknown task(s) ['dqn-atari']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--seeds", "zero"])
    assert "--seeds must be comma-separated integers" in capsys.readouterr().err


def test_evaluation_and_table() -> None:
    from xaer.agents.evidence import EVAL_EPISODES, evaluate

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
