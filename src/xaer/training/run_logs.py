"""Where a run's figures go: the run folder's CSV logs (written by
:class:`xaer.training.runs.RunLogFiles`, which alone knows their files and columns),
TensorBoard, Weights & Biases (``track: true``, with the wandb extra) and the progress bar."""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from xaer.training import runs
from xaer.training.config import TrainConfig

if TYPE_CHECKING:  # xaer.agents imports torch and xaer.replay numba: not needed to log
    from xaer.agents.protocol import LearnMetrics
    from xaer.replay.protocol import ReplayBufferProtocol

_log = logging.getLogger("xaer.train")


@dataclass(frozen=True)
class Learned:
    """The last gradient step: the agent's record of it, the batch's importance weights and
    the |TD errors| it gave."""

    metrics: LearnMetrics
    weights: np.ndarray
    td_errors: np.ndarray


@dataclass(frozen=True)
class Snapshot:
    """What one row of the logs reports, as the training loop hands it over: the env and
    gradient steps done, the last ``RECENT_EPISODES`` returns (the progress bar), the
    episodes that ended since the last row, and the last gradient step (None before it)."""

    step: int
    gradient_steps: int
    recent_returns: np.ndarray
    episode_returns: Sequence[float]
    episode_lengths: Sequence[int]
    learned: Learned | None


class RunLogs:
    """The run folder's CSV logs, TensorBoard, Weights & Biases (``config.track``) and the
    progress bar, opened together.

    ``offsets`` (from :meth:`flush`, stored in a checkpoint) reopens the CSV files of a
    resumed run cut back to where that checkpoint left them (:class:`runs.RunLogFiles`).
    """

    def __init__(self, run_dir: Path, config: TrainConfig, labels: Sequence[str],
                 steps_done: int, offsets: dict[str, int] | None = None) -> None:
        self.files = runs.RunLogFiles(run_dir, labels, offsets)
        self.total_steps = config.total_steps
        self.tensorboard = _tensorboard(run_dir, config,
                                        purge_step=steps_done if offsets else None)
        self.wandb = wandb_run(run_dir, config, steps_done) if config.track else None
        self.bar = _progress(config, steps_done)
        self._clock, self._steps_at_clock = time.perf_counter(), steps_done

    def write_episodes(self, step: int, returns: np.ndarray, lengths: np.ndarray,
                       label_counts: np.ndarray) -> None:
        """Rows of episodes.csv for the episodes that ended at env step ``step``."""
        self.files.write_episodes(step, returns, lengths, label_counts)

    def write_snapshot(self, snapshot: Snapshot, buffer: ReplayBufferProtocol) -> None:
        """One row of metrics.csv, the clusters' rows of clusters.csv, the TensorBoard and
        Weights & Biases scalars and the progress bar's figures, at ``snapshot.step``."""
        step = snapshot.step
        stats = cluster_stats(buffer)
        now = time.perf_counter()
        rate = (step - self._steps_at_clock) / max(now - self._clock, 1e-9)
        self._clock, self._steps_at_clock = now, step
        self.files.write_snapshot(step, stats, metrics_row(snapshot, buffer, stats, rate))
        if self.tensorboard is not None or self.wandb is not None:
            values = scalars(snapshot, stats, rate)
            if self.tensorboard is not None:
                for tag, value in values.items():
                    self.tensorboard.add_scalar(tag, value, step)
            if self.wandb is not None:  # W&B's step is the env step, as TensorBoard's
                self.wandb.log({**values, "global_step": step}, step=step)
        if self.bar is not None:
            self.bar.set_postfix(_postfix(snapshot.recent_returns, len(stats)), refresh=False)

    def advance(self, steps: int) -> None:
        """Move the progress bar on by ``steps`` env steps."""
        if self.bar is not None:
            self.bar.update(min(steps, self.total_steps - self.bar.n))

    def flush(self) -> dict[str, int]:
        """Flush the CSV files to disk; their byte lengths, for a checkpoint."""
        return self.files.flush()

    def prefixes(self) -> dict[str, dict[str, Any]]:
        """The CSV files' rows so far and their digests, for a checkpoint."""
        return self.files.prefixes()

    def close(self) -> None:
        """Close every sink."""
        self.files.close()
        if self.tensorboard is not None:
            self.tensorboard.close()
        if self.wandb is not None:
            self.wandb.finish()
            self.wandb = None
        if self.bar is not None:
            self.bar.close()


def cluster_stats(buffer: ReplayBufferProtocol) -> dict[str, dict[str, Any]]:
    """Per-cluster figures of ``buffer.cluster_stats()`` under the clusters.csv names."""
    clusters = buffer.cluster_stats()["clusters"]
    return {
        str(name): {"size": s["size"], "priority_mass": s["priority_mass"],
                    "p_cluster": s["probability"], "samples": s["times_sampled"]}
        for name, s in clusters.items()
    }


def metrics_row(snapshot: Snapshot, buffer: ReplayBufferProtocol,
                stats: dict[str, dict[str, Any]], rate: float) -> dict[str, float | int | None]:
    """One ``metrics.csv`` row (``runs.METRIC_COLUMNS``): the last gradient step's loss, Q
    mean, |TD error| and importance weights, the buffer's fill and non-empty clusters, the
    episodes since the last row, and the steps per second."""
    row: dict[str, float | int | None] = {
        "step": snapshot.step, "gradient_steps": snapshot.gradient_steps,
        "buffer_fill": len(buffer) / buffer.capacity,
        "clusters": sum(1 for s in stats.values() if s["size"] > 0),
        "steps_per_second": rate,
    }
    learned = snapshot.learned
    if learned is not None:
        row["loss"], row["q_mean"] = learned.metrics.loss, learned.metrics.q_mean
        row["td_error_mean"] = float(np.mean(learned.td_errors))
        row["td_error_max"] = float(np.max(learned.td_errors))
        row["importance_weight_mean"] = float(np.mean(learned.weights))
    if snapshot.episode_returns:
        row["episode_return"] = float(np.mean(snapshot.episode_returns))
        row["episode_length"] = float(np.mean(snapshot.episode_lengths))
    return row


def _postfix(recent: np.ndarray, n_clusters: int) -> dict[str, Any]:
    mean = float(np.nanmean(recent)) if np.isfinite(recent).any() else float("nan")
    return {"return": f"{mean:.3g}", "clusters": n_clusters}


def scalars(snapshot: Snapshot, stats: dict[str, dict[str, Any]],
            rate: float) -> dict[str, float]:
    """The scalars of one row, by tag, as TensorBoard and Weights & Biases both get them:
    the tags CleanRL's scripts use (and so the dashboards made for them),
    ``charts/episodic_return``, ``charts/episodic_length`` (means over the episodes since the
    last row), ``charts/SPS`` (env steps per second), and every figure the learner reports
    under ``losses/`` (``losses/q_mean``, DQN's ``losses/loss``, ...); then
    ``charts/gradient_steps`` and ``replay/clusters``."""
    values = {"charts/SPS": float(rate),
              "charts/gradient_steps": float(snapshot.gradient_steps)}
    if snapshot.episode_returns:
        values["charts/episodic_return"] = float(np.mean(snapshot.episode_returns))
        values["charts/episodic_length"] = float(np.mean(snapshot.episode_lengths))
    values["replay/clusters"] = float(len(stats))
    if snapshot.learned is not None:
        for name, value in snapshot.learned.metrics.scalars.items():
            values[f"losses/{name}"] = float(value)
    return values


WANDB_EXTRA = "pip install 'xaer[wandb]'"


def wandb_module() -> Any:
    """The ``wandb`` module that ``track: true`` logs to; an ``ImportError`` that names the
    extra to install where it is missing."""
    try:
        import wandb
    except ImportError as exc:
        raise ImportError(f"track: true (xaer train --track) logs the run to Weights & Biases, "
                          f"but wandb is not installed; install xaer's wandb extra "
                          f"({WANDB_EXTRA}), or leave tracking off (track: false)") from exc
    return wandb


def wandb_run(run_dir: Path, config: TrainConfig, steps_done: int) -> Any:
    """A Weights & Biases run for this session of the run in ``run_dir``, as CleanRL's
    ``--track`` starts one: project ``config.wandb_project``, entity ``config.wandb_entity``
    (None: the account's default), named after the run folder and grouped with the other
    seeds of its task, algorithm and variant (``GridDrive-Medium-v0__dqn__how+why``), the
    config as its config.
    W&B reads its own settings from the environment as usual (``WANDB_MODE=offline`` keeps
    the run on disk for ``wandb sync``, ``WANDB_DIR`` where its files go, ``./wandb`` by
    default: never the run folder, which holds xaer's files only). A resumed run starts a new
    W&B run (its config says ``resumed_at_step``), logging from the step it resumed at."""
    wandb = wandb_module()
    return wandb.init(project=config.wandb_project, entity=config.wandb_entity,
                      name=run_dir.name, job_type="train",
                      group=f"{config.env_id.split('/')[-1]}__{config.algo}__{config.variant}",
                      config={**config.to_dict(), "run_dir": str(run_dir),
                              "resumed_at_step": steps_done or None})


def _tensorboard(run_dir: Path, config: TrainConfig, purge_step: int | None) -> Any:
    if not config.tensorboard:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        _log.warning("tensorboard is not installed, so %s gets no TensorBoard scalars "
                     "(metrics.csv has the same figures); pip install tensorboard to get "
                     "them, or set tensorboard: false to silence this", run_dir)
        return None
    return SummaryWriter(str(runs.tensorboard_dir(run_dir)), purge_step=purge_step)


def _progress(config: TrainConfig, steps_done: int) -> Any:
    if not config.progress:
        return None
    from tqdm import tqdm

    # whole step counts with thousands separators (unit_scale would print "8.00/200")
    return tqdm(total=config.total_steps, initial=steps_done, unit="step", dynamic_ncols=True,
                mininterval=0.5, bar_format="{l_bar}{bar}| {n:,}/{total:,} [{elapsed}<"
                "{remaining}, {rate_fmt}{postfix}]")
