"""The training loop and its state.

CleanRL-style and linear (:func:`run_loop`): a vector env steps ``num_envs`` copies of the
task with one batched forward pass of the agent per step; every transition goes into the
replay buffer in one call (explanations as bit masks, the buffer's fast path); after
``learning_starts`` env steps the agent takes ``gradient_steps`` gradient steps of
``batch_size`` per ``train_every`` env steps (the paper's replay ratio: one batch of 256 per
64 env steps) and the sampled transitions' priorities are updated from their TD errors.

Everything the loop carries from one step to the next is one :class:`LoopState`; the loop
hands it to the run's checkpoint writer (:class:`xaer.training.checkpoints.Checkpoints`),
which stores it with the agent's, the buffer's, the vector env's and the RNGs' state.
"""

from __future__ import annotations

import dataclasses
import logging
import random
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from xaer.training.config import TrainConfig, resolved_field
from xaer.training.projection import WallClock
from xaer.training.run_logs import Learned, RunLogs, Snapshot

if TYPE_CHECKING:  # xaer.agents imports torch and xaer.replay numba: only once a run starts
    from xaer.agents.protocol import AgentProtocol, LearnMetrics
    from xaer.replay.protocol import ReplayBufferProtocol

RECENT_EPISODES = 100  # the progress bar's "recent mean return" window
_NO_RETURNS = np.zeros(0, dtype=np.float64)  # a StepRecord's returns at most steps
_NO_RETURNS.flags.writeable = False
_log = logging.getLogger("xaer.train")


class DivergedError(ValueError):
    """A gradient step gave non-finite TD errors: the run stops there (its checkpoint and
    logs stay as they were at the last checkpoint and the rows since)."""


@dataclass
class StepRecord:
    """What a ``train`` callback gets after every vector step (:data:`Callback`).

    ``steps``: env steps done; ``updates``: gradient steps done; ``episodes``: episodes
    finished; ``returns``: the returns of the episodes that ended at this vector step
    (often none); ``metrics``: the learner's latest :class:`~xaer.agents.protocol.LearnMetrics`
    (None before the first gradient step); :attr:`recent_returns`: the last (up to 100)
    episode returns, oldest first. :meth:`stop` (or returning True) stops the run after
    this step with a checkpoint, resumable, as ``stop_at`` does.
    """

    steps: int
    updates: int
    episodes: int
    returns: np.ndarray
    metrics: LearnMetrics | None
    _recent: np.ndarray = field(repr=False)
    stopped: bool = False

    @property
    def recent_returns(self) -> np.ndarray:
        """The returns of the last (up to ``RECENT_EPISODES``) episodes, oldest first."""
        if self.episodes <= RECENT_EPISODES:
            return self._recent[:self.episodes].copy()
        return np.roll(self._recent, -(self.episodes % RECENT_EPISODES))

    def stop(self) -> None:
        """Stop the run after this vector step (a checkpoint; ``resume`` continues it)."""
        self.stopped = True


# A train callback: called with a StepRecord after every vector step; True (or
# record.stop()) stops the run.
Callback = Callable[[StepRecord], "bool | None"]


@dataclass
class LoopState:
    """Everything the training loop carries from one vector step to the next.

    ``pending`` holds the vector steps of the rollout fragment not yet stored; ``ep_*`` the
    running episodes' return, length and per-label step counts; ``recent`` the last
    ``RECENT_EPISODES`` returns (the progress bar); ``since_log_*`` the episodes that ended
    since the last metrics.csv row; ``learned`` the last gradient step's figures.
    """

    obs: Any
    ep_return: np.ndarray
    ep_length: np.ndarray
    ep_labels: np.ndarray
    next_log: int
    next_checkpoint: int
    steps_done: int = 0
    updates_done: int = 0
    episodes_done: int = 0
    recent: np.ndarray = field(default_factory=lambda: np.full(RECENT_EPISODES, np.nan))
    pending: list[tuple] = field(default_factory=list)
    since_log_returns: list[float] = field(default_factory=list)
    since_log_lengths: list[int] = field(default_factory=list)
    learned: Learned | None = None

    @classmethod
    def start(cls, config: TrainConfig, obs: Any, n_labels: int) -> LoopState:
        """The state of a new run whose envs were just reset to ``obs``."""
        n = resolved_field(config.num_envs, "num_envs")
        return cls(obs=obs, ep_return=np.zeros(n, dtype=np.float64),
                   ep_length=np.zeros(n, dtype=np.int64),
                   ep_labels=np.zeros((n, n_labels), dtype=np.int64),
                   next_log=config.log_interval, next_checkpoint=config.checkpoint_interval)

    def state_dict(self) -> dict[str, Any]:
        """The fields as plain data, for a checkpoint."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if self.learned is not None:
            learned = self.learned
            values["learned"] = (learned.metrics.to_dict(), np.array(learned.weights),
                                 np.array(learned.td_errors))
        return values

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> LoopState:
        """The state :meth:`state_dict` gave."""
        names = {f.name for f in dataclasses.fields(cls)}
        if set(state) != names:
            raise KeyError(f"loop state fields {sorted(set(state) ^ names)}")
        from xaer.agents.protocol import LearnMetrics

        learned = state["learned"]
        if learned is not None:
            metrics, weights, td_errors = learned
            learned = Learned(LearnMetrics.from_dict(metrics), weights, td_errors)
        return cls(**{**state, "pending": list(state["pending"]),
                      "since_log_returns": list(state["since_log_returns"]),
                      "since_log_lengths": list(state["since_log_lengths"]),
                      "learned": learned})

    def snapshot(self) -> Snapshot:
        """What the logs report now."""
        return Snapshot(self.steps_done, self.updates_done, self.recent,
                        self.since_log_returns, self.since_log_lengths, self.learned)

    def logged(self, log_interval: int) -> None:
        """A snapshot was written: the next one reports the episodes from now, at the next
        multiple of ``log_interval``."""
        self.since_log_returns.clear()
        self.since_log_lengths.clear()
        self.next_log = next_multiple(self.next_log, log_interval, self.steps_done)

    def check(self, config: TrainConfig, envs: gym.vector.VectorEnv) -> None:
        """Raise ``ValueError`` naming the field of a loaded state that does not fit this run
        (its envs' shapes, counters that cannot be, non-finite numbers)."""
        n = resolved_field(config.num_envs, "num_envs")
        for name in ("steps_done", "updates_done", "episodes_done", "next_log",
                     "next_checkpoint"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
                raise ValueError(f"loop state {name} must be a non-negative integer, "
                                 f"got {value!r:.40}")
        # name -> (value, its shape (None: any length on that axis), its dtype kind or None)
        arrays: dict[str, tuple[Any, tuple[int | None, ...], str | None]] = {
            "ep_return": (self.ep_return, (n,), "f"),
            "ep_length": (self.ep_length, (n,), "i"),
            "ep_labels": (self.ep_labels, (n, None), "i"),
            "recent": (self.recent, (RECENT_EPISODES,), "f")}
        obs_shape = envs.observation_space.shape
        if not isinstance(envs.observation_space, gym.spaces.Dict) and obs_shape is not None:
            arrays["obs"] = (self.obs, obs_shape, None)
        for name, (value, shape, kind) in arrays.items():
            ok = isinstance(value, np.ndarray) and value.ndim == len(shape) and all(
                want is None or have == want for have, want in zip(value.shape, shape,
                                                                    strict=False))
            if ok and kind is not None:
                ok = value.dtype.kind == kind
            if not ok:
                raise ValueError(f"loop state {name} must be an array of shape {shape}, got "
                                 f"{getattr(value, 'dtype', type(value).__name__)} "
                                 f"{getattr(value, 'shape', '')}")
            if value.dtype.kind == "i" and (value < 0).any():
                raise ValueError(f"loop state {name} holds negative counts")
            if name != "recent" and value.dtype.kind == "f" and not np.isfinite(value).all():
                raise ValueError(f"loop state {name} holds non-finite values")
        if not isinstance(self.pending, list) or len(self.pending) >= max(
                1, config.train_every // n) or not all(
                isinstance(step, tuple) and len(step) == 6 for step in self.pending):
            raise ValueError("loop state pending must hold fewer vector steps than a rollout "
                             "fragment, each (obs, actions, rewards, next_obs, done, masks)")
        step_shapes = (None if "obs" not in arrays else obs_shape, envs.action_space.shape,
                       (n,), None if "obs" not in arrays else obs_shape, (n,))
        for i, step in enumerate(self.pending):
            for value, step_shape in zip(step, step_shapes, strict=False):
                if step_shape is not None and np.shape(value) != step_shape:
                    raise ValueError(f"loop state pending step {i} holds an array of shape "
                                     f"{np.shape(value)} where this run's is {step_shape}")
        if not all(isinstance(x, int | float) and np.isfinite(x)
                   for x in (*self.since_log_returns, *self.since_log_lengths)):
            raise ValueError("loop state since_log_returns and since_log_lengths must hold "
                             "finite numbers")

    def start_new_episodes(self, obs: Any) -> None:
        """Forget the running episodes (they get no episodes.csv row): the envs were reset."""
        self.obs = obs
        self.ep_return[:] = 0.0
        self.ep_length[:] = 0
        self.ep_labels[:] = 0

    def count_step(self, rewards: np.ndarray, masks: np.ndarray | None, done: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Add one vector step to the running episodes; the return, length and label counts
        of those that ended with it (None if none did)."""
        self.ep_return += rewards
        self.ep_length += 1
        n_labels = self.ep_labels.shape[1]
        if n_labels:
            label_bits = np.arange(n_labels, dtype=np.uint64)
            bits = (np.asarray(masks, dtype=np.uint64)[:, None] >> label_bits) & 1
            self.ep_labels += bits.view(np.int64)
        if not done.any():
            return None
        ended = np.flatnonzero(done)
        returns, lengths, labels = (self.ep_return[ended], self.ep_length[ended],
                                    self.ep_labels[ended])
        for r in returns.tolist():
            self.recent[self.episodes_done % RECENT_EPISODES] = r
            self.episodes_done += 1
        self.since_log_returns.extend(returns.tolist())
        self.since_log_lengths.extend(lengths.tolist())
        self.ep_return[ended] = 0.0
        self.ep_length[ended] = 0
        self.ep_labels[ended] = 0
        return returns, lengths, labels


def run_loop(config: TrainConfig, envs: gym.vector.VectorEnv, agent: AgentProtocol,
             buffer: ReplayBufferProtocol,
             state: LoopState, logs: RunLogs, checkpoint: Callable[[LoopState], None],
             stop_at: int | None = None, callback: Callback | None = None,
             clock: WallClock | None = None) -> None:
    """Train until ``total_steps`` (or ``stop_at``, a callback's True or ``record.stop()``,
    Ctrl-C or SIGTERM), then save a checkpoint. ``state`` is a new run's
    (:meth:`LoopState.start`) or a checkpoint's; ``checkpoint(state)`` writes the run's
    checkpoint of it (:meth:`xaer.training.checkpoints.Checkpoints.save`) every
    ``checkpoint_interval`` steps and at the end; ``clock`` (when given) is told every step
    and prints the projected wall time."""
    n = resolved_field(config.num_envs, "num_envs")
    saved_at: int | None = None  # the step of the last checkpoint written here
    with_masks = buffer.needs_explanations
    labelled = state.ep_labels.shape[1] > 0
    stored_done_of = (lambda terminated, done: done) if config.timeouts == "terminal" else (
        lambda terminated, done: terminated)
    insert_priorities = make_insert_priorities(config, agent)
    # Transitions are stored once per rollout fragment of train_every env steps (RLlib's
    # rollout_fragment_length), i.e. every vector step when num_envs >= train_every: with
    # one env, the new transitions' priorities are computed in one pass per fragment.
    fragment = max(1, config.train_every // n)
    end = config.total_steps if stop_at is None else min(stop_at, config.total_steps)

    with stop_on_sigint() as interrupted:
        while state.steps_done < end and not interrupted():
            actions = agent.act(state.obs, state.steps_done)
            next_obs, rewards, terminated, truncated, infos = envs.step(actions)
            done = np.logical_or(terminated, truncated)
            masks = infos["explanation"] if labelled else None
            step = (state.obs, actions, rewards, with_final_obs(next_obs, infos, done),
                    stored_done_of(terminated, done), masks if with_masks else None)
            state.pending.append(copy_tree(step) if fragment > 1 else step)
            if len(state.pending) >= fragment:
                obs, act, rew, next_o, stored_done, expl = concat_steps(state.pending)
                buffer.add(obs, act, rew, next_o, stored_done, explanations=expl,
                           priorities=insert_priorities(obs, act, rew, next_o, stored_done))
                state.pending.clear()
            state.obs = next_obs
            state.steps_done += n
            ended = state.count_step(rewards, masks, done)
            if ended is not None:
                logs.write_episodes(state.steps_done, *ended)

            while state.updates_done < updates_due(config, state.steps_done):
                batch = buffer.sample(config.batch_size)
                td_errors = agent.learn(batch, state.steps_done)
                if not np.isfinite(td_errors).all():
                    raise DivergedError(
                        f"the learner diverged at step {state.steps_done:,}: gradient step "
                        f"{state.updates_done + 1:,} gave non-finite TD errors (loss "
                        f"{agent.learn_metrics()}); the run's last checkpoint is before it")
                buffer.update_priorities(batch.indices, td_errors)
                state.updates_done += 1
                metrics = agent.learn_metrics()
                assert metrics is not None  # a gradient step was just taken
                state.learned = Learned(metrics, batch.weights, td_errors)

            if state.steps_done >= state.next_log:
                logs.write_snapshot(state.snapshot(), buffer)
                state.logged(config.log_interval)
            if state.steps_done >= state.next_checkpoint:
                # moved on first, so the checkpoint's state does not ask for one again at
                # the first step after a resume
                state.next_checkpoint = next_multiple(
                    state.next_checkpoint, config.checkpoint_interval, state.steps_done)
                checkpoint(state)
                saved_at = state.steps_done
            logs.advance(n)
            if clock is not None:
                clock.tick(state.steps_done)
            if callback is not None:
                record = StepRecord(
                    state.steps_done, state.updates_done, state.episodes_done,
                    _NO_RETURNS if ended is None else ended[0],
                    None if state.learned is None else state.learned.metrics, state.recent)
                if callback(record) or record.stopped:
                    break
        if saved_at != state.steps_done:  # not just written at this step
            checkpoint(state)


def updates_due(config: TrainConfig, steps_done: int) -> int:
    """Gradient steps owed after ``steps_done`` env steps: ``gradient_steps`` per
    ``train_every`` env steps from ``learning_starts`` on."""
    if steps_done < config.learning_starts:
        return 0
    return ((steps_done - config.learning_starts) // config.train_every + 1
            ) * config.gradient_steps


def next_multiple(due: int, interval: int, steps_done: int) -> int:
    """``due`` moved on by whole ``interval``\\ s until it lies beyond ``steps_done``."""
    while due <= steps_done:
        due += interval
    return due


def seed_everything(seed: int) -> None:
    """Seed the global RNGs of Python, NumPy and torch (a new run's first step)."""
    import torch

    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 - for library code using the global RNG
    torch.manual_seed(seed)


# -- the loop's helpers ----------------------------------------------------------------------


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


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def stop_on_sigint() -> Iterator[Callable[[], bool]]:
    """While active, Ctrl-C (SIGINT) or SIGTERM (a scheduler's or ``kill``'s stop, and what a
    grid worker gets when its grid dies) asks the loop to stop after its iteration, with a
    checkpoint; a second one aborts at once."""
    flag = {"stop": False}

    def handler(signum: int, frame: Any) -> None:
        if flag["stop"]:
            raise KeyboardInterrupt
        flag["stop"] = True

    previous: dict[signal.Signals, Any] = {}
    try:
        for signum in STOP_SIGNALS:
            previous[signum] = signal.signal(signum, handler)
    except ValueError:  # not the main thread: no handler, the loop runs to its end
        pass
    try:
        yield lambda: flag["stop"]
    finally:
        for signum, before in previous.items():
            signal.signal(signum, before)


def make_insert_priorities(config: TrainConfig, agent: AgentProtocol
                           ) -> Callable[..., np.ndarray | None]:
    """The priorities new transitions enter the buffer with, per ``insert_priority``:
    ``"max"`` leaves them to the buffer (the largest so far), ``"one"`` gives 1 (RLlib's PER),
    ``"computed"`` gives ``(|δ| + eps) ** alpha`` from the agent's TD errors of the new
    transitions under its current networks, in one batched pass (the authors' XAER)."""
    if config.insert_priority == "one":
        return lambda obs, *rest: np.ones(len(rest[1]), dtype=np.float64)
    if config.insert_priority != "computed":
        return lambda *transition: None

    from xaer.replay import ReplayBatch

    options = config.replay_options

    def computed(obs: Any, action: Any, reward: Any, next_obs: Any, done: Any) -> np.ndarray:
        ones = np.ones(len(reward), dtype=np.float32)
        batch = ReplayBatch(obs, action, reward, next_obs, done, ones,
                            np.zeros(len(reward), dtype=np.int64))
        td = np.abs(np.asarray(agent.td_errors(batch), dtype=np.float64))
        return (td + options.eps) ** options.alpha

    return computed


def copy_tree(value: Any) -> Any:
    """A copy of nested tuples/dicts of arrays (vector envs may reuse their output arrays)."""
    if isinstance(value, tuple):
        return tuple(copy_tree(v) for v in value)
    if isinstance(value, dict):
        return {k: copy_tree(v) for k, v in value.items()}
    return None if value is None else np.array(value, copy=True)


def concat_steps(steps: list[tuple]) -> tuple:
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


def with_final_obs(next_obs: Any, infos: dict[str, Any], done: np.ndarray) -> Any:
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
