"""Use a trained run: load its agent from the latest checkpoint and play episodes with it
(``xaer evaluate``; ``xaer render --policy RUN_DIR`` records one).

The checkpoint is read as every xaer checkpoint is (tensors, arrays and plain values only,
so opening someone else's run folder runs no code of theirs); the agent is built from the
run's own ``config.yaml``. Episodes are greedy by default (DQN's argmax, SAC's tanh(mean),
TD3's actor without noise), each on a fresh ``reset(seed=...)`` of the run's task, and
count the explanation labels the env emits, as training does.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from xaer.training import checkpoints, runs
from xaer.training.builders import check_memory
from xaer.training.config import TrainConfig, resolved_field
from xaer.training.vector_envs import explanation_labels, make_envs


def default_out(run_dir: str | Path) -> Path:
    """Where ``xaer evaluate`` writes its CSV without ``--out``: ``evaluation-<run>.csv`` in
    the working directory (the run folder is left as training wrote it)."""
    return Path(f"evaluation-{Path(run_dir).resolve().name}.csv")


@dataclass
class TrainedAgent:
    """A run's agent, ready to act: ``act(obs)`` takes one observation of the task (or a
    batch, with a leading axis) and returns its action (or their batch)."""

    agent: Any
    config: TrainConfig
    run_dir: Path
    steps_done: int

    def act(self, obs: Any, deterministic: bool = True) -> np.ndarray:
        """The agent's action for ``obs``: greedy by default; with ``deterministic=False``
        explored as at the end of training (ε at its final value, SAC's sampled action)."""
        array = np.asarray(obs, dtype=np.float32)
        single = array.shape == self.agent.obs_shape
        batch = array[None] if single else array
        actions = self.agent.act(batch, self.steps_done, deterministic=deterministic)
        return actions[0] if single else actions


def load_agent(run_dir: str | Path) -> TrainedAgent:
    """The agent of the run in ``run_dir`` as its latest checkpoint holds it (a run still
    going, or stopped, gives the agent of its last checkpoint)."""
    from xaer.agents import make_agent

    run_dir = Path(run_dir)
    runs.check_no_links(run_dir)
    config = runs.read_config(run_dir)
    checkpoint = checkpoints.load_checkpoint(run_dir, config)
    envs = make_envs(config.env_id, 1, config.env_kwargs, config.explainer)
    try:
        check_memory(config, envs.single_observation_space, envs.single_action_space,
                     buffer=False)
        agent = make_agent(resolved_field(config.algo, "algo"), envs.single_observation_space,
                           envs.single_action_space, seed=config.seed, device=config.device,
                           **config.agent)
    finally:
        envs.close()
    try:
        agent.load_state_dict(checkpoint["agent"])
        steps_done = int(checkpoint["loop"]["steps_done"])
    except (KeyError, TypeError, ValueError) as exc:
        raise runs.CheckpointError(f"the checkpoint of {run_dir} does not hold this run's "
                                   f"agent: {exc}") from None
    return TrainedAgent(agent, config, run_dir, steps_done)


@dataclass(frozen=True)
class Evaluation:
    """The episodes of one evaluation, by copy of the vector env and then in order."""

    envs: np.ndarray  # the copy that played each episode
    returns: np.ndarray
    lengths: np.ndarray
    label_counts: np.ndarray  # (episodes, labels)
    labels: tuple[str, ...]

    def summary(self) -> dict[str, float]:
        """Mean and median return, mean length."""
        return {"mean_return": float(self.returns.mean()),
                "median_return": float(np.median(self.returns)),
                "mean_length": float(self.lengths.mean())}

    def label_rates(self) -> dict[str, float]:
        """Each label's occurrences per 1,000 steps over all episodes."""
        steps = max(1, int(self.lengths.sum()))
        return {label: 1000.0 * float(count) / steps
                for label, count in zip(self.labels, self.label_counts.sum(axis=0),
                                        strict=True)}


def evaluate(trained: TrainedAgent, episodes: int = 10, seed: int = 0,
             deterministic: bool = True, max_envs: int = 64) -> Evaluation:
    """Play ``episodes`` episodes in a vector env of up to ``max_envs`` copies of the run's
    task, reset with ``seed`` (copy ``k`` gets ``seed + k``) and autoresetting after. Each
    copy plays a fixed share of the episodes in turn, so short episodes are not favoured,
    and the same arguments give the same episodes."""
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    config = trained.config
    n = min(episodes, max_envs)
    quota = np.full(n, episodes // n) + (np.arange(n) < episodes % n)
    envs = make_envs(config.env_id, n, config.env_kwargs, config.explainer)
    labels = explanation_labels(envs)
    bits = np.arange(len(labels), dtype=np.uint64)
    played = np.zeros(n, np.int64)
    ep_return, ep_length = np.zeros(n), np.zeros(n, np.int64)
    ep_counts = np.zeros((n, len(labels)), np.int64)
    rows: list[tuple[int, float, int, np.ndarray]] = []
    try:
        obs, _ = envs.reset(seed=seed)
        while (played < quota).any():
            actions = trained.agent.act(obs, trained.steps_done, deterministic=deterministic)
            obs, rewards, terminated, truncated, infos = envs.step(actions)
            ep_return += rewards
            ep_length += 1
            if labels:
                masks = np.asarray(infos["explanation"], dtype=np.uint64)
                ep_counts += ((masks[:, None] >> bits) & 1).astype(np.int64)
            for k in np.flatnonzero(np.logical_or(terminated, truncated)):
                if played[k] < quota[k]:
                    rows.append((int(k), float(ep_return[k]), int(ep_length[k]),
                                 ep_counts[k].copy()))
                    played[k] += 1
                ep_return[k], ep_length[k], ep_counts[k] = 0.0, 0, 0
    finally:
        envs.close()
    rows.sort(key=lambda row: row[0])  # by copy, each copy's episodes in order (stable)
    return Evaluation(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                      np.array([r[2] for r in rows]),
                      np.array([r[3] for r in rows]).reshape(len(rows), len(labels)), labels)


def write_evaluation(result: Evaluation, path: Path) -> Path:
    """One row per episode: the env copy, return, length, then one count column per label
    (never written through a symbolic link at ``path``: a :class:`runs.LinkError`)."""
    with runs.open_for_writing(path) as f:
        writer = csv.writer(f)
        writer.writerow(["env", "return", "length", *result.labels])
        for i in range(len(result.returns)):
            writer.writerow([int(result.envs[i]), f"{result.returns[i]:.7g}",
                             int(result.lengths[i]), *result.label_counts[i].tolist()])
    return path


def policy_of(trained: TrainedAgent, deterministic: bool = True) -> Any:
    """A ``policy(env, obs, rng)`` for ``xaer.envs.recording.save_episode``."""
    def policy(env: Any, obs: Any, rng: np.random.Generator) -> Any:
        return trained.act(obs, deterministic=deterministic)

    return policy
