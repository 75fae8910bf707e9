"""The training loop: one agent, one task, one replay scheme, one seed (``xaer train``).

CleanRL-style and linear: a vector env steps ``num_envs`` copies of the task with one batched
forward pass of the agent per step; every transition goes into the replay buffer in one call
(explanations as bit masks, the buffer's fast path); after ``learning_starts`` env steps the
agent takes ``gradient_steps`` gradient steps of ``batch_size`` per ``train_every`` env steps
(the paper's replay ratio: one batch of 256 per 64 env steps) and the sampled transitions'
priorities are updated from their TD errors.

Python API::

    from xaer.experiments.config import TrainConfig
    from xaer.experiments.train import train, resume
    run_dir = train(TrainConfig(env_id="xaer/GridDrive-Medium-v0", algo="dqn",
                                replay="how+why", total_steps=200_000))
    resume(run_dir)  # continues an interrupted run exactly where its checkpoint left it
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import pickle
import random
import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from gymnasium.vector import AutoresetMode

from xaer.experiments import runs
from xaer.experiments.config import FIELD_HELP, NEEDS_EXPLANATIONS, ConfigError, TrainConfig

Callback = Callable[[int], "bool | None"]
RECENT_EPISODES = 100  # the progress bar's "recent mean return" window
_log = logging.getLogger("xaer.train")


class TrainError(RuntimeError):
    """A run that cannot start: algorithm and task do not fit, a folder already in use, ..."""


# -- building the pieces ---------------------------------------------------------------------


def make_envs(env_id: str, num_envs: int, env_kwargs: dict[str, Any] | None = None,
              explainer: str | None = None) -> gym.vector.VectorEnv:
    """``num_envs`` copies of ``env_id`` as one vector env that autoresets in the same step.

    xaer tasks use their own NumPy vector env; other ids (CartPole, Pendulum, ...) use
    Gymnasium's ``SyncVectorEnv`` (their own vector envs lack the same-step autoreset).
    ``explainer`` (a name of ``xaer.explainers.EXPLAINERS``, imported first since it may
    register ``env_id``) wraps the vector env so that it emits label masks.
    """
    import xaer  # noqa: F401 - registers the xaer/ ids

    explain = None
    if explainer is not None:
        from xaer.explainers import load_explainer

        try:
            explain = load_explainer(explainer)
        except (ImportError, ValueError) as exc:
            raise ConfigError(str(exc)) from None
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as exc:
        raise ConfigError(f"unknown env_id {env_id!r}: {exc}") from None
    kwargs = dict(env_kwargs or {})
    if spec.namespace == "xaer" and spec.vector_entry_point is not None:
        envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                            autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    else:
        envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync",
                            vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kwargs)
    return envs if explain is None else explain.wrap(envs)


def env_state(envs: gym.vector.VectorEnv) -> bytes:
    """The whole vector env (every copy's episode state and RNG) as bytes, for checkpoints.

    A ``SyncVectorEnv``'s constructor closures are left out (also under vector wrappers):
    they are not needed once built.
    """
    base = envs.unwrapped
    fns = getattr(base, "env_fns", None)
    if fns is not None:
        base.env_fns = None
    try:
        return pickle.dumps(envs, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        raise TrainError(f"cannot checkpoint the vector env {type(envs).__name__}: {exc}"
                         ) from None
    finally:
        if fns is not None:
            base.env_fns = fns


def restore_envs(state: Any, run_dir: Path) -> gym.vector.VectorEnv:
    """The vector env saved by :func:`env_state`, exactly as it was."""
    try:
        envs = pickle.loads(state)
    except Exception as exc:  # corrupt bytes raise many kinds of errors
        raise runs.CheckpointError(
            f"checkpoint of {run_dir} holds no readable vector env: {exc}") from None
    if not isinstance(envs, gym.vector.VectorEnv):
        raise runs.CheckpointError(f"checkpoint of {run_dir} holds no vector env")
    return envs


def explanation_labels(envs: gym.vector.VectorEnv) -> tuple[str, ...]:
    """The labels a vector env's ``infos["explanation"]`` masks refer to (empty if none)."""
    labels = getattr(envs, "explanation_labels", None)
    if labels is None:
        labels = getattr(envs.unwrapped, "explanation_labels", None)
    return tuple(labels or ())


def pick_algo(algo: str | None, action_space: gym.Space, env_id: str) -> str:
    """The algorithm of a run: ``algo`` checked against the action space, or chosen by it."""
    discrete = isinstance(action_space, gym.spaces.Discrete)
    continuous = isinstance(action_space, gym.spaces.Box)
    if algo is None:
        if discrete:
            return "dqn"
        if continuous:
            return "sac"
        raise TrainError(f"{env_id} has action space {action_space}; no algorithm fits it")
    if algo == "dqn" and not discrete:
        raise TrainError(
            f"algo 'dqn' needs a Discrete action space, but {env_id} has {action_space}; "
            "use td3 or sac"
        )
    if algo in ("td3", "sac") and not continuous:
        raise TrainError(
            f"algo {algo!r} needs a continuous (Box) action space, but {env_id} has "
            f"{action_space}; use dqn"
        )
    return algo


def make_buffer(config: TrainConfig, observation_space: gym.Space, action_space: gym.Space,
                labels: Sequence[str]) -> Any:
    """The replay buffer a resolved config asks for (``replay`` = uniform, per, or XAER)."""
    import xaer.replay

    common = {"capacity": config.buffer_size, "seed": config.seed}
    if config.replay == "uniform":
        return xaer.replay.ReplayBuffer(observation_space, action_space, **common)
    if config.replay == "per":
        return xaer.replay.PrioritizedReplayBuffer(
            observation_space, action_space, alpha=config.alpha, beta=config.beta,
            eps=config.eps, **common)
    return xaer.replay.XAReplayBuffer(
        observation_space, action_space, scheme=config.replay, xi=config.xi,
        alpha=config.alpha, beta=config.beta, eps=config.eps,
        cluster_priority=config.cluster_priority, cluster_choice=config.cluster_choice,
        how_window=config.how_window, drop=config.drop, eviction=config.eviction,
        how_mean=config.how_mean, labels=tuple(labels) if labels else None, **common,
    )


# -- the loop --------------------------------------------------------------------------------


def denormals_flushed() -> bool:
    """Whether the CPU flushes denormal floats to zero in this thread (probed, since torch
    offers only a setter)."""
    return bool(np.float32(1e-40) * np.float32(1.0) == 0.0)


@contextmanager
def flush_denormals() -> Iterator[None]:
    """Within the block, flush denormal floats to zero (``torch.set_flush_denormal``), then
    restore the calling thread's previous state. Adam's moment estimates of parameters whose
    gradient stays zero (inputs that are never on) decay into the denormal range, where x86
    arithmetic is about 100 times slower: without this the optimiser step became 4× slower
    within a few thousand updates on GridDrive. The setting is per thread and new threads
    inherit it, so torch's worker threads started inside the block keep it afterwards."""
    import torch

    before = denormals_flushed()
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(before)


def train(config: TrainConfig, run_dir: str | Path | None = None,
          stop_at: int | None = None, callback: Callback | None = None) -> Path:
    """Train one run from scratch into ``run_dir`` (default ``runs/<name>``); return it.

    ``stop_at``: stop (with a checkpoint, the run left incomplete and resumable) once that
    many env steps are done — for time-sliced jobs; :func:`resume` continues the run.
    ``callback(steps_done)`` is called after every vector step; returning True stops the run
    the same way (early stopping, custom logging, timing).
    """
    if run_dir is not None and (Path(run_dir) / runs.CONFIG).exists():
        raise TrainError(f"{run_dir} already holds a run; resume it or pick another folder")
    with flush_denormals():  # from before torch's worker threads start: they inherit it
        num_envs = config.with_preset(warn=False).num_envs
        envs = make_envs(config.env_id, num_envs, config.env_kwargs, config.explainer)
        try:
            labels = explanation_labels(envs)
            algo = pick_algo(config.algo, envs.single_action_space, config.env_id)
            from xaer.agents import DEFAULTS

            resolved = config.resolved(algo, DEFAULTS[algo])
            if resolved.replay in NEEDS_EXPLANATIONS and not labels:
                raise TrainError(
                    f"replay {resolved.replay!r} clusters by explanation, but {config.env_id} "
                    "emits none (its vector env has no explanation_labels); use replay 'how', "
                    "'none', 'per' or 'uniform'"
                )
            agent, buffer = _build(resolved, envs, labels)
        except BaseException:
            envs.close()
            raise
        run_dir = _new_run_dir(resolved) if run_dir is None else Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        runs.write_config(run_dir, resolved)
        return _loop(resolved, run_dir, envs, labels, agent, buffer, None, stop_at, callback)


def resume(run_dir: str | Path, stop_at: int | None = None,
           callback: Callback | None = None) -> Path:
    """Continue the run in ``run_dir`` from its latest checkpoint, as if never stopped.

    ``stop_at`` and ``callback`` as for :func:`train`.
    """
    run_dir = Path(run_dir)
    config = runs.read_config(run_dir)
    if runs.is_complete(run_dir):
        return run_dir
    checkpoint = runs.load_checkpoint(run_dir, config)
    with flush_denormals():
        envs = restore_envs(checkpoint.get("envs"), run_dir)
        labels = explanation_labels(envs)
        agent, buffer = _build(config, envs, labels)
        return _loop(config, run_dir, envs, labels, agent, buffer, checkpoint, stop_at, callback)


def _build(config: TrainConfig, envs: gym.vector.VectorEnv, labels: tuple[str, ...]
           ) -> tuple[Any, Any]:
    """The agent and the replay buffer of a resolved config (errors before any file)."""
    import torch

    from xaer.agents import make_agent

    if config.threads is not None:
        torch.set_num_threads(config.threads)
    obs_space, act_space = envs.single_observation_space, envs.single_action_space
    agent = make_agent(config.algo, obs_space, act_space, seed=config.seed,
                       device=config.device, **config.agent)
    return agent, make_buffer(config, obs_space, act_space, labels)


def _loop(config: TrainConfig, run_dir: Path, envs: gym.vector.VectorEnv,
          labels: tuple[str, ...], agent: Any, buffer: Any,
          checkpoint: dict[str, Any] | None, stop_at: int | None,
          callback: Callback | None) -> Path:
    import torch

    n, n_labels = config.num_envs, len(labels)
    masks_needed = config.replay in NEEDS_EXPLANATIONS
    timeouts_terminal = config.timeouts == "terminal"
    insert_priorities = _insert_priorities(config, agent)
    # Transitions are stored once per rollout fragment of train_every env steps (RLlib's
    # rollout_fragment_length), i.e. every vector step when num_envs >= train_every: with
    # one env, the new transitions' priorities are computed in one pass per fragment.
    fragment = max(1, config.train_every // n)
    label_bits = np.arange(n_labels, dtype=np.uint64)

    if checkpoint is None:
        random.seed(config.seed)
        np.random.seed(config.seed)  # noqa: NPY002 - for library code using the global RNG
        torch.manual_seed(config.seed)
        obs, _ = envs.reset(seed=config.seed)
        steps_done = updates_done = episodes_done = 0
        next_log, next_checkpoint = config.log_interval, config.checkpoint_interval
        ep_return = np.zeros(n, dtype=np.float64)
        ep_length = np.zeros(n, dtype=np.int64)
        ep_labels = np.zeros((n, n_labels), dtype=np.int64)
        recent = np.full(RECENT_EPISODES, np.nan)
        pending = []
        since_log_returns: list[float] = []
        since_log_lengths: list[int] = []
        learned = None
        episodes_log = runs.CsvLog(run_dir / runs.EPISODES, (*runs.EPISODE_COLUMNS, *labels))
        clusters_log = runs.CsvLog(run_dir / runs.CLUSTERS, runs.CLUSTER_COLUMNS)
        metrics_log = runs.CsvLog(run_dir / runs.METRICS, runs.METRIC_COLUMNS)
    else:
        try:
            agent.load_state_dict(checkpoint["agent"])
            buffer.load_state_dict(checkpoint["buffer"])
            c = checkpoint["loop"]
            obs = c["obs"]
            steps_done, updates_done, episodes_done = (
                c["steps_done"], c["updates_done"], c["episodes_done"])
            next_log, next_checkpoint = c["next_log"], c["next_checkpoint"]
            ep_return, ep_length, ep_labels, recent = (
                c["ep_return"], c["ep_length"], c["ep_labels"], c["recent"])
            pending = list(c.get("pending", []))
            # (checkpoints written before metrics.csv existed lack these three)
            since_log_returns = list(c.get("since_log_returns", []))
            since_log_lengths = list(c.get("since_log_lengths", []))
            learned = c.get("learned")
            random.setstate(checkpoint["rng"]["python"])
            np.random.set_state(checkpoint["rng"]["numpy"])  # noqa: NPY002
            torch.set_rng_state(checkpoint["rng"]["torch"])
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise runs.CheckpointError(
                f"checkpoint of {run_dir} does not fit this run: {type(exc).__name__}: {exc}"
            ) from None
        episodes_log = runs.CsvLog(run_dir / runs.EPISODES, (*runs.EPISODE_COLUMNS, *labels),
                                   truncate_to=c["episodes_bytes"])
        clusters_log = runs.CsvLog(run_dir / runs.CLUSTERS, runs.CLUSTER_COLUMNS,
                                   truncate_to=c["clusters_bytes"])
        metrics_log = runs.CsvLog(run_dir / runs.METRICS, runs.METRIC_COLUMNS,
                                  truncate_to=c.get("metrics_bytes"))
    runs.write_status(run_dir, steps_done, config.total_steps, complete=False)
    tb = _tensorboard(run_dir, config, purge_step=steps_done if checkpoint else None)
    bar = _progress(config, steps_done)
    end = config.total_steps if stop_at is None else min(stop_at, config.total_steps)
    t_log, steps_at_log = time.perf_counter(), steps_done

    def save() -> None:
        loop_state = {
            "obs": obs, "steps_done": steps_done, "updates_done": updates_done,
            "episodes_done": episodes_done, "next_log": next_log,
            "next_checkpoint": next_checkpoint, "ep_return": ep_return,
            "ep_length": ep_length, "ep_labels": ep_labels, "recent": recent,
            "pending": pending, "since_log_returns": since_log_returns,
            "since_log_lengths": since_log_lengths, "learned": _copy_learned(learned),
            "episodes_bytes": episodes_log.flush(), "clusters_bytes": clusters_log.flush(),
            "metrics_bytes": metrics_log.flush(),
        }
        rng = {"python": random.getstate(), "numpy": np.random.get_state(),  # noqa: NPY002
               "torch": torch.get_rng_state()}
        runs.save_checkpoint(run_dir, {
            "config": config.to_dict(), "agent": agent.state_dict(),
            "buffer": buffer.state_dict(), "envs": env_state(envs), "rng": rng, "loop": loop_state,
        })
        runs.write_status(run_dir, steps_done, config.total_steps,
                          complete=steps_done >= config.total_steps)

    with _stop_on_sigint() as interrupted:
        try:
            while steps_done < end and not interrupted():
                actions = agent.act(obs, steps_done)
                next_obs, rewards, terminated, truncated, infos = envs.step(actions)
                done = np.logical_or(terminated, truncated)
                real_next_obs = _with_final_obs(next_obs, infos, done)
                masks = infos["explanation"] if n_labels else None
                stored_done = done if timeouts_terminal else terminated
                step = (obs, actions, rewards, real_next_obs, stored_done,
                        masks if masks_needed else None)
                pending.append(_copy_tree(step) if fragment > 1 else step)
                if len(pending) >= fragment:
                    obs_f, act_f, rew_f, next_f, done_f, masks_f = _concat_steps(pending)
                    buffer.add(obs_f, act_f, rew_f, next_f, done_f, explanations=masks_f,
                               priorities=insert_priorities(obs_f, act_f, rew_f, next_f,
                                                            done_f))
                    pending.clear()
                obs = next_obs
                steps_done += n

                ep_return += rewards
                ep_length += 1
                if n_labels:
                    bits = (np.asarray(masks, dtype=np.uint64)[:, None] >> label_bits) & 1
                    ep_labels += bits.view(np.int64)
                if done.any():
                    ended = np.flatnonzero(done)
                    returns, lengths = ep_return[ended], ep_length[ended]
                    episodes_log.write_text(runs.format_episode_rows(
                        steps_done, returns, lengths, ep_labels[ended]))
                    for r in returns.tolist():
                        recent[episodes_done % RECENT_EPISODES] = r
                        episodes_done += 1
                    since_log_returns.extend(returns.tolist())
                    since_log_lengths.extend(lengths.tolist())
                    ep_return[ended] = 0.0
                    ep_length[ended] = 0
                    ep_labels[ended] = 0

                if steps_done >= config.learning_starts:
                    due = ((steps_done - config.learning_starts) // config.train_every + 1
                           ) * config.gradient_steps
                    while updates_done < due:
                        batch = buffer.sample(config.batch_size)
                        td_errors = agent.learn(batch, steps_done)
                        if config.replay != "uniform":
                            buffer.update_priorities(batch.indices, td_errors)
                        updates_done += 1
                        learned = (agent.metrics, batch.weights, td_errors)

                if steps_done >= next_log:
                    stats = _cluster_stats(buffer)
                    clusters_log.write_text(runs.format_cluster_rows(steps_done, stats))
                    now = time.perf_counter()
                    rate = (steps_done - steps_at_log) / max(now - t_log, 1e-9)
                    metrics_log.write_text(runs.format_metrics_row(_metrics_row(
                        steps_done, updates_done, learned, buffer, stats, since_log_returns,
                        since_log_lengths, rate)))
                    if tb is not None:
                        _log_scalars(tb, steps_done, rate, since_log_returns,
                                     since_log_lengths, stats, agent, updates_done)
                    since_log_returns.clear()
                    since_log_lengths.clear()
                    t_log, steps_at_log = now, steps_done
                    if bar is not None:
                        bar.set_postfix(_postfix(recent, len(stats)), refresh=False)
                    while next_log <= steps_done:
                        next_log += config.log_interval
                if steps_done >= next_checkpoint:
                    save()
                    while next_checkpoint <= steps_done:
                        next_checkpoint += config.checkpoint_interval
                if bar is not None:
                    bar.update(min(n, config.total_steps - bar.n))
                if callback is not None and callback(steps_done):
                    break
            save()
        finally:
            episodes_log.close()
            clusters_log.close()
            metrics_log.close()
            if tb is not None:
                tb.close()
            if bar is not None:
                bar.close()
            envs.close()
    return run_dir


def _copy_tree(value: Any) -> Any:
    """A copy of nested tuples/dicts of arrays (vector envs may reuse their output arrays)."""
    if isinstance(value, tuple):
        return tuple(_copy_tree(v) for v in value)
    if isinstance(value, dict):
        return {k: _copy_tree(v) for k, v in value.items()}
    return None if value is None else np.array(value, copy=True)


def _concat_steps(steps: list[tuple]) -> tuple:
    """The vector steps of a fragment as one batch (one row per env per step, in order)."""
    if len(steps) == 1:
        return steps[0]

    def cat(values: list[Any]) -> Any:
        if values[0] is None:
            return None
        if isinstance(values[0], dict):
            return {k: np.concatenate([v[k] for v in values]) for k in values[0]}
        return np.concatenate(values)

    return tuple(cat([step[i] for step in steps]) for i in range(len(steps[0])))


def _insert_priorities(config: TrainConfig, agent: Any) -> Callable[..., np.ndarray | None]:
    """The priorities new transitions enter the buffer with, per ``insert_priority``:
    ``"max"`` leaves them to the buffer (the largest so far), ``"one"`` gives 1 (RLlib's PER),
    ``"computed"`` gives ``(|δ| + eps) ** alpha`` from the agent's TD errors of the new
    transitions under its current networks, in one batched pass (the authors' XAER)."""
    if config.insert_priority == "one":
        return lambda obs, *rest: np.ones(len(rest[1]), dtype=np.float64)
    if config.insert_priority != "computed":
        return lambda *transition: None

    from xaer.replay import ReplayBatch

    def computed(obs: Any, action: Any, reward: Any, next_obs: Any, done: Any) -> np.ndarray:
        ones = np.ones(len(reward), dtype=np.float32)
        batch = ReplayBatch(obs, action, reward, next_obs, done, ones,
                            np.zeros(len(reward), dtype=np.int64))
        td = np.abs(np.asarray(agent.td_errors(batch), dtype=np.float64))
        return (td + config.eps) ** config.alpha

    return computed


def _with_final_obs(next_obs: Any, infos: dict[str, Any], done: np.ndarray) -> Any:
    """``next_obs`` with each finished episode's final observation in its row."""
    if not done.any():
        return next_obs
    final, has = infos["final_obs"], np.asarray(infos.get("_final_obs", done))
    rows = np.flatnonzero(has)
    if isinstance(next_obs, dict):
        out = {k: v.copy() for k, v in next_obs.items()}
        for k in out:
            if isinstance(final, dict):
                out[k][rows] = final[k][rows]
            else:
                for i in rows:  # SyncVectorEnv: one observation object per finished episode
                    out[k][i] = final[i][k]
        return out
    out = next_obs.copy()
    if isinstance(final, np.ndarray) and final.dtype != object:
        out[rows] = final[rows]
    else:
        for i in rows:
            out[i] = final[i]
    return out


def _cluster_stats(buffer: Any) -> dict[str, dict[str, Any]]:
    """Per-cluster figures of ``buffer.cluster_stats()`` under the clusters.csv names."""
    clusters = buffer.cluster_stats()["clusters"]
    return {
        str(name): {"size": s["size"], "priority_mass": s["priority_mass"],
                    "p_cluster": s["probability"], "samples": s["times_sampled"]}
        for name, s in clusters.items()
    }


Learned = tuple[dict[str, Any], np.ndarray, np.ndarray]  # agent.metrics, weights, |TD errors|


def _copy_learned(learned: Learned | None) -> Learned | None:
    """The last gradient step's figures, copied for a checkpoint."""
    if learned is None:
        return None
    metrics, weights, td = learned
    return dict(metrics), np.array(weights, copy=True), np.array(td, copy=True)


def _metrics_row(step: int, updates: int, learned: Learned | None, buffer: Any,
                 stats: dict[str, dict[str, Any]], returns: list[float], lengths: list[int],
                 rate: float) -> dict[str, float | int | None]:
    """One ``metrics.csv`` row (``runs.METRIC_COLUMNS``): the last gradient step's loss, Q
    mean, |TD error| and importance weights, the buffer's fill and non-empty clusters, the
    episodes since the last row, and the steps per second."""
    row: dict[str, float | int | None] = {
        "step": step, "gradient_steps": updates,
        "buffer_fill": len(buffer) / buffer.capacity,
        "clusters": sum(1 for s in stats.values() if s["size"] > 0),
        "steps_per_second": rate,
    }
    if learned is not None:
        metrics, weights, td = learned
        row["loss"] = metrics.get("loss", metrics.get("critic_loss"))
        row["q_mean"] = metrics.get("q_mean")
        row["td_error_mean"], row["td_error_max"] = float(np.mean(td)), float(np.max(td))
        row["importance_weight_mean"] = float(np.mean(weights))
    if returns:
        row["episode_return"] = float(np.mean(returns))
        row["episode_length"] = float(np.mean(lengths))
    return row


def _postfix(recent: np.ndarray, n_clusters: int) -> dict[str, Any]:
    mean = float(np.nanmean(recent)) if np.isfinite(recent).any() else float("nan")
    return {"return": f"{mean:.3g}", "clusters": n_clusters}


def _log_scalars(tb: Any, step: int, rate: float, returns: list[float], lengths: list[int],
                 stats: dict[str, dict[str, Any]], agent: Any, updates: int) -> None:
    tb.add_scalar("charts/steps_per_second", rate, step)
    tb.add_scalar("charts/gradient_steps", updates, step)
    if returns:
        tb.add_scalar("charts/episode_return", float(np.mean(returns)), step)
        tb.add_scalar("charts/episode_length", float(np.mean(lengths)), step)
    tb.add_scalar("replay/clusters", len(stats), step)
    for name, value in getattr(agent, "metrics", {}).items():
        if isinstance(value, int | float | np.floating | np.integer):
            tb.add_scalar(f"agent/{name}", float(value), step)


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
    return SummaryWriter(str(run_dir / runs.TENSORBOARD), purge_step=purge_step)


def _progress(config: TrainConfig, steps_done: int) -> Any:
    if not config.progress:
        return None
    from tqdm import tqdm

    return tqdm(total=config.total_steps, initial=steps_done, unit="step", unit_scale=True,
                dynamic_ncols=True, mininterval=0.5)


@contextmanager
def _stop_on_sigint():
    """While active, Ctrl-C asks the loop to stop after its iteration (a second one aborts)."""
    flag = {"stop": False}

    def handler(signum: int, frame: Any) -> None:
        if flag["stop"]:
            raise KeyboardInterrupt
        flag["stop"] = True

    try:
        previous = signal.signal(signal.SIGINT, handler)
    except ValueError:  # not the main thread: no handler, the loop runs to its end
        previous = None
    try:
        yield lambda: flag["stop"]
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def _new_run_dir(config: TrainConfig, root: str | Path = "runs") -> Path:
    base = Path(root) / run_name(config)
    path, k = base, 1
    while path.exists():
        k += 1
        path = base.with_name(f"{base.name}-{k}")
    return path


def run_name(config: TrainConfig) -> str:
    """A stable folder name for a run: ``<task>__<algo>__<variant>__seed<seed>``."""
    resolved = config.with_variant()
    task = resolved.env_id.split("/")[-1]
    return f"{task}__{resolved.algo or 'auto'}__{resolved.variant}__seed{resolved.seed}"


# -- command line ----------------------------------------------------------------------------

_ALIASES = {"env_id": ("--env",), "total_steps": ("--steps",)}
_DICT_FIELDS = ("env_kwargs", "agent")


def build_parser(prog: str = "xaer train") -> argparse.ArgumentParser:
    """``xaer train``'s options: one per config field, plus ``--config`` and ``--resume``."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Train one agent on one task; every TrainConfig field is an option "
                    "(values are YAML: 2e6, true, null). See docs/training.md.",
    )
    parser.add_argument("--config", metavar="FILE.yaml", help="read fields from a YAML file "
                        "(options given here override it)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run")
    parser.add_argument("--run-dir", metavar="DIR", help="where to write the run "
                        "(default runs/<task>__<algo>__<variant>__seed<seed>)")
    parser.add_argument("--stop-at", metavar="STEPS", help="stop with a checkpoint once this "
                        "many env steps are done; resume later with --resume")
    fields = parser.add_argument_group("config fields")
    for f in dataclasses.fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        names = (*_ALIASES.get(f.name, ()), flag)
        text = FIELD_HELP[f.name].replace("%", "%%")
        if f.name in _DICT_FIELDS:
            fields.add_argument(*names, dest=f.name, action="append", metavar="KEY=VALUE",
                                help=f"{text} (one entry per option, repeatable)")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            fields.add_argument(*names, dest=f.name, metavar="VALUE", help=f"{text} (required)")
        else:
            fields.add_argument(*names, dest=f.name, metavar="VALUE",
                                help=f"{text} (default: {_yaml_text(f.default)})")
    return parser


def _yaml_text(value: Any) -> str:
    """A default as it would be typed on the command line (YAML: null, true, 16384)."""
    if value is None or isinstance(value, bool):
        return yaml.safe_dump(value).split("\n")[0]
    return str(value)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The TrainConfig an ``xaer train`` command line describes (YAML file, then options)."""
    overrides: dict[str, Any] = {}
    for f in dataclasses.fields(TrainConfig):
        value = getattr(args, f.name)
        if value is None:
            continue
        if f.name in _DICT_FIELDS:
            overrides[f.name] = dict(_key_value(item, f.name) for item in value)
        elif f.name in ("env_id", "algo", "replay", "variant", "cluster_priority",
                        "cluster_choice", "drop", "device", "explainer"):
            overrides[f.name] = None if value.lower() in ("none", "null") else value
        else:
            overrides[f.name] = _yaml_value(value, f.name)
    if args.config:
        return TrainConfig.from_yaml(args.config, **overrides)
    return TrainConfig.from_dict(overrides, source="command line")


def _key_value(item: str, name: str) -> tuple[str, Any]:
    key, sep, value = item.partition("=")
    if not sep or not key:
        raise ConfigError(f"--{name.replace('_', '-')} expects KEY=VALUE, got {item!r}")
    return key, _yaml_value(value, key)


def _yaml_value(text: str, name: str) -> Any:
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        raise ConfigError(f"cannot read the value {text!r} of {name}") from None
    if isinstance(value, str):  # YAML 1.1 reads 1e-3 as text; a number is meant
        try:
            number = float(value.replace("_", ""))
        except ValueError:
            return value
        return int(number) if number.is_integer() and "." not in value else number
    return value


def main(argv: list[str] | None = None, prog: str = "xaer train") -> int:
    """``xaer train [--config FILE.yaml] [--FIELD VALUE ...] | --resume RUN_DIR``."""
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    try:
        stop_at = None if args.stop_at is None else int(float(args.stop_at))
        if args.resume:
            given = [f.name for f in dataclasses.fields(TrainConfig)
                     if getattr(args, f.name) is not None]
            if given or args.config or args.run_dir:
                parser.error("--resume takes the run's own config; drop "
                             + ", ".join(["--config"] * bool(args.config)
                                         + ["--run-dir"] * bool(args.run_dir)
                                         + ["--" + g.replace("_", "-") for g in given]))
            run_dir = resume(args.resume, stop_at=stop_at)
        else:
            run_dir = train(config_from_args(args), args.run_dir, stop_at=stop_at)
    except (ConfigError, TrainError, runs.CheckpointError, ValueError, TypeError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    status = runs.read_status(run_dir)
    state = "complete" if status["complete"] else "stopped (resume with --resume)"
    print(f"{run_dir}: {status['steps_done']} of {status['total_steps']} steps, {state}")
    return 0
