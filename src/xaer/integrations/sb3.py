"""Stable-Baselines3 integration: xaer's explanation-aware replay inside SB3's off-policy agents.

``XAReplayBuffer`` is an SB3 ``ReplayBuffer`` that stores and samples through one
:class:`xaer.replay.XAReplayBuffer` (so clusters, priorities and importance weights are exactly
xaer's); pass it as ``replay_buffer_class`` with xaer's options in ``replay_buffer_kwargs``.
``XADQN``, ``XASAC`` and ``XATD3`` are SB3's DQN, SAC and TD3 with one change in ``train()``:
with this buffer, the TD losses are weighted by the importance weights and the sampled
transitions' priorities are updated from their TD errors after every gradient step; with any
other buffer they are SB3's algorithms unchanged.

Example::

    model = XADQN("MlpPolicy", "xaer/GridDrive-Medium-v0", replay_buffer_class=XAReplayBuffer,
                  replay_buffer_kwargs={"scheme": "how+why", "xi": 3.0, "seed": 0})
    model.learn(100_000)
    model.replay_buffer.cluster_stats()
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np
import torch as th
from gymnasium import spaces

try:
    from stable_baselines3 import DQN, SAC, TD3
    from stable_baselines3.common.buffers import BaseBuffer, ReplayBuffer
    from stable_baselines3.common.utils import polyak_update
    from stable_baselines3.common.vec_env import VecNormalize
except ModuleNotFoundError as exc:
    raise ImportError(
        f"xaer.integrations.sb3 needs Stable-Baselines3, which is not installed ({exc}): "
        'pip install "xaer[sb3]" (from a checkout of xaer: pip install -e ".[sb3]")'
    ) from exc
from torch.nn import functional as F

from xaer.replay import ReplayOptions, SSETReplayBuffer, buffer_from_options
from xaer.replay import XAReplayBuffer as _CoreBuffer
from xaer.replay.base import BufferStateError, check_positive_int

__all__ = ["XADQN", "XASAC", "XATD3", "XAReplayBuffer", "XAReplayBufferSamples"]

_SPACES = (spaces.Box, spaces.Discrete, spaces.MultiBinary, spaces.MultiDiscrete)


class XAReplayBufferSamples(NamedTuple):
    """SB3's ``ReplayBufferSamples`` fields (tensors on the buffer's device; ``dones`` marks
    terminations only, ``discounts`` is always None: one-step returns) plus ``weights``, the
    importance weights (B, 1), and ``indices`` (B,) for ``update_priorities``."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    discounts: th.Tensor | None
    weights: th.Tensor
    indices: np.ndarray


def _row_shape(space: spaces.Space) -> tuple[int, ...]:
    """Shape of one value of ``space`` as xaer stores it (a Discrete value is a scalar)."""
    if isinstance(space, spaces.Discrete):
        return ()
    if space.shape is None:  # not one of _SPACES, which all have a shape
        raise ValueError(f"XAReplayBuffer needs spaces with a shape, got {space}")
    return tuple(int(n) for n in space.shape)


def _check_space(space: spaces.Space, what: str) -> None:
    if isinstance(space, spaces.Dict):
        raise ValueError(f"XAReplayBuffer does not support Dict {what}s; flatten them first "
                         "(gymnasium.wrappers.FlattenObservation)")
    if not isinstance(space, _SPACES):
        raise ValueError(f"XAReplayBuffer needs a Box, Discrete, MultiBinary or MultiDiscrete "
                         f"{what} space, got {type(space).__name__}")


class XAReplayBuffer(ReplayBuffer):
    """SB3 replay buffer backed by xaer's explanation-aware buffer (``scheme="none"``: PER).

    SB3's arguments keep their meaning: ``buffer_size`` transitions in all, held as
    ``buffer_size // n_envs`` rows of ``n_envs`` (``pos``, ``full`` and ``size()`` count rows,
    as in SB3; ``len(buffer)`` counts transitions). A step that ended by a time limit
    (``infos[i]["TimeLimit.truncated"]``) is stored non-terminal, so it bootstraps, unless
    ``handle_timeout_termination=False``. ``optimize_memory_usage=True`` and Dict observation
    spaces are refused.

    The other keyword arguments are the options of ``xaer.replay.ReplayOptions`` (``scheme``,
    ``xi``, ``alpha``, ``beta``, ``eps``, ``cluster_priority``, ``cluster_choice``,
    ``how_window``, ``drop``, ``eviction``, ``how_mean``, and SSET's ``sset_*``; unset ones
    take ``BUFFER_DEFAULTS``) and ``labels``; ``scheme="sset"`` stores through an
    ``SSETReplayBuffer`` whose histories follow the ``n_envs`` environments and end with
    each ``done`` (time limits included). The WHY and SSET schemes read
    each step's labels from ``infos[i][explanation_key]`` (a tuple/list of label strings or
    one string). ``seed`` seeds the buffer's generator; None draws it from NumPy's global
    generator, which SB3 seeds from the model's ``seed``.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        *,
        labels: Sequence[str] | None = None,
        explanation_key: str = "explanation",
        seed: int | None = None,
        **options: Any,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("XAReplayBuffer does not support optimize_memory_usage=True: "
                             "evictions leave no ring of consecutive observations to share")
        if not isinstance(handle_timeout_termination, bool | np.bool_):
            raise ValueError("handle_timeout_termination must be a bool, got "
                             f"{handle_timeout_termination!r}")
        buffer_size = check_positive_int(buffer_size, "buffer_size")
        n_envs = check_positive_int(n_envs, "n_envs")
        _check_space(observation_space, "observation")
        _check_space(action_space, "action")
        if not isinstance(explanation_key, str) or not explanation_key:
            raise ValueError(f"explanation_key must be a non-empty string, got "
                             f"{explanation_key!r}")
        BaseBuffer.__init__(self, buffer_size, observation_space, action_space, device,
                            n_envs=n_envs)
        self.buffer_size = max(buffer_size // n_envs, 1)
        self.optimize_memory_usage = False
        self.handle_timeout_termination = bool(handle_timeout_termination)
        self.explanation_key = explanation_key
        if seed is None:  # SB3 seeds NumPy's global generator from the model's seed
            seed = int(np.random.randint(2**31 - 1))  # noqa: NPY002
        self.options = ReplayOptions(**options).filled()  # unknown names: a TypeError
        self._core_args: dict[str, Any] = dict(labels=labels, seed=seed)
        self.xa_buffer = self._build_core()
        self._obs_row = _row_shape(observation_space)
        self._act_row = _row_shape(action_space)
        self._act_dtype = self._maybe_cast_dtype(action_space.dtype)

    def _build_core(self) -> _CoreBuffer | SSETReplayBuffer:
        return buffer_from_options(self.observation_space, self.action_space,
                                   self.buffer_size * self.n_envs, self.options,
                                   **self._core_args, streams=self.n_envs)

    # ------------------------------------------------------------------ add
    def _explanations(self, infos: list[dict[str, Any]]) -> list[tuple[str, ...]]:
        """Each env's labels from its info dict, or a clear error."""
        key = self.explanation_key
        out: list[tuple[str, ...]] = []
        for i, info in enumerate(infos):
            if key not in info:
                raise ValueError(
                    f"scheme {self.xa_buffer.scheme!r} needs the step's labels in "
                    f"infos[{i}][{key!r}], but that info has keys {sorted(info)}; use "
                    "scheme='none' or 'how' for an environment without explanations, or "
                    "set explanation_key")
            labels = info[key]
            if isinstance(labels, str):
                out.append((labels,))
            elif isinstance(labels, tuple | list):
                out.append(tuple(labels))
            else:
                raise ValueError(f"infos[{i}][{key!r}] must be a tuple/list of label strings "
                                 f"or one string, got {labels!r}")
        return out

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one vector step (``n_envs`` transitions, in env order)."""
        n = self.n_envs
        if len(infos) != n:
            raise ValueError(f"infos has {len(infos)} entries, expected n_envs={n}")
        done = np.asarray(done).reshape(n).astype(np.bool_)
        if self.handle_timeout_termination:
            truncated = np.array([bool(info.get("TimeLimit.truncated", False))
                                  for info in infos])
            terminated = done & ~truncated
        else:
            terminated = done
        ends = {"episode_ends": done} if isinstance(self.xa_buffer, SSETReplayBuffer) else {}
        self.xa_buffer.add(
            np.asarray(obs).reshape((n, *self._obs_row)),
            np.asarray(action).reshape((n, *self._act_row)),
            np.asarray(reward).reshape(n),
            np.asarray(next_obs).reshape((n, *self._obs_row)),
            terminated,
            explanations=self._explanations(infos) if self.options.needs_explanations
            else None,
            **ends,
        )
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True
            self.pos = 0

    def __len__(self) -> int:
        return len(self.xa_buffer)

    # ------------------------------------------------------------------ sample / update
    # The override returns more than SB3's ReplayBufferSamples, a NamedTuple that no NamedTuple
    # can extend: XAReplayBufferSamples holds its fields first, in its order, then the weights
    # and indices, so SB3's code reads it as its own.
    def sample(  # type: ignore[override]
            self, batch_size: int, env: VecNormalize | None = None) -> XAReplayBufferSamples:
        """``batch_size`` transitions drawn by xaer (with replacement, so also more than are
        stored, as SB3 allows), normalised by ``env`` like SB3's buffer does."""
        stored = len(self.xa_buffer)
        if stored == 0:
            raise ValueError("cannot sample from an empty XAReplayBuffer")
        b = check_positive_int(batch_size, "batch_size")
        if b <= stored:
            batch = self.xa_buffer.sample(b)
            obs, act, rew, nxt, term, weights, indices = (
                batch.obs, batch.action, batch.reward, batch.next_obs, batch.terminated,
                batch.weights, batch.indices)
        else:  # several draws of at most `stored` (one P_min throughout: same weights)
            parts = [self.xa_buffer.sample(min(stored, b - at)) for at in range(0, b, stored)]
            obs, act, rew, nxt, term, weights, indices = (
                np.concatenate([getattr(p, k) for p in parts]) for k in
                ("obs", "action", "reward", "next_obs", "terminated", "weights", "indices"))
        data = (
            self._normalized_obs(obs.reshape((b, *self.obs_shape)), env),
            act.reshape(b, self.action_dim).astype(self._act_dtype, copy=False),
            self._normalized_obs(nxt.reshape((b, *self.obs_shape)), env),
            term.astype(np.float32).reshape(b, 1),
            self._normalize_reward(rew.reshape(b, 1), env),
        )
        observations, actions, next_observations, dones, rewards = map(self.to_torch, data)
        return XAReplayBufferSamples(observations, actions, next_observations, dones, rewards,
                                     None, self.to_torch(weights.reshape(b, 1)), indices)

    def _normalized_obs(self, obs: np.ndarray, env: VecNormalize | None) -> np.ndarray:
        """SB3's ``_normalize_obs`` of an array (Dict spaces, its other case, are refused)."""
        normalized = self._normalize_obs(obs, env)
        if not isinstance(normalized, np.ndarray):
            raise TypeError(f"normalised observations are a {type(normalized).__name__}, "
                            "not an array")
        return normalized

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None):
        raise NotImplementedError("XAReplayBuffer has no addressable rows: call sample()")

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray | th.Tensor) -> None:
        """Set the priorities of sampled transitions from their TD errors ((B,) or (B, 1);
        updates for transitions evicted since they were sampled are ignored)."""
        if isinstance(td_errors, th.Tensor):
            td_errors = td_errors.detach().cpu().numpy()
        td = np.asarray(td_errors)
        if td.ndim == 2 and td.shape[1] == 1:
            td = td[:, 0]
        self.xa_buffer.update_priorities(indices, td)

    def cluster_stats(self) -> dict[str, Any]:
        """xaer's statistics: per cluster ``size``, ``priority_mass``, ``probability``,
        ``times_sampled``; plus ``S_min``, ``S_max`` and ``P_min``."""
        return self.xa_buffer.cluster_stats()

    def reset(self) -> None:
        """Empty the buffer (a fresh xaer buffer with the original options and seed)."""
        super().reset()
        self.xa_buffer = self._build_core()

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> None:
        """Write the buffer to an ``.npz`` file that :meth:`load` checks before use: xaer's
        own buffer file (``xaer.replay`` ``save``: arrays only, a SHA-256 of the contents)
        with SB3's ring position. Unlike SB3's ``save_replay_buffer`` (a pickle, which runs
        whatever code it names when loaded), it is safe to load from anyone."""
        self.xa_buffer.save(path, extra={"sb3": {
            "pos": int(self.pos), "full": bool(self.full), "n_envs": int(self.n_envs),
            "buffer_size": int(self.buffer_size), "explanation_key": self.explanation_key,
            "handle_timeout_termination": self.handle_timeout_termination}})

    def load(self, path: str | Path) -> None:
        """Restore the buffer from a file :meth:`save` wrote, with the checks of a run
        folder's: no code runs, entries and sizes are checked before anything is inflated,
        the SHA-256 must match, every array must fit this buffer's options and spaces (the
        XAER structure whole, stored observations finite and inside a bounded ``Box``), and
        SB3's ring position must agree with what is stored (``pos`` in ``[0,
        buffer_size)``, at most ``size() * n_envs`` transitions: XAER's clusters may evict
        earlier); otherwise a ``BufferStateError`` naming what is wrong, and the buffer keeps
        what it had."""
        core = self._build_core()
        extra = core.load(path)
        sb3 = extra.get("sb3")
        if not isinstance(sb3, dict):
            raise BufferStateError(f"{path} holds no SB3 buffer state (written by the xaer "
                                   "buffer's own save, not XAReplayBuffer.save)")
        mine = {"n_envs": self.n_envs, "buffer_size": self.buffer_size,
                "explanation_key": self.explanation_key,
                "handle_timeout_termination": self.handle_timeout_termination}
        differ = {k: sb3.get(k) for k, v in mine.items() if sb3.get(k) != v}
        if differ:
            raise BufferStateError(f"{path} was saved by a buffer with {differ}; this one has "
                                   f"{ {k: mine[k] for k in differ} }")
        pos, full = sb3.get("pos"), sb3.get("full")
        if isinstance(pos, bool) or not isinstance(pos, int) or not 0 <= pos < self.buffer_size:
            raise BufferStateError(f"{path}: pos must be an integer in [0, "
                                   f"{self.buffer_size}), got {pos!r:.40}")
        if not isinstance(full, bool):
            raise BufferStateError(f"{path}: full must be true or false, got {full!r:.40}")
        rows = self.buffer_size if full else pos
        if len(core) > rows * self.n_envs:  # XAER may hold fewer: its clusters evict
            raise BufferStateError(f"{path}: pos {pos} and full {str(full).lower()} mean at "
                                   f"most {rows * self.n_envs} transitions, but it stores "
                                   f"{len(core)}")
        self._check_bounds(core, path)
        self.xa_buffer, self.pos, self.full = core, pos, full

    def _check_bounds(self, core: _CoreBuffer | SSETReplayBuffer, path: str | Path) -> None:
        """Stored observations inside the observation space's finite bounds (a ``Box``)."""
        space = self.observation_space
        if not isinstance(space, spaces.Box):
            return
        live = core._stamp >= 0
        low = np.broadcast_to(space.low, space.shape).reshape(-1)
        high = np.broadcast_to(space.high, space.shape).reshape(-1)
        for name in ("obs", "next_obs"):
            values = getattr(core, name)[live].reshape(int(live.sum()), -1)
            outside = (values < low) | (values > high)
            if outside.any():
                row = int(np.flatnonzero(outside.any(axis=1))[0])
                raise BufferStateError(f"{path}: stored {name} lies outside the observation "
                                       f"space {space} (transition {row})")

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["xa_buffer"] = self.xa_buffer.state_dict()
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        core_state = state.pop("xa_buffer")
        if "options" not in state:  # pickled before the options were one record
            core = state.pop("_core_args")
            state.pop("_needs_labels", None)
            state["options"] = ReplayOptions(**{k: core[k] for k in ReplayOptions.names()})
            state["_core_args"] = {"labels": core["labels"], "seed": core["seed"]}
        self.__dict__.update(state)
        self.xa_buffer = self._build_core()
        self.xa_buffer.load_state_dict(core_state)


# ---------------------------------------------------------------------- algorithms
class _PrioritisedTraining:
    """What the three algorithms' ``train`` share: sampling with the step's discounts, the
    critics' loss (importance-weighted when the batch comes from an ``XAReplayBuffer``, SB3's
    own otherwise), and the priority update after the gradient step. Each ``train`` is
    otherwise SB3 2.9.2's, whose loops have no hook for these."""

    replay_buffer: Any
    gamma: float
    _vec_normalize_env: Any

    def _sample(self, batch_size: int) -> tuple[Any, Any]:
        """A batch from the replay buffer and its discounts (n-step aware, as SB3 reads them)."""
        replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
        discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
        return replay_data, discounts

    @staticmethod
    def _critic_loss(loss: Callable[..., th.Tensor], current_q_values: Sequence[th.Tensor],
                     target_q_values: th.Tensor, replay_data: Any
                     ) -> tuple[th.Tensor, np.ndarray | None]:
        """Σ over critics of the mean per-sample loss, weighted by the importance weights of an
        XAER batch, with each sample's |Q − target| averaged over the critics (the new
        priorities; None for a batch without priorities)."""
        if not isinstance(replay_data, XAReplayBufferSamples):
            return cast(th.Tensor, sum(loss(q, target_q_values) for q in current_q_values)), None
        weights = replay_data.weights
        total = sum((loss(q, target_q_values, reduction="none") * weights).mean()
                    for q in current_q_values)
        with th.no_grad():
            td = (th.cat(tuple(current_q_values), dim=1) - target_q_values).abs().mean(dim=1)
        return cast(th.Tensor, total), td.cpu().numpy()

    def _update_priorities(self, replay_data: Any, td: np.ndarray | None) -> None:
        if td is not None:
            self.replay_buffer.update_priorities(replay_data.indices, td)

    def save_replay_buffer(self, path: Any) -> None:
        """SB3's ``save_replay_buffer`` (a pickle); to a path ending in ``.npz``, with an
        ``XAReplayBuffer``, xaer's checked file instead (:meth:`XAReplayBuffer.save`)."""
        if _npz(path) and isinstance(self.replay_buffer, XAReplayBuffer):
            self.replay_buffer.save(path)
        else:
            super().save_replay_buffer(path)  # type: ignore[misc]

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        """SB3's ``load_replay_buffer``, which unpickles the file: it runs whatever code the
        file names, before any check, so load only files you wrote. From a path ending in
        ``.npz``, with an ``XAReplayBuffer``, xaer's checked load instead
        (:meth:`XAReplayBuffer.load`: no code runs, every array checked)."""
        if _npz(path) and isinstance(self.replay_buffer, XAReplayBuffer):
            self.replay_buffer.load(path)
        else:
            super().load_replay_buffer(path, truncate_last_traj)  # type: ignore[misc]


def _npz(path: Any) -> bool:
    """Whether ``path`` names an ``.npz`` file (xaer's buffer format)."""
    return isinstance(path, str | Path) and str(path).endswith(".npz")


class XADQN(_PrioritisedTraining, DQN):
    """SB3's DQN; with an ``XAReplayBuffer`` the Huber loss is importance-weighted and
    priorities follow |Q − target| after every gradient step."""

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        # SB3 2.9.2's DQN.train, the loss and the priority update aside
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)

        losses = []
        for _ in range(gradient_steps):
            replay_data, discounts = self._sample(batch_size)

            with th.no_grad():
                next_q_values = self.q_net_target(replay_data.next_observations)
                next_q_values, _ = next_q_values.max(dim=1)
                next_q_values = next_q_values.reshape(-1, 1)
                target_q_values = (replay_data.rewards
                                   + (1 - replay_data.dones) * discounts * next_q_values)

            current_q_values = self.q_net(replay_data.observations)
            current_q_values = th.gather(current_q_values, dim=1,
                                         index=replay_data.actions.long())

            loss, td = self._critic_loss(F.smooth_l1_loss, (current_q_values,),
                                         target_q_values, replay_data)
            losses.append(loss.item())

            self.policy.optimizer.zero_grad()
            loss.backward()
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
            self.policy.optimizer.step()
            self._update_priorities(replay_data, td)

        self._n_updates += gradient_steps

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/loss", np.mean(losses))


class XASAC(_PrioritisedTraining, SAC):
    """SB3's SAC; with an ``XAReplayBuffer`` the critics' losses are importance-weighted and
    priorities follow |Q − target| averaged over the critics after every gradient step."""

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SB3 2.9.2's ``SAC.train`` with two changes: the critics' loss is weighted by the
        importance weights and priorities are updated after each gradient step.

        One function on purpose: SB3's method computes its loss inline and has no hook for
        either, so its loop is restated here whole (a test checks it equals SB3's given
        SB3's own buffer)."""
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers += [self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)

        ent_coef_losses, ent_coefs = [], []
        actor_losses, critic_losses = [], []

        for gradient_step in range(gradient_steps):
            replay_data, discounts = self._sample(batch_size)

            if self.use_sde:
                self.actor.reset_noise()

            actions_pi, log_prob = self.actor.action_log_prob(replay_data.observations)
            log_prob = log_prob.reshape(-1, 1)

            ent_coef_loss = None
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                assert isinstance(self.target_entropy, float)
                ent_coef_loss = -(self.log_ent_coef
                                  * (log_prob + self.target_entropy).detach()).mean()
                ent_coef_losses.append(ent_coef_loss.item())
            else:
                ent_coef = self.ent_coef_tensor

            ent_coefs.append(ent_coef.item())

            if ent_coef_loss is not None and self.ent_coef_optimizer is not None:
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()

            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(
                    replay_data.next_observations)
                next_q_values = th.cat(
                    self.critic_target(replay_data.next_observations, next_actions), dim=1)
                next_q_values, _ = th.min(next_q_values, dim=1, keepdim=True)
                next_q_values = next_q_values - ent_coef * next_log_prob.reshape(-1, 1)
                target_q_values = (replay_data.rewards
                                   + (1 - replay_data.dones) * discounts * next_q_values)

            current_q_values = self.critic(replay_data.observations, replay_data.actions)

            critic_loss, td = self._critic_loss(F.mse_loss, current_q_values,
                                                target_q_values, replay_data)
            critic_loss = 0.5 * critic_loss
            critic_losses.append(critic_loss.item())

            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            q_values_pi = th.cat(self.critic(replay_data.observations, actions_pi), dim=1)
            min_qf_pi, _ = th.min(q_values_pi, dim=1, keepdim=True)
            actor_loss = (ent_coef * log_prob - min_qf_pi).mean()
            actor_losses.append(actor_loss.item())

            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(),
                              self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
            self._update_priorities(replay_data, td)

        self._n_updates += gradient_steps

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if len(ent_coef_losses) > 0:
            self.logger.record("train/ent_coef_loss", np.mean(ent_coef_losses))


class XATD3(_PrioritisedTraining, TD3):
    """SB3's TD3; with an ``XAReplayBuffer`` the critics' losses are importance-weighted and
    priorities follow |Q − target| averaged over the critics after every gradient step."""

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        # SB3 2.9.2's TD3.train, the critic loss and the priority update aside
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])

        actor_losses, critic_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            replay_data, discounts = self._sample(batch_size)

            with th.no_grad():
                noise = replay_data.actions.clone().data.normal_(0, self.target_policy_noise)
                noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
                next_actions = (self.actor_target(replay_data.next_observations)
                                + noise).clamp(-1, 1)
                next_q_values = th.cat(
                    self.critic_target(replay_data.next_observations, next_actions), dim=1)
                next_q_values, _ = th.min(next_q_values, dim=1, keepdim=True)
                target_q_values = (replay_data.rewards
                                   + (1 - replay_data.dones) * discounts * next_q_values)

            current_q_values = self.critic(replay_data.observations, replay_data.actions)

            critic_loss, td = self._critic_loss(F.mse_loss, current_q_values,
                                                target_q_values, replay_data)
            critic_losses.append(critic_loss.item())

            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            if self._n_updates % self.policy_delay == 0:
                actor_loss = -self.critic.q1_forward(replay_data.observations,
                                                     self.actor(replay_data.observations)).mean()
                actor_losses.append(actor_loss.item())

                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()

                polyak_update(self.critic.parameters(), self.critic_target.parameters(),
                              self.tau)
                polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
                polyak_update(self.critic_batch_norm_stats,
                              self.critic_batch_norm_stats_target, 1.0)
                polyak_update(self.actor_batch_norm_stats, self.actor_batch_norm_stats_target,
                              1.0)
            self._update_priorities(replay_data, td)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if len(actor_losses) > 0:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
