"""``xaer explain``: what the explainer says about a random and a rule-aware driver.

For each GridDrive task it rolls out both policies, prints mean return, episode length and
the most frequent explanation labels, shows one ticket's dialogue, and writes a rendered
frame per task. It needs no training, so it doubles as a smoke test of the whole stack.
``--culture`` (a shipped culture's name or a culture file) does the same for GridDrive under
that culture alone, listing every label seen.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import xaer  # noqa: F401  (registers the xaer/ ids)
from xaer.cultures import load_culture
from xaer.envs.griddrive import GridDriveEnv
from xaer.envs.policies import POLICIES
from xaer.envs.registration import LEVELS

Policy = Callable[[gym.Env, Any, np.random.Generator], Any]
GRID_TASKS = tuple(f"xaer/GridDrive-{level}-v0" for level in LEVELS)


@dataclass
class Rollouts:
    """Returns, lengths and label counts of a batch of episodes."""

    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    labels: Counter[str] = field(default_factory=Counter)
    ticket: str | None = None

    def top_labels(self, k: int | None = 3) -> str:
        """The ``k`` most frequent labels (``None``: all) with their share of steps."""
        total = sum(self.labels.values())
        return ", ".join(f"{lab} {n / total:.0%}" for lab, n in self.labels.most_common(k))


def roll_out(env: gym.Env, policy: Policy, episodes: int, seed: int) -> Rollouts:
    """Run ``episodes`` episodes (the first reset seeded) and collect their statistics."""
    grid = env.unwrapped
    if not isinstance(grid, GridDriveEnv):
        raise TypeError(f"roll_out drives GridDrive, not {type(grid).__name__}")
    rng = np.random.default_rng(seed)
    result = Rollouts()
    obs, _ = env.reset(seed=seed)
    for _ in range(episodes):
        total, length, done = 0.0, 0, False
        while not done:
            action = policy(env, obs, rng)
            if result.ticket is None:
                dx, dy = grid.neighbour(action // 12)
                verdict = grid.judge(dx, dy, 10 * (action % 12))
                if not verdict.ok:
                    result.ticket = verdict.transcript()
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            length += 1
            result.labels.update(info["explanation"])
            done = terminated or truncated
        result.returns.append(total)
        result.lengths.append(length)
        obs, _ = env.reset()
    return result


def save_frame(env_id: str, out: Path, seed: int, steps: int = 8,
               culture: str | None = None) -> Path:
    """Drive the rule-aware policy a few steps and save the rendered frame as PNG."""
    from PIL import Image

    kwargs: dict[str, Any] = {} if culture is None else {"culture": culture}
    env = gym.make(env_id, render_mode="rgb_array", **kwargs)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(POLICIES["rule-aware"](env, obs, rng))
        if terminated or truncated:
            break
    name = env_id.split("/")[-1] if culture is None else f"GridDrive-{Path(culture).stem}"
    path = out / f"{name}.png"
    frame = env.render()
    if not isinstance(frame, np.ndarray):  # render_mode="rgb_array" gives one frame
        raise TypeError(f"{env_id} rendered {type(frame).__name__}, not an RGB array")
    Image.fromarray(frame).save(path)
    env.close()
    return path


def run_explain(episodes: int = 200, seed: int = 0, out: str | Path = "runs/explain",
                culture: str | None = None) -> int:
    """Print the table for every GridDrive task and write one frame per task; with
    ``culture`` (a name or a culture file), for GridDrive under that culture, every label."""
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    if culture is not None:
        load_culture(culture)  # a bad culture is an error before any output
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if culture is None:
        tasks, top = {env_id: env_id for env_id in GRID_TASKS}, 3
    else:
        tasks, top = {f"GridDrive, culture {culture}": GRID_TASKS[0]}, None
    kwargs: dict[str, Any] = {} if culture is None else {"culture": culture}
    print(f"| task | policy | mean return | median return | mean length | most frequent labels "
          f"({episodes} episodes) |")
    print("|---|---|---|---|---|---|")
    tickets = {}
    for task, env_id in tasks.items():
        env = gym.make(env_id, **kwargs)
        for name, policy in POLICIES.items():
            r = roll_out(env, policy, episodes, seed)
            print(f"| {task} | {name} | {np.mean(r.returns):.2f} | {np.median(r.returns):.2f} | "
                  f"{np.mean(r.lengths):.1f} | {r.top_labels(top)} |")
            if name == "random" and r.ticket:
                tickets[task] = r.ticket
        env.close()
    for task, transcript in tickets.items():
        print(f"\nA ticket in {task}, as the dialogue game explains it:")
        print("  " + transcript.replace("\n", "\n  "))
    print()
    for env_id in tasks.values():
        print(f"frame: {save_frame(env_id, out, seed, culture=culture)}")
    return 0
