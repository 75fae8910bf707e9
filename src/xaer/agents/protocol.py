"""What the training loop needs of an agent, and the record of a gradient step it logs."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class LearnMetrics:
    """The figures of one gradient step that a run logs: the loss the step minimised (the
    critics' loss for TD3 and SAC), the mean Q value over the batch, and every scalar the
    agent reports, by name (TensorBoard's ``losses/`` charts)."""

    loss: float
    q_mean: float
    scalars: Mapping[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain data, for a checkpoint."""
        return {"loss": self.loss, "q_mean": self.q_mean, "scalars": dict(self.scalars)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LearnMetrics:
        """The record :meth:`to_dict` gave. Checkpoints written before the record existed
        hold the agent's scalars alone, whose loss is ``loss`` (DQN) or ``critic_loss``
        (TD3, SAC); they are read too."""
        if "scalars" in data:
            return cls(float(data["loss"]), float(data["q_mean"]), dict(data["scalars"]))
        loss = data["loss"] if "loss" in data else data["critic_loss"]
        return cls(float(loss), float(data["q_mean"]), dict(data))


@runtime_checkable
class AgentProtocol(Protocol):
    """An agent as the training loop uses it: batched acting, one gradient step on a
    sampled batch returning its |TD errors|, TD errors of new transitions without learning
    (computed insert priorities), the last step's :class:`LearnMetrics`, and an exact state
    for checkpoints. ``DQNAgent``, ``TD3Agent`` and ``SACAgent`` satisfy it."""

    gradient_steps: int

    def act(self, obs: np.ndarray, step: int, deterministic: bool = False) -> np.ndarray:
        """Actions for a batch of observations at env step ``step``."""
        ...

    def learn(self, batch: Any, step: int) -> np.ndarray:
        """One gradient step on ``batch``; its |TD errors| (float64, one per transition)."""
        ...

    def td_errors(self, batch: Any) -> np.ndarray:
        """What ``learn`` would return on ``batch``, changing nothing."""
        ...

    def learn_metrics(self) -> LearnMetrics | None:
        """The last gradient step's figures; None before the first."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict`` exactly."""
        ...
