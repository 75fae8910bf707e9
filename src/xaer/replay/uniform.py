"""Uniform experience replay: a ring buffer over preallocated arrays."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from xaer.replay._state import max_stamp
from xaer.replay.base import BaseBuffer, ReplayBatch


class ReplayBuffer(BaseBuffer):
    """Uniform replay: the oldest transition is overwritten first; every stored transition
    is sampled with probability 1/len (with replacement); weights are ones.

    It has the same interface as the prioritised buffers, so ``update_priorities`` checks
    its arguments and otherwise does nothing.

    Example::

        buf = ReplayBuffer(gym.spaces.Box(-1, 1, (4,)), gym.spaces.Discrete(2), 1000, seed=0)
        buf.add(obs, action, reward, next_obs, terminated)   # arrays with a batch dimension
        batch = buf.sample(32)
    """

    def __init__(
        self,
        observation_space: gym.Space,
        action_space: gym.Space,
        capacity: int,
        seed: int | None = None,
    ) -> None:
        super().__init__(observation_space, action_space, capacity, seed)
        self._pos = 0
        self._size = 0
        self._next_stamp = 0
        self._times_sampled = 0

    def __len__(self) -> int:
        return self._size

    def add(self, obs, action, reward, next_obs, terminated, explanations=None,
            priorities=None) -> np.ndarray:
        """Store a batch of transitions (leading dimension B); ``explanations`` is accepted
        for interface compatibility and ignored, ``priorities`` must be None (uniform replay
        has none). Returns the indices of the new transitions."""
        del explanations
        if priorities is not None:
            raise ValueError("uniform replay has no priorities; pass priorities=None")
        arrays = self._check_transitions(obs, action, reward, next_obs, terminated)
        b = arrays[0].shape[0]
        n = self.capacity
        slots = (self._pos + np.arange(b, dtype=np.int64)) % n
        stamps = self._next_stamp + np.arange(b, dtype=np.int64)
        keep = np.zeros(b, dtype=np.bool_)
        keep[max(0, b - n):] = True  # only the last N of an oversized batch survive
        self._write(slots, keep, *arrays)
        self._stamp[slots[keep]] = stamps[keep]
        self._pos = int((self._pos + b) % n)
        self._size = min(n, self._size + b)
        self._next_stamp += b
        return stamps * n + slots

    def sample(self, batch_size: int) -> ReplayBatch:
        """``batch_size`` transitions drawn uniformly with replacement."""
        b = self._check_batch_size(batch_size)
        slots = self.rng.integers(0, self._size, b, dtype=np.int64)
        self._times_sampled += b
        obs, action, reward, next_obs, term = self._gather(slots)
        return ReplayBatch(obs, action, reward, next_obs, term,
                           np.ones(b, dtype=np.float32), self._encode(slots))

    def update_priorities(self, indices, td_errors) -> None:
        """Validate (as the prioritised buffers do) and ignore: replay is uniform."""
        td = np.asarray(td_errors, dtype=np.float64)
        if td.ndim != 1:
            raise ValueError(f"td_errors must be 1-D, got shape {td.shape}")
        if not np.all(np.isfinite(td)):
            raise ValueError("td_errors contains NaN or infinite values")
        slots, _ = self._decode(indices, td.shape[0])
        if slots.size and int(np.max(np.asarray(indices) // self.capacity)) >= self._next_stamp:
            raise ValueError("indices refer to transitions that were never stored")

    def cluster_stats(self) -> dict[str, Any]:
        """One cluster holding everything (uniform replay has no priorities)."""
        return {
            "S_min": self.capacity,
            "S_max": self.capacity,
            "clusters": {"all": {"size": self._size, "priority_mass": float(self._size),
                                 "probability": 1.0 if self._size else 0.0,
                                 "times_sampled": self._times_sampled}},
        }

    def _scalars(self) -> dict[str, Any]:
        return {"pos": self._pos, "size": self._size, "next_stamp": self._next_stamp,
                "times_sampled": self._times_sampled}

    def _set_scalars(self, scalars: dict[str, Any]) -> None:
        self._pos, self._size = int(scalars["pos"]), int(scalars["size"])
        self._next_stamp = int(scalars["next_stamp"])
        self._times_sampled = int(scalars["times_sampled"])

    def _check_loaded(self) -> None:
        super()._check_loaded()
        n, live = self.capacity, self._stamp >= 0
        if not 0 <= self._pos < n or not 0 <= self._size <= n:
            raise ValueError(f"pos {self._pos} and size {self._size} must lie in [0, {n})")
        if int(live.sum()) != self._size or (self._size < n and self._pos != self._size):
            raise ValueError(f"_stamp marks {int(live.sum())} stored slots, but size is "
                             f"{self._size} and pos {self._pos}")
        if not live[:self._size].all():
            raise ValueError(f"_stamp marks slots below size {self._size} as free")
        if not 0 <= self._next_stamp <= max_stamp(n):
            raise ValueError(f"next_stamp {self._next_stamp} must lie in [0, {max_stamp(n)}]")
        stamps = self._stamp[live]
        if stamps.size and (int(stamps.max()) >= self._next_stamp
                            or np.unique(stamps).size != stamps.size):
            raise ValueError(f"_stamp holds repeated stamps or stamps from next_stamp "
                             f"{self._next_stamp} on")
        if self._times_sampled < 0:
            raise ValueError(f"times_sampled {self._times_sampled} is negative")
