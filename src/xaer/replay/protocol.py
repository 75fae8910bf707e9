"""What the agents, the training loop and the integrations need of a replay buffer."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from xaer.replay.base import ReplayBatch


@runtime_checkable
class ReplayBufferProtocol(Protocol):
    """A replay buffer as the training loop uses it: batched ``add`` (with explanations when
    it says it ``needs_explanations``, and optional priorities), ``sample``,
    ``update_priorities`` with the learner's TD errors after every gradient step (uniform
    replay checks and ignores them), per-cluster statistics for the logs, and an exact,
    pickle-free state for checkpoints. ``ReplayBuffer``, ``PrioritizedReplayBuffer`` and
    ``XAReplayBuffer`` satisfy it."""

    capacity: int
    needs_explanations: bool  # add() needs the transitions' explanations to place them

    def add(self, obs: Any, action: Any, reward: Any, next_obs: Any, terminated: Any,
            explanations: Any = None, priorities: Any = None) -> np.ndarray:
        """Store a batch; returns the new transitions' indices."""
        ...

    def sample(self, batch_size: int) -> ReplayBatch:
        """A batch with importance weights and the indices to update."""
        ...

    def update_priorities(self, indices: Any, td_errors: Any) -> None:
        """Priorities from the TD errors of sampled transitions."""
        ...

    def cluster_stats(self) -> dict[str, Any]:
        """``{"clusters": {name: {size, priority_mass, probability, times_sampled}}, ...}``."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """The whole state as NumPy arrays and plain Python values."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict`` exactly."""
        ...

    def __len__(self) -> int:
        """Transitions stored."""
        ...
