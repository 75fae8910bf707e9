"""Recording episodes of any ``rgb_array`` environment as an animated GIF, an MP4 video or
PNG frames, each frame captioned with its step, reward and explanation labels
(``xaer.envs.captions``); the ``xaer render`` command is ``xaer.commands.render``.

A policy is a name (``"random"``, ``"rule-aware"``: ``xaer.envs.policies``), an
import path ``"module:attribute"``, or a callable ``policy(env, obs, rng) -> action``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
from PIL import Image

from xaer.envs.captions import Caption, caption_frames, explanation_of
from xaer.envs.policies import POLICIES
from xaer.envs.video import require_ffmpeg, write_mp4

Policy = Callable[[gym.Env, Any, np.random.Generator], Any]
NO_DITHER = Image.Dither.NONE


@dataclass
class Recording:
    """What ``save_episode`` wrote: the files, each episode's return and length, and what
    each frame's caption says (also with ``caption=False``, where no strip is drawn)."""

    paths: list[Path] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    frames: int = 0
    captions: list[Caption] = field(default_factory=list)


def resolve_policy(policy: str | Policy) -> Policy:
    """A policy callable from a name, a ``"module:attribute"`` path, or a callable."""
    if callable(policy):
        return policy
    if not isinstance(policy, str):
        raise TypeError(f"policy must be a name, 'module:attribute' or a callable, got {policy!r}")
    if ":" in policy:
        module_name, _, attribute = policy.partition(":")
        try:
            found = getattr(importlib.import_module(module_name), attribute)
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"cannot load policy {policy!r}: {exc}") from exc
        if not callable(found):
            raise ValueError(f"policy {policy!r} is not callable")
        return found
    if policy not in POLICIES:
        raise ValueError(
            f"unknown policy {policy!r}; known: {sorted(POLICIES)} or 'module:attribute'"
        )
    return POLICIES[policy]


def _output_kind(out: Path, raw: str) -> str:
    if out.suffix.lower() in (".gif", ".mp4"):
        return out.suffix.lower()[1:]
    if raw.endswith(("/", "\\")) or out.suffix == "" or out.is_dir():
        return "dir"
    raise ValueError(f"out must be a .gif or .mp4 file or a directory, got {raw!r}")


def save_episode(
    env_id: str | gym.Env,
    out: str | Path,
    policy: str | Policy = "random",
    seed: int = 0,
    episodes: int = 1,
    fps: int | None = None,
    max_steps: int | None = None,
    caption: bool = True,
    **env_kwargs: Any,
) -> Recording:
    """Roll out ``episodes`` episodes and save every frame.

    ``env_id`` is a registered id (made with ``render_mode="rgb_array"`` and ``env_kwargs``)
    or an env already built with that render mode. The first episode is ``reset(seed=seed)``,
    later ones continue with ``reset()``. ``out`` ending in ``.gif`` gets one animated GIF
    of all episodes, ``.mp4`` one H.264 video (``xaer.envs.video``: an ffmpeg is needed, from
    ``pip install "xaer[video]"`` or on PATH, else :class:`VideoWriterError` before any step
    is taken); ``fps`` defaults to the env's ``metadata["render_fps"]``. A directory gets PNG
    frames ``episode<e>_step<t>.png``. ``max_steps`` caps each episode's length.

    With ``caption`` (the default), every frame gets a strip underneath saying the episode,
    the step, its reward, the return so far and ``info["explanation"]`` (``Caption``); the
    env's own frame is unchanged above it.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be at least 1, got {max_steps}")
    raw = str(out)
    out = Path(out)
    kind = _output_kind(out, raw)
    ffmpeg = require_ffmpeg() if kind == "mp4" else None
    act = resolve_policy(policy)
    if isinstance(env_id, str):
        env = gym.make(env_id, render_mode="rgb_array", **env_kwargs)
        owned = True
    else:
        env, owned = env_id, False
    if env.render_mode != "rgb_array":
        raise ValueError(f"the env must use render_mode='rgb_array', got {env.render_mode!r}")
    fps = fps or int(env.metadata.get("render_fps", 4))
    if fps < 1:
        raise ValueError(f"fps must be at least 1, got {fps}")

    record = Recording()
    try:
        frames = _roll_out(env, act, seed, episodes, max_steps, record)
    finally:
        if owned:
            env.close()
    record.frames = len(frames)
    pictures = [frame for _, _, frame in frames]
    if caption:
        pictures = caption_frames(pictures, record.captions)
    record.paths.extend(_write(kind, out, frames, pictures, fps, ffmpeg))
    return record


def _roll_out(env: gym.Env, act: Policy, seed: int, episodes: int, max_steps: int | None,
              record: Recording) -> list[tuple[int, int, np.ndarray]]:
    """Play the episodes of :func:`save_episode`: every frame as (episode, step, frame);
    each frame's caption, each episode's return and length go into ``record``."""
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    frames: list[tuple[int, int, np.ndarray]] = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed) if episode == 0 else env.reset()
        frames.append((episode, 0, cast(np.ndarray, env.render())))  # rgb_array mode
        record.captions.append(Caption(episode, 0, None, 0.0, None))
        total, steps, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(act(env, obs, rng))
            total += float(reward)
            steps += 1
            frames.append((episode, steps, cast(np.ndarray, env.render())))
            record.captions.append(
                Caption(episode, steps, float(reward), total, explanation_of(info)))
            done = terminated or truncated or (max_steps is not None and steps >= max_steps)
        record.returns.append(total)
        record.lengths.append(steps)
    return frames


def _write(kind: str, out: Path, frames: list[tuple[int, int, np.ndarray]],
           pictures: list[np.ndarray], fps: int, ffmpeg: str | None) -> list[Path]:
    """Write ``pictures`` (the frames, captioned or not) as ``kind`` (``_output_kind``) to
    ``out``; returns the files written."""
    if kind == "gif":
        out.parent.mkdir(parents=True, exist_ok=True)
        # a fast per-frame palette: Pillow's default adaptive quantiser is ~20x slower
        images = [
            Image.fromarray(frame).quantize(256, Image.Quantize.FASTOCTREE, dither=NO_DITHER)
            for frame in pictures
        ]
        images[0].save(
            out, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0
        )
        return [out]
    if kind == "mp4":
        out.parent.mkdir(parents=True, exist_ok=True)
        return [write_mp4(pictures, out, fps, ffmpeg)]
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for (episode, step, _), frame in zip(frames, pictures, strict=True):
        path = out / f"episode{episode:03d}_step{step:04d}.png"
        Image.fromarray(frame).save(path)
        paths.append(path)
    return paths
