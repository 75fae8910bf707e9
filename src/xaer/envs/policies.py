"""Reference policies that need no learning: uniform random, and a rule-aware GridDrive driver
that consults the culture before every move (the greedy ceiling of docs/design.md)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from xaer.envs.griddrive.env import N_DIRECTIONS, N_SPEEDS, SPEED_STEP, GridDriveEnv


def random_policy(env: gym.Env, obs: Any, rng: np.random.Generator) -> Any:
    """A uniformly random action of ``env``'s action space, drawn from ``rng``."""
    space = env.action_space
    if isinstance(space, gym.spaces.Discrete):
        return int(space.start + rng.integers(space.n))
    if isinstance(space, gym.spaces.Box):
        return rng.uniform(space.low, space.high).astype(space.dtype)
    raise TypeError(f"random_policy supports Discrete and Box spaces, not {space}")


def rule_aware_policy(env: gym.Env, obs: Any, rng: np.random.Generator) -> int:
    """GridDrive: the fastest legal move into an unvisited neighbour, else the fastest legal
    move anywhere, else (every neighbour impassable) a random action."""
    grid = env.unwrapped
    if not isinstance(grid, GridDriveEnv):
        raise TypeError(f"rule_aware_policy drives GridDrive, not {type(grid).__name__}")
    best: tuple[bool, int, int] | None = None  # (unvisited, speed, direction)
    for direction in range(N_DIRECTIONS):
        x, y = grid.neighbour(direction)
        speeds = grid.legal_speeds(x, y)
        if speeds:
            candidate = (not grid.visited[x, y], max(speeds), direction)
            if best is None or candidate[:2] > best[:2]:
                best = candidate
    if best is None:
        return int(rng.integers(N_DIRECTIONS * N_SPEEDS))
    _, speed, direction = best
    return direction * N_SPEEDS + speed // SPEED_STEP


POLICIES = {"random": random_policy, "rule-aware": rule_aware_policy}
