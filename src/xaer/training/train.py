"""Train one agent on one task with one replay scheme and one seed (``xaer train``).

This module starts and resumes runs; the work is split by job:

* ``vector_envs``: the vector env of a task (:func:`make_envs`, :func:`explanation_labels`);
* ``builders``: the algorithm, the agent and the replay buffer (a user's own buffer class
  too, ``replay_buffer_class``);
* ``loop``: the training loop and its one :class:`~xaer.training.loop.LoopState`;
* ``checkpoints``: the checkpoint format, writing one of a run and restoring a run from it;
* ``env_state``: a vector env's state as arrays, so that checkpoints hold no code;
* ``run_logs``: where a run's figures go (its CSV logs, TensorBoard, the progress bar);
* ``runs``: the run folder, the one module that knows its files: their names and columns,
  their writers and typed readers, and the lock;
* ``provenance``: the code, libraries and CPU that made a run (in status.json);
* ``xaer.commands.train``: the ``xaer train`` command line (it imports this module, not the
  reverse).

Python API::

    from xaer.training.config import TrainConfig
    from xaer.training.train import train, resume
    run_dir = train(TrainConfig(env_id="xaer/GridDrive-Medium-v0", algo="dqn",
                                variant="how+why", total_steps=200_000))
    resume(run_dir)  # continues an interrupted run exactly where its checkpoint left it
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import shlex
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym

from xaer.training import checkpoints, runs
from xaer.training.builders import TrainError, build_learner, pick_algo
from xaer.training.config import (
    BOOKKEEPING_FIELDS,
    PRESET_FIELDS,
    RESUME_SETTINGS,
    ConfigError,
    TrainConfig,
    resolve,
    resolved_field,
)
from xaer.training.loop import (
    Callback,
    LoopState,
    flush_denormals,
    run_loop,
    seed_everything,
)
from xaer.training.projection import WallClock, budget_line
from xaer.training.run_logs import RunLogs
from xaer.training.vector_envs import explanation_labels, make_envs

if TYPE_CHECKING:
    from xaer.agents.protocol import AgentProtocol
    from xaer.replay.protocol import ReplayBufferProtocol

_log = logging.getLogger("xaer.train")

__all__ = ["default_run_dir", "resume", "run_name", "run_one", "stored_differences", "train"]


def _say(text: str) -> None:
    """A line on stderr, beside the progress bar (also on stderr)."""
    print(text, file=sys.stderr, flush=True)


def train(config: TrainConfig, run_dir: str | Path | None = None,
          stop_at: int | None = None, callback: Callback | None = None,
          allow_no_learning: bool = False) -> Path:
    """Train one run from scratch into ``run_dir`` (default ``runs/<name>``,
    :func:`run_name`); return it.

    A folder that already holds a run (its ``config.yaml``), the default one included, is
    refused with the command that continues it (:func:`resume`): a run's folder is its
    identity, so training the same config again means resuming it, and another run needs
    another folder. A budget that ends before ``learning_starts`` (no gradient step, an
    empty metrics.csv) is a :class:`ConfigError` unless ``allow_no_learning``.

    ``stop_at``: stop (with a checkpoint, the run left incomplete and resumable) once that
    many env steps are done — for time-sliced jobs; :func:`resume` continues the run.
    ``callback(record)`` is called after every vector step with a
    :class:`~xaer.training.loop.StepRecord` (steps, latest episode returns, the learner's
    latest metrics); ``record.stop()`` or returning True stops the run the same way
    (early stopping, custom logging, timing).
    """
    if run_dir is not None and runs.holds_run(run_dir):
        raise TrainError(_holds_a_run(Path(run_dir)))
    with flush_denormals():  # from before torch's worker threads start: they inherit it
        envs, resolved, agent, buffer = _build_new(config, learns=not allow_no_learning)
        run_dir = default_run_dir(resolved) if run_dir is None else Path(run_dir)
        with contextlib.ExitStack() as held:
            try:
                run_dir.mkdir(parents=True, exist_ok=True)
                held.enter_context(runs.run_lock(run_dir, "train or resume"))
                if runs.holds_run(run_dir):  # another process started it meanwhile
                    raise TrainError(_holds_a_run(run_dir))
                runs.check_no_links(run_dir)
            except BaseException:
                envs.close()
                raise
            _run(resolved, run_dir, envs, agent, buffer, None, stop_at, callback)
        return run_dir


def default_run_dir(config: TrainConfig, root: str | Path = "runs") -> Path:
    """Where a run of ``config`` (resolved: its algorithm known) goes without ``run_dir``:
    ``runs/<task>__<algo>__<variant>__seed<seed>``, the same folder every time."""
    return Path(root) / run_name(config)


def _holds_a_run(run_dir: Path) -> str:
    """Why ``train`` does not start a run in ``run_dir``, and the command that continues the
    run it holds."""
    command = f"xaer train --resume {shlex.quote(str(run_dir))}"
    elsewhere = "train into another folder (--run-dir DIR; train(config, run_dir))"
    with contextlib.suppress(runs.CheckpointError):  # a damaged status: said on resume
        if runs.is_complete(run_dir):
            return (f"{run_dir} already holds a run, complete; {elsewhere} or remove the "
                    "folder to train it again")
    if not checkpoints.has_checkpoint(run_dir):
        return (f"{run_dir} already holds a run that stopped before its first checkpoint; "
                f"{command} trains it again from step 0 (the same run), or {elsewhere}")
    return f"{run_dir} already holds a run; continue it with {command}, or {elsewhere}"


def _build_new(config: TrainConfig, learns: bool
               ) -> tuple[gym.vector.VectorEnv, TrainConfig, AgentProtocol,
                          ReplayBufferProtocol]:
    """The vector env, the resolved config, the agent and the buffer of a run started from
    step 0 (the envs closed again if anything after them fails). The envs come first: they
    tell the algorithm and whether the task has explanations, which :func:`resolve` takes;
    their count is the config's, or the preset's, as ``resolve`` records it. ``learns``: a
    budget that ends before the first gradient step is refused."""
    num_envs = config.num_envs
    envs = _make_envs(config, PRESET_FIELDS[config.preset]["num_envs"] if num_envs is None
                      else num_envs)
    try:
        labels = explanation_labels(envs)
        algo = pick_algo(config.algo, envs.single_action_space, config.env_id)
        resolved = resolve(config, algo, labels=bool(labels), learns=learns)
        agent, buffer = build_learner(resolved, envs, labels)
    except BaseException:
        envs.close()
        raise
    return envs, resolved, agent, buffer


def resume(run_dir: str | Path, stop_at: int | None = None,
           callback: Callback | None = None, settings: Mapping[str, Any] | None = None
           ) -> Path:
    """Continue the run in ``run_dir`` from its latest checkpoint, as if never stopped.

    The vector env is built afresh from ``config.yaml`` and given the checkpoint's env state;
    an env whose state could not be saved as arrays (see ``xaer.training.env_state``) is
    reset instead, starting new episodes. A run that stopped before its first checkpoint
    (killed while writing it) is trained again from step 0 in place, which is the same run;
    its provenance entries are kept. ``stop_at`` and ``callback`` as for :func:`train`.

    ``settings`` changes how the run goes on, not what it learns: ``RESUME_SETTINGS``
    (threads, progress, tensorboard, log and checkpoint intervals; ``device`` only to the
    device it ran on, since results differ across devices). The change goes into
    ``config.yaml`` and, with the values before and after, into the resume's provenance
    entry (``settings``); anything else is a :class:`ConfigError`.
    """
    run_dir = Path(run_dir)
    config = with_settings(runs.read_config(run_dir), settings or {}, run_dir)
    with runs.run_lock(run_dir, "train or resume"):
        return _resume_locked(run_dir, config, stop_at, callback)


def with_settings(config: TrainConfig, settings: Mapping[str, Any], run_dir: Path
                  ) -> TrainConfig:
    """``config`` with the run settings a resume may change (see :func:`resume`)."""
    fixed = sorted(set(settings) - {*RESUME_SETTINGS, "device"})
    if fixed:
        raise ConfigError(f"a resume takes the run's own config; only "
                          f"{', '.join(RESUME_SETTINGS)} may change (not {', '.join(fixed)})")
    if settings.get("device", config.device) != config.device:
        raise ConfigError(f"device: {run_dir} ran on {config.device!r}, and results differ "
                          f"across devices; resume it on {config.device!r}")
    return dataclasses.replace(config, **settings)


def _resume_locked(run_dir: Path, config: TrainConfig, stop_at: int | None,
                   callback: Callback | None) -> Path:
    runs.check_no_links(run_dir)
    status = runs.read_status(run_dir, config.total_steps)
    if not checkpoints.has_checkpoint(run_dir) and not status.complete:
        _log.warning("%s stopped before its first checkpoint: training it again from step 0 "
                     "(the same run)", run_dir)
        runs.remove_tensorboard(run_dir)  # its curves would show twice
        with flush_denormals():
            envs, resolved, agent, buffer = _build_new(config, learns=False)
            _run(resolved, run_dir, envs, agent, buffer, None, stop_at, callback)
        return run_dir
    checkpoint = checkpoints.load_checkpoint(run_dir, config)
    saved = checkpoint["config"]
    settings = {name: [saved.get(name), getattr(config, name)] for name in RESUME_SETTINGS
                if saved.get(name) != getattr(config, name)}
    if status.complete:
        done = checkpoint.get("loop", {}).get("steps_done") if isinstance(
            checkpoint.get("loop"), dict) else None
        if not isinstance(done, int) or done < config.total_steps:
            raise runs.CheckpointError(
                f"{runs.status_path(run_dir)} says the run is complete, but its checkpoint is at "
                f"step {done!r:.20} of {config.total_steps:,}; the status was changed or "
                "damaged (remove status.json to resume from the checkpoint)")
        return run_dir
    runs.check_log_prefixes(run_dir, checkpoint.get("logs"), checkpoint.get("log_prefixes"))
    with flush_denormals():
        envs = _make_envs(config, resolved_field(config.num_envs, "num_envs"))
        try:
            agent, buffer = build_learner(config, envs, explanation_labels(envs), run_dir)
            resumed = checkpoints.restore_checkpoint(checkpoint, run_dir, config, agent, buffer,
                                                     envs)
        except BaseException:
            envs.close()
            raise
        state = resumed[0]
        for name, due in (("log_interval", "next_log"), ("checkpoint_interval",
                                                          "next_checkpoint")):
            if name in settings:  # the new interval from here on: its next multiple
                interval = getattr(config, name)
                setattr(state, due, (state.steps_done // interval + 1) * interval)
        _run(config, run_dir, envs, agent, buffer, resumed, stop_at, callback, settings)
        return run_dir


def _make_envs(config: TrainConfig, num_envs: int) -> gym.vector.VectorEnv:
    """The run's vector env; one that does not fit in memory is a :class:`TrainError`
    naming ``num_envs``."""
    try:
        return make_envs(config.env_id, num_envs, config.env_kwargs, config.explainer)
    except MemoryError:
        raise TrainError(f"num_envs {num_envs:,}: {config.env_id}'s vector env does not fit in "
                         "this machine's memory; use fewer copies") from None


def _run(config: TrainConfig, run_dir: Path, envs: gym.vector.VectorEnv,
         agent: AgentProtocol, buffer: ReplayBufferProtocol,
         resumed: tuple[LoopState, dict[str, int]] | None, stop_at: int | None,
         callback: Callback | None, settings: dict[str, list[Any]] | None = None) -> None:
    """Record the start in the run folder, open its logs and run the loop, closing
    everything however it ends. ``resumed``: a checkpoint's loop state and log-file lengths
    (:func:`checkpoints.restore_checkpoint`); None starts a new run from seeded, freshly
    reset envs.
    ``settings``: the run settings a resume changed (recorded, :func:`runs.record_start`)."""
    with contextlib.ExitStack() as cleanup:
        cleanup.callback(envs.close)
        runs.remove_temporaries(run_dir)
        labels = explanation_labels(envs)
        steps_done = 0 if resumed is None else resumed[0].steps_done
        record = runs.record_start(run_dir, config, steps_done, new=resumed is None,
                                   settings=settings)
        end = config.total_steps if stop_at is None else min(stop_at, config.total_steps)
        if config.progress:  # before the progress bar, which stays below it
            _say(budget_line(config, steps_done, end))
        logs = RunLogs(run_dir, config, labels, steps_done, None if resumed is None else resumed[1])
        cleanup.callback(logs.close)
        if resumed is None:
            seed_everything(config.seed)
            obs, _ = envs.reset(seed=config.seed)
            state = LoopState.start(config, obs, len(labels))
        else:
            state = resumed[0]
        clock = WallClock(config, steps_done, end) if config.progress else None
        writer = checkpoints.Checkpoints(run_dir, record, agent, buffer, envs, logs)
        run_loop(config, envs, agent, buffer, state, logs, writer.save, stop_at, callback, clock)


def run_name(config: TrainConfig) -> str:
    """A stable folder name for a run: ``<task>__<algo>__<variant>__seed<seed>``, ``auto``
    for an algorithm the env is still to choose, the variant as :func:`resolve` names it."""
    if config.variant is None:  # not resolved yet (a resolved config names its variant)
        config = resolve(config, warn=False)
    task = config.env_id.split("/")[-1]
    return f"{task}__{config.algo or 'auto'}__{config.variant}__seed{config.seed}"


def stored_differences(config: TrainConfig, run_dir: Path) -> list[str]:
    """``field old → new`` for each setting of ``config`` (resolved as a run would be) that
    differs from the run stored in ``run_dir`` (bookkeeping fields aside); empty when the
    folder holds no run or the same one."""
    if not runs.holds_run(run_dir):
        return []
    stored = runs.read_config(run_dir).to_dict()
    planned = resolve(config, config.algo or stored["algo"], warn=False).to_dict()
    return [f"{k} {stored.get(k)!r} → {planned.get(k)!r}"
            for k in sorted(set(stored) | set(planned))
            if k not in BOOKKEEPING_FIELDS and stored.get(k) != planned.get(k)]


def run_one(config: TrainConfig, run_dir: Path, callback: Callback | None = None,
            force: bool = False) -> str:
    """Bring one run to completion: skip it if complete, resume it, or start it afresh (what
    each cell of ``xaer grid`` runs, on either backend).

    A folder holding a run of other settings than ``config`` is left alone and reported
    (``"differs: field old → new, ..."``), unless ``force``: then it is replaced by a new
    run. ``callback`` as for ``train``: returning True stops the run with a checkpoint (the
    Ray backend's stop request).
    """
    differences = stored_differences(config, run_dir)
    if differences and not force:
        return f"differs: {'; '.join(differences)} (rerun with --force to replace it)"
    if differences:
        runs.clear_run(run_dir)
        train(config, run_dir, callback=callback)
        status = runs.read_status(run_dir)
        return f"replaced ({'; '.join(differences)}), " + (
            "complete" if status.complete else f"stopped at step {status.steps_done}")
    if runs.is_complete(run_dir):
        return "skipped (complete)"
    if checkpoints.has_checkpoint(run_dir):
        resume(run_dir, callback=callback)
        how = "resumed"
    else:
        if run_dir.exists():  # started but stopped before its first checkpoint
            runs.clear_run(run_dir)
        train(config, run_dir, callback=callback)
        how = "trained"
    status = runs.read_status(run_dir)
    if status.complete:
        return f"{how}, complete"
    return f"{how}, stopped at step {status.steps_done}"
