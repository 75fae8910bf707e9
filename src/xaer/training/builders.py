"""The learning pieces of a run: its algorithm, its agent and its replay buffer."""

from __future__ import annotations

import importlib
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym

from xaer.training.config import ConfigError, TrainConfig, resolved_field

if TYPE_CHECKING:  # xaer.agents imports torch and xaer.replay numba: only once a run starts
    from xaer.agents.protocol import AgentProtocol
    from xaer.replay.protocol import ReplayBufferProtocol

_log = logging.getLogger("xaer.train")


class TrainError(RuntimeError):
    """A run that cannot start: algorithm and task do not fit, a folder already in use, ..."""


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


def buffer_arguments(config: TrainConfig, labels: Sequence[str]) -> tuple[type, dict[str, Any]]:
    """The xaer buffer class a resolved config's ``replay`` names (uniform, per, XAER or
    SSET, whose histories follow the ``num_envs`` streams) and the keyword arguments it is
    built with, besides the two spaces."""
    import xaer.replay

    options = config.replay_options
    common = {"capacity": config.buffer_size, "seed": config.seed}
    if options.scheme == "uniform":
        return xaer.replay.ReplayBuffer, common
    if options.scheme == "per":  # one cluster: the clustering options change nothing
        return xaer.replay.PrioritizedReplayBuffer, {
            "alpha": options.alpha, "beta": options.beta, "eps": options.eps,
            "drop": options.drop, **common}
    if options.scheme == "sset":
        return xaer.replay.SSETReplayBuffer, {
            "options": options, "labels": tuple(labels) if labels else None,
            "streams": config.num_envs or 1, **common}
    return xaer.replay.XAReplayBuffer, {**options.require_set().clustered_dict(),
                                        "labels": tuple(labels) if labels else None, **common}


def import_class(path: str | type, name: str = "replay_buffer_class",
                 untrusted: Sequence[str | Path] = ()) -> type:
    """The class an import path names (``package.module:Class`` or ``package.module.Class``),
    or ``path`` itself when it already is a class; a :class:`ConfigError` says what is wrong.

    ``untrusted``: folders no code may come from, the first the run folder whose
    ``config.yaml`` named the class, then the current directory. The import then runs with
    them, and ``''``, off ``sys.path``; the class's module must live under another
    ``sys.path`` entry (an installed package) and not in the run folder, even if it was
    imported before.
    """
    if isinstance(path, type):
        return path
    module_name, _, qualname = path.partition(":") if ":" in path else path.rpartition(".")
    banned = [Path(p).resolve() for p in untrusted]
    saved = list(sys.path)
    if banned:
        sys.path[:] = [p for p in sys.path if p and Path(p).resolve() not in banned]
    try:
        value: Any = importlib.import_module(module_name)
        for part in qualname.split("."):
            value = getattr(value, part)
    except ImportError as exc:
        raise ConfigError(f"{name} {path!r}: cannot import module {module_name!r}: {exc}"
                          + (" (code is imported only from installed packages when the "
                             "name comes from a run folder)" if banned else "")) from None
    except AttributeError:
        raise ConfigError(f"{name} {path!r}: module {module_name!r} has no {qualname!r}"
                          ) from None
    finally:
        sys.path[:] = saved
    if not isinstance(value, type):
        raise ConfigError(f"{name} {path!r} is a {type(value).__name__}, not a class")
    where = getattr(sys.modules.get(value.__module__), "__file__", None)
    if banned and where is not None:
        file = Path(where).resolve()
        allowed = [Path(p).resolve() for p in saved if p and Path(p).resolve() not in banned]
        if any(file.is_relative_to(b) for b in banned[:1]) or not any(
                file.is_relative_to(a) for a in allowed):
            raise ConfigError(f"{name} {path!r} comes from {where}, which is not an installed "
                              f"package (code is not imported from {banned[0]} or the "
                              "current directory); install the module to use it")
    return value


def make_buffer(config: TrainConfig, observation_space: gym.Space, action_space: gym.Space,
                labels: Sequence[str], run_folder: str | Path | None = None
                ) -> ReplayBufferProtocol:
    """The replay buffer a resolved config asks for: xaer's for its ``replay``, or
    ``replay_buffer_class`` built with the same arguments plus ``replay_buffer_kwargs``.

    ``run_folder``: the folder whose ``config.yaml`` the config came from (a resume); its
    ``replay_buffer_class`` is then imported from installed packages only, never from that
    folder or the current directory, and named in the log."""
    from xaer.replay.protocol import ReplayBufferProtocol

    if config.replay_buffer_class is None:
        return _own_buffer(config, observation_space, action_space, labels)
    cls, kwargs = buffer_arguments(config, labels)
    untrusted = () if run_folder is None else (run_folder, os.getcwd())
    custom = import_class(config.replay_buffer_class, untrusted=untrusted)
    if run_folder is not None:
        _log.warning("%s names replay_buffer_class %s: using %s from %s", run_folder,
                     config.replay_buffer_class, custom.__qualname__,
                     getattr(sys.modules.get(custom.__module__), "__file__", "?"))
    twice = sorted(set(kwargs) & set(config.replay_buffer_kwargs))
    if twice:
        raise ConfigError(f"replay_buffer_kwargs sets {twice}, which the config sets already; "
                          "set them once, as config fields")
    try:
        buffer = custom(observation_space, action_space, **kwargs, **config.replay_buffer_kwargs)
    except TypeError as exc:
        raise ConfigError(f"replay_buffer_class {custom.__qualname__} does not take the "
                          f"arguments of replay {config.replay_options.scheme!r} "
                          f"({cls.__name__}'s): {exc}"
                          ) from None
    if not isinstance(buffer, ReplayBufferProtocol):
        members = {*ReplayBufferProtocol.__annotations__, *(
            name for name, value in vars(ReplayBufferProtocol).items()
            if callable(value) and (not name.startswith("_") or name == "__len__"))}
        missing = sorted(name for name in members if not hasattr(buffer, name))
        raise ConfigError(f"replay_buffer_class {custom.__qualname__} lacks {missing} of "
                          "xaer.replay.ReplayBufferProtocol; subclass one of xaer's buffers")
    return buffer


def _own_buffer(config: TrainConfig, observation_space: gym.Space, action_space: gym.Space,
                labels: Sequence[str]) -> ReplayBufferProtocol:
    """xaer's buffer for a resolved config; an XAER buffer takes the config's
    :class:`~xaer.replay.ReplayOptions` record itself."""
    import xaer.replay

    if config.replay_options.scheme in ("uniform", "per", "sset"):
        cls, kwargs = buffer_arguments(config, labels)
        return cast("ReplayBufferProtocol", cls(observation_space, action_space, **kwargs))
    return xaer.replay.XAReplayBuffer(
        observation_space, action_space, config.buffer_size, config.replay_options,
        tuple(labels) if labels else None, config.seed)


# What an estimate of a run's memory counts per network parameter: float32 weights, their
# gradients and two Adam moments, for up to six networks (SAC: an actor, two critics and
# their targets), with room to spare.
BYTES_PER_PARAMETER = 4 * 4 * 8
# Bytes per replay slot beside the transition itself (stamps, slot maps, trees, free bits).
BYTES_PER_SLOT = 64


def check_threads(threads: int | None) -> None:
    """Refuse (:class:`TrainError`) more torch threads than this machine has cores (OpenMP
    aborts the process when it cannot start them)."""
    cores = os.cpu_count() or 1
    if threads is not None and threads > cores:
        raise TrainError(f"threads {threads:,} is more than this machine's {cores} cores; "
                         f"set threads to {cores} or fewer (on --resume: --threads {cores})")


def check_memory(config: TrainConfig, obs_space: gym.Space, act_space: gym.Space,
                 buffer: bool = True) -> None:
    """Refuse (:class:`TrainError`, naming the field that needs the most) a run whose replay
    buffer (with ``buffer``) and networks would take more memory than this process has left
    (``xaer.folder_io.available_memory``), estimated from the config before anything is
    allocated: the buffer's transitions and bookkeeping, and for the networks every layer of
    the agent's ``hidden_sizes`` and ``head_hidden`` (``BYTES_PER_PARAMETER`` per weight)."""
    import numpy as np

    from xaer import folder_io

    def size(space: gym.Space) -> tuple[int, int]:
        shape = getattr(space, "shape", None) or ()
        return int(np.prod(shape, dtype=np.int64)), int(np.dtype(space.dtype).itemsize)

    obs, obs_item = size(obs_space)
    act, act_item = size(act_space)
    outputs = int(getattr(act_space, "n", act)) * int(config.agent.get("num_atoms", 1) or 1)
    widths = [int(w) for name in ("hidden_sizes", "head_hidden")
              for w in config.agent.get(name) or () if isinstance(w, int)]
    layers = [max(obs, 1), *widths, max(outputs, 1)]
    parameters = sum(a * b for a, b in zip(layers, layers[1:], strict=False)) * (
        2 if len(config.agent.get("head_hidden") or ()) else 1)
    need = {"hidden_sizes": parameters * BYTES_PER_PARAMETER}
    if buffer:
        slot = 2 * obs * obs_item + act * act_item + BYTES_PER_SLOT
        need["buffer_size"] = config.buffer_size * slot
    field = max(need, key=lambda k: need[k])
    left = folder_io.available_memory()
    if sum(need.values()) > left:
        raise TrainError(f"the run would need about {sum(need.values()) / 2**30:,.1f} GiB "
                         f"({field} {getattr(config, field, config.agent.get(field))!r:.60} "
                         f"alone {need[field] / 2**30:,.1f} GiB); this machine has "
                         f"{left / 2**30:,.1f} GiB left")


def check_tracking(config: TrainConfig) -> None:
    """A tracked run (``track: true``) without wandb installed is a :class:`TrainError`
    naming the extra to install, before any file is written."""
    if not config.track:
        return
    from xaer.training.run_logs import wandb_module

    try:
        wandb_module()
    except ImportError as exc:
        raise TrainError(str(exc)) from None


def build_learner(config: TrainConfig, envs: gym.vector.VectorEnv, labels: Sequence[str],
                  run_folder: str | Path | None = None
                  ) -> tuple[AgentProtocol, ReplayBufferProtocol]:
    """The agent and the replay buffer of a resolved config (errors before any file: a
    buffer that clusters by explanation for a task without them is a :class:`TrainError`);
    ``run_folder`` as for :func:`make_buffer`."""
    import torch

    from xaer.agents import make_agent

    check_threads(config.threads)
    check_tracking(config)
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    obs_space, act_space = envs.single_observation_space, envs.single_action_space
    check_memory(config, obs_space, act_space)
    agent = make_agent(resolved_field(config.algo, "algo"), obs_space, act_space,
                       seed=config.seed, device=config.device, **config.agent)
    buffer = make_buffer(config, obs_space, act_space, labels, run_folder)
    if buffer.needs_explanations and not labels:
        raise TrainError(
            f"replay {config.replay_options.scheme!r} clusters by explanation, but "
            f"{config.env_id} emits none (its vector env has no explanation_labels); "
            "use replay 'how', 'per' or 'uniform'"
        )
    return agent, buffer
