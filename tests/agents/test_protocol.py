"""Every agent satisfies ``AgentProtocol``; ``learn_metrics`` is the typed record of its last
gradient step that the run's logs read, and it survives a checkpoint as plain data."""

import numpy as np
import pytest
from gymnasium import spaces

from xaer.agents import AgentProtocol, LearnMetrics, make_agent

OBS = spaces.Box(-1.0, 1.0, (3,), np.float32)
ACTIONS = {"dqn": spaces.Discrete(2), "td3": spaces.Box(-1.0, 1.0, (1,), np.float32),
           "sac": spaces.Box(-1.0, 1.0, (1,), np.float32)}
LOSS = {"dqn": "loss", "td3": "critic_loss", "sac": "critic_loss"}


def batch(algo: str, n: int = 16) -> dict:
    rng = np.random.default_rng(0)
    action = (rng.integers(0, 2, n) if algo == "dqn"
              else rng.uniform(-1, 1, (n, 1)).astype(np.float32))
    return {"obs": rng.uniform(-1, 1, (n, 3)).astype(np.float32), "action": action,
            "reward": rng.normal(size=n).astype(np.float32),
            "next_obs": rng.uniform(-1, 1, (n, 3)).astype(np.float32),
            "terminated": np.zeros(n, bool), "weights": np.ones(n, np.float32)}


@pytest.mark.parametrize("algo", ["dqn", "td3", "sac"])
def test_learn_metrics_is_the_last_step_by_its_loss(algo):
    agent = make_agent(algo, OBS, ACTIONS[algo], seed=0, hidden_sizes=(8,), batch_size=16)
    assert isinstance(agent, AgentProtocol)
    assert agent.learn_metrics() is None  # before the first gradient step
    agent.learn(batch(algo), step=10**6)
    record = agent.learn_metrics()
    assert record == LearnMetrics(agent.metrics[LOSS[algo]], agent.metrics["q_mean"],
                                  agent.metrics)
    assert LearnMetrics.from_dict(record.to_dict()) == record


@pytest.mark.parametrize("algo", ["dqn", "td3", "sac"])
def test_checkpoints_of_earlier_versions_hold_the_scalars_alone(algo):
    """Before the record, a checkpoint held the agent's metrics dict: it is read as the
    record of that step, with the agent's own loss."""
    agent = make_agent(algo, OBS, ACTIONS[algo], seed=0, hidden_sizes=(8,), batch_size=16)
    agent.learn(batch(algo), step=10**6)
    assert LearnMetrics.from_dict(dict(agent.metrics)) == agent.learn_metrics()
