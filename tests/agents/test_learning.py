"""Learning checks: XADQN with the one-cluster scheme ("none") follows exactly the same
learning curve as DQN with PrioritizedReplayBuffer. That the agents reach their targets
beside Stable-Baselines3 is checked in tests/bench/test_evidence.py."""

import gymnasium as gym
import numpy as np

from xaer.agents import make_agent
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
