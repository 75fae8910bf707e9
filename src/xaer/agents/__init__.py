"""Off-policy agents (DQN, TD3, SAC) that learn from any xaer replay buffer.

>>> import gymnasium as gym
>>> from xaer.agents import make_agent
>>> env = gym.make("CartPole-v1")
>>> agent = make_agent("dqn", env.observation_space, env.action_space, seed=0)
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from gymnasium import spaces

from xaer.agents.base import Agent, ContinuousAgent
from xaer.agents.dqn import DQN_DEFAULTS, DQNAgent, project_distribution
from xaer.agents.protocol import AgentProtocol, LearnMetrics
from xaer.agents.sac import SAC_DEFAULTS, SACAgent
from xaer.agents.td3 import TD3_DEFAULTS, TD3Agent

AGENTS: Mapping[str, type[Agent]] = MappingProxyType(
    {"dqn": DQNAgent, "td3": TD3Agent, "sac": SACAgent}
)
DEFAULTS: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {"dqn": DQN_DEFAULTS, "td3": TD3_DEFAULTS, "sac": SAC_DEFAULTS}
)
# Per algorithm, the options whose default is not what the agent did before they existed, and
# the value that is (``Agent.earlier_defaults``): a run folder's config or an agent state that
# lacks one was written before it existed and means that value (TD3's target_update "delayed").
EARLIER_DEFAULTS: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {algo: cls.earlier_defaults for algo, cls in AGENTS.items()}
)


def make_agent(
    algo: str, observation_space: spaces.Space, action_space: spaces.Space, **kwargs: Any
) -> Agent:
    """Build the agent named ``algo`` ("dqn", "td3" or "sac") for the given spaces.

    ``kwargs`` are ``seed``, ``device``, ``num_threads`` and any hyperparameter of
    ``DEFAULTS[algo]``; an unknown algorithm or option, or a space that does not fit the
    algorithm (dqn needs ``Discrete`` actions, td3/sac a bounded ``Box``), raises an error
    naming the problem.
    """
    if not isinstance(algo, str) or algo.lower() not in AGENTS:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {', '.join(AGENTS)}")
    return AGENTS[algo.lower()](observation_space, action_space, **kwargs)


__all__ = [
    "AGENTS",
    "DEFAULTS",
    "DQN_DEFAULTS",
    "EARLIER_DEFAULTS",
    "SAC_DEFAULTS",
    "TD3_DEFAULTS",
    "Agent",
    "AgentProtocol",
    "ContinuousAgent",
    "DQNAgent",
    "LearnMetrics",
    "SACAgent",
    "TD3Agent",
    "make_agent",
    "project_distribution",
]
