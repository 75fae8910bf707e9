"""The vector env of a run: ``num_envs`` copies of a task, autoresetting in the same step."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.vector import AutoresetMode

from xaer.training.config import ConfigError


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


def explanation_labels(envs: gym.vector.VectorEnv) -> tuple[str, ...]:
    """The labels a vector env's ``infos["explanation"]`` masks refer to (empty if none)."""
    labels = getattr(envs, "explanation_labels", None)
    if labels is None:
        labels = getattr(envs.unwrapped, "explanation_labels", None)
    return tuple(labels or ())
