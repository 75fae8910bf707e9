"""Episode bookkeeping shared by the vectorised environments: which seed key and episode
number each copy plays (the episode key is ``xaer.rng.episode_keys`` of the pair)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium.vector import AutoresetMode

from xaer.rng import seed_key


def expand_seeds(seed: int | Sequence[int], num_envs: int) -> list[int]:
    """One seed per env: ``s`` gives ``s, s+1, ...``; a sequence gives its own seeds."""
    if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
        seeds = [int(seed) + i for i in range(num_envs)]
    elif isinstance(seed, list | tuple) and len(seed) == num_envs:
        seeds = [int(s) for s in seed]
    else:
        raise ValueError(f"seed must be None, an int, or a list of {num_envs} ints, got {seed!r}")
    if min(seeds) < 0:
        raise ValueError(f"seeds must be non-negative, got {seed!r}")
    return seeds


def start_episodes(
    seed_keys: np.ndarray,
    episodes: np.ndarray,
    seeds: list[int] | None,
    np_random: np.random.Generator,
    first: bool,
    which: np.ndarray | None = None,
) -> None:
    """Set the counters of the envs in ``which`` (all if None) for their next episode.

    With ``seeds``: episode 0 of each env's seed. Without: the next episode of the current
    seed, or on the ``first`` reset episode 0 of seed keys drawn from ``np_random``.
    """
    rows: slice | np.ndarray = slice(None) if which is None else which
    if seeds is not None:
        seed_keys[rows] = np.array([seed_key(s) for s in seeds], dtype=np.uint64)[rows]
        episodes[rows] = 0
    elif first:
        seed_keys[:] = np_random.integers(0, 2**64, size=len(seed_keys), dtype=np.uint64)
        episodes[:] = 0
    else:
        episodes[rows] += 1


def next_episode(
    seed: int | None, current_key: np.uint64 | None, episode: int, np_random: np.random.Generator
) -> tuple[np.uint64, int]:
    """(seed key, episode number) of a single env's next episode, as ``start_episodes``."""
    if seed is not None:
        return seed_key(seed), 0
    if current_key is None:
        return np.uint64(np_random.integers(0, 2**64, dtype=np.uint64)), 0
    return current_key, episode + 1


def check_vector_options(
    name: str, num_envs: int, autoreset_mode: AutoresetMode | str
) -> tuple[int, AutoresetMode]:
    """The validated ``num_envs`` and autoreset mode of a vector env called ``name``."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer):
        raise TypeError(f"num_envs must be a positive int, got {num_envs!r}")
    if num_envs < 1:
        raise ValueError(f"num_envs must be at least 1, got {num_envs}")
    try:
        mode = AutoresetMode(autoreset_mode)
    except ValueError:
        modes = [m.value for m in AutoresetMode]
        raise ValueError(f"autoreset_mode must be one of {modes}, got {autoreset_mode!r}") from None
    if mode == AutoresetMode.DISABLED:
        raise ValueError(f"{name} supports NEXT_STEP and SAME_STEP autoreset")
    return int(num_envs), mode


def step_outputs(obs: np.ndarray, same_step: bool) -> tuple[np.ndarray, ...]:
    """Fresh output arrays a vector kernel fills in one step: rewards, terminated, truncated,
    explanation masks, and (SAME_STEP only, else empty) final observations and their flags."""
    n = obs.shape[0]
    final_rows = n if same_step else 0
    return (
        np.empty(n, dtype=np.float64),
        np.empty(n, dtype=np.bool_),
        np.empty(n, dtype=np.bool_),
        np.empty(n, dtype=np.uint64),
        np.zeros((final_rows, *obs.shape[1:]), dtype=obs.dtype),
        np.zeros(final_rows, dtype=np.bool_),
    )
