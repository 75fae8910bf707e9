"""Proportional prioritised replay (PER): the clustered engine with one cluster, so
``XAReplayBuffer(scheme="none")`` and ``PrioritizedReplayBuffer`` are the same code, with the
same draws, distribution and weights."""

from __future__ import annotations

import gymnasium as gym

from xaer.replay.clustered import ClusteredReplay


class PrioritizedReplayBuffer(ClusteredReplay):
    """Proportional prioritised experience replay (Schaul et al. 2016).

    Transition τ has priority ``p = (|δ| + eps) ** alpha`` and is drawn with probability
    ``p / Σp``; new transitions get the largest priority set so far (1 at first) unless
    ``add`` is given ``priorities``. Importance weights are ``(P_min / P(τ)) ** beta``
    with P_min the smallest probability in the buffer, so they lie in (0, 1]. When full,
    the oldest transition is overwritten. Trees are compiled (numba) and batched.

    Example::

        buf = PrioritizedReplayBuffer(obs_space, act_space, 2**14, seed=0)
        buf.add(obs, action, reward, next_obs, terminated)
        batch = buf.sample(256)
        buf.update_priorities(batch.indices, td_errors)
    """

    def __init__(
        self,
        observation_space: gym.Space,
        action_space: gym.Space,
        capacity: int,
        alpha: float = 0.6,
        beta: float = 0.4,
        eps: float = 1e-6,
        seed: int | None = None,
    ) -> None:
        super().__init__(observation_space, action_space, capacity, scheme="none", xi=1.0,
                         alpha=alpha, beta=beta, eps=eps, cluster_priority="sum",
                         cluster_choice="min", how_window=256, drop="oldest", labels=None,
                         seed=seed, eviction="bounded", how_mean="window")
