"""Explanations for any Gymnasium environment: the :class:`Explain` wrapper.

An *explain* function names the reasons for a transition's reward; the wrapper calls it after
every step and puts its labels in ``info["explanation"]``, exactly where xaer's own tasks put
theirs, so that WHY and HOW+WHY replay can cluster any environment's experience::

    env = Explain(gym.make("CartPole-v1"),
                  lambda obs, action, *rest: (("left", "right")[action],),
                  labels=("left", "right"))

On a vector env the same call returns an :class:`ExplainVector`, whose
``infos["explanation"]`` holds one uint64 bit mask per env (bit i = ``labels[i]``), the
form xaer's training loop and the replay buffer's fast path read.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from xaer.envs.labels import MAX_LABELS

ExplainFn = Callable[[Any, Any, Any, Any, bool, bool, dict[str, Any]], "tuple[str, ...]"]
"""``explain(obs, action, reward, next_obs, terminated, truncated, info) -> labels``."""


class ExplanationError(ValueError):
    """An explain function returned something that is not a valid explanation."""


class _Labels:
    """The checks of an explain function's output, shared by both wrappers."""

    def __init__(self, labels: Sequence[str] | None, limit: int | None = None) -> None:
        if labels is None:
            self.labels: tuple[str, ...] = ()
            self.index: dict[str, int] | None = None
            return
        if isinstance(labels, str) or not isinstance(labels, Sequence):
            raise TypeError(f"labels must be a sequence of label strings, got {labels!r}")
        labels = tuple(labels)
        if not labels:
            raise ValueError("labels must name at least one label (or be None)")
        bad = [lab for lab in labels if not isinstance(lab, str) or not lab]
        if bad:
            raise ValueError(f"labels must be non-empty strings, got {bad[0]!r}")
        if len(set(labels)) != len(labels):
            twice = sorted({lab for lab in labels if labels.count(lab) > 1})
            raise ValueError(f"labels must be distinct, got {twice} more than once")
        if limit is not None and len(labels) > limit:
            raise ValueError(f"a vector env's bit masks hold at most {limit} labels, "
                             f"got {len(labels)}")
        self.labels = labels
        self.index = {lab: i for i, lab in enumerate(labels)}

    def check(self, out: Any) -> tuple[str, ...]:
        """``out`` as an explanation: distinct labels, in ``labels`` order when declared."""
        if not isinstance(out, tuple | list):
            raise ExplanationError(
                f"explain must return a tuple (or list) of label strings, got "
                f"{type(out).__name__} {out!r}")
        if not out:
            raise ExplanationError(
                "explain returned no label; every transition needs at least one (the XAER "
                "buffer puts each transition in a cluster of one of its labels)")
        for label in out:
            if not isinstance(label, str) or not label:
                raise ExplanationError(
                    f"explain returned {label!r} in {out!r}; labels are non-empty strings")
            if self.index is not None and label not in self.index:
                raise ExplanationError(
                    f"explain returned the unknown label {label!r}; known labels: "
                    f"{list(self.labels)}")
        if self.index is None:
            return tuple(dict.fromkeys(out))
        return tuple(sorted(set(out), key=self.index.__getitem__))

    def mask(self, explanation: tuple[str, ...]) -> int:
        """The bit mask of a checked explanation (bit i = ``labels[i]``)."""
        assert self.index is not None
        mask = 0
        for label in explanation:
            mask |= 1 << self.index[label]
        return mask


class Explain(gym.Wrapper):
    """Adds ``info["explanation"]`` (a tuple of label strings) to every step of ``env``.

    ``explain(obs, action, reward, next_obs, terminated, truncated, info)`` gets the
    observation the action was taken in, the step's outputs and the env's own ``info``, and
    returns a tuple (or list) of non-empty label strings, at least one. With ``labels`` (every
    label it can return) the wrapper declares them as ``explanation_labels``, rejects any other
    label, and orders each explanation as ``labels``; without, ``explanation_labels`` is ``()``
    and the labels are free-form. A bad output raises :class:`ExplanationError` (a
    ``ValueError``) naming it, and that step returns nothing. ``reset`` adds no explanation.

    Given a ``gymnasium.vector.VectorEnv``, ``Explain(...)`` returns an :class:`ExplainVector`.
    """

    def __new__(cls, env: Any = None, *args: Any, **kwargs: Any) -> Any:
        if isinstance(env, VectorEnv):
            return ExplainVector(env, *args, **kwargs)
        return super().__new__(cls)

    def __init__(self, env: gym.Env, explain: ExplainFn,
                 labels: Sequence[str] | None = None) -> None:
        if not callable(explain):
            raise TypeError(f"explain must be callable, got {explain!r}")
        super().__init__(env)
        self._explain = explain
        self._labels = _Labels(labels)
        self.explanation_labels: tuple[str, ...] = self._labels.labels
        self._obs: Any = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        # the env has moved on whatever the explainer does: a raising explain function must
        # not leave the next step explained from a stale observation
        previous, self._obs = self._obs, next_obs
        explanation = self._labels.check(
            self._explain(previous, action, reward, next_obs, terminated, truncated, info))
        return next_obs, reward, terminated, truncated, {**info, "explanation": explanation}


class ExplainVector(VectorWrapper):
    """:class:`Explain` for vector envs: ``explain`` runs once per sub-env and step.

    ``infos["explanation"]`` is a uint64 array of bit masks over ``labels`` (bit i =
    ``labels[i]``), as xaer's own vector envs emit, or, without ``labels``, an object array of
    label tuples; ``infos["_explanation"]`` says which envs made a transition. Each call sees
    that env's own values: with ``AutoresetMode.SAME_STEP`` a finished episode's
    ``next_obs`` and ``info`` are its last ones (``final_obs``, ``final_info``), not the reset
    that followed; with ``NEXT_STEP`` an env that resets instead of stepping gets mask 0 and
    ``_explanation`` False. Infos are rebuilt per env from Gymnasium's batched form (values
    become NumPy scalars). Every env is explained before anything is returned, so a bad
    output raises :class:`ExplanationError` without a partial step.
    """

    def __init__(self, env: VectorEnv, explain: ExplainFn,
                 labels: Sequence[str] | None = None) -> None:
        if not callable(explain):
            raise TypeError(f"explain must be callable, got {explain!r}")
        super().__init__(env)
        self._explain = explain
        self._labels = _Labels(labels, limit=MAX_LABELS)
        self.explanation_labels: tuple[str, ...] = self._labels.labels
        self._mode = AutoresetMode(env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP))
        self._obs: Any = None
        self._resetting = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int] | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        # VectorEnv.reset is annotated seed: int | None; the vector envs take a list of seeds too
        obs, infos = self.env.reset(seed=seed, options=options)  # type: ignore[arg-type]
        self._obs = _copy(obs)
        self._resetting[:] = False
        return obs, infos

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        obs, rewards, terminated, truncated, infos = self.env.step(actions)
        done = np.logical_or(terminated, truncated)
        final = infos.get("_final_info")
        previous, resetting = self._obs, self._resetting
        self._obs, self._resetting = _copy(obs), done  # moved on, whatever explain does
        explanations: list[tuple[str, ...] | None] = []
        for i in range(self.num_envs):
            if self._mode == AutoresetMode.NEXT_STEP and resetting[i]:
                explanations.append(None)
                continue
            if self._mode == AutoresetMode.SAME_STEP and done[i]:
                next_obs_i = _row(infos["final_obs"], i)
                info_i = _info_row(infos["final_info"], i) if final is not None and final[i] \
                    else _info_row(infos, i)
            else:
                next_obs_i, info_i = _row(obs, i), _info_row(infos, i)
            explanations.append(self._labels.check(self._explain(
                _row(previous, i), _row(actions, i), rewards[i], next_obs_i,
                bool(terminated[i]), bool(truncated[i]), info_i)))
        has = np.array([e is not None for e in explanations], dtype=bool)
        if self._labels.index is not None:
            values: np.ndarray = np.array(
                [0 if e is None else self._labels.mask(e) for e in explanations],
                dtype=np.uint64)
        else:
            values = np.empty(self.num_envs, dtype=object)
            for i, e in enumerate(explanations):
                values[i] = () if e is None else e
        infos = {**infos, "explanation": values, "_explanation": has}
        return obs, rewards, terminated, truncated, infos


def _row(value: Any, i: int) -> Any:
    """Env ``i``'s part of a batched value (arrays, dicts and tuples of them)."""
    if isinstance(value, dict):
        return {k: _row(v, i) for k, v in value.items()}
    if isinstance(value, tuple):
        return tuple(_row(v, i) for v in value)
    return value[i]


def _info_row(infos: dict[str, Any], i: int) -> dict[str, Any]:
    """Env ``i``'s info from Gymnasium's batched infos (``key`` beside its mask ``_key``)."""
    out: dict[str, Any] = {}
    for key, value in infos.items():
        if key.startswith("_") and key[1:] in infos:
            continue
        mask = infos.get("_" + key)
        if mask is not None and not mask[i]:
            continue
        out[key] = _info_row(value, i) if isinstance(value, dict) else value[i]
    return out


def _copy(value: Any) -> Any:
    """A copy of a batched observation (vector envs with ``copy=False`` reuse theirs)."""
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return tuple(_copy(v) for v in value)
    return np.array(value, copy=True)
