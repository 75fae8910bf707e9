"""Proportional prioritised replay (PER): the clustered engine with one cluster, so
``XAReplayBuffer(scheme="per")`` and ``PrioritizedReplayBuffer`` are the same code, with the
same draws, distribution and weights."""

from __future__ import annotations

import dataclasses

import gymnasium as gym

from xaer.replay.clustered import ClusteredReplay
from xaer.replay.options import BUFFER_DEFAULTS


class PrioritizedReplayBuffer(ClusteredReplay):
    """Proportional prioritised experience replay (Schaul et al. 2016).

    Transition τ has priority ``p = (|δ| + eps) ** alpha`` and is drawn with probability
    ``p / Σp``; new transitions get the largest priority set so far (1 at first) unless
    ``add`` is given ``priorities``. Importance weights are ``(P_min / P(τ)) ** beta``
    with P_min the smallest probability in the buffer, so they lie in (0, 1]. When full,
    the oldest transition is overwritten (``drop="lowest_priority"``: the one of lowest
    priority). Trees are compiled (numba) and batched.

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
        alpha: float = BUFFER_DEFAULTS.alpha,
        beta: float = BUFFER_DEFAULTS.beta,
        eps: float = BUFFER_DEFAULTS.eps,
        seed: int | None = None,
        drop: str = BUFFER_DEFAULTS.drop,
    ) -> None:
        options = dataclasses.replace(BUFFER_DEFAULTS, scheme="per", alpha=alpha, beta=beta,
                                      eps=eps, drop=drop)
        super().__init__(observation_space, action_space, capacity, options, seed=seed)
