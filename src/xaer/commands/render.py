"""The ``xaer render`` command: ``xaer.envs.recording``'s :func:`~xaer.envs.recording.save_episode`
with one more kind of policy, a trained run's folder (its agent, greedy, on its own task)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import gymnasium as gym

from xaer.commands.help import command_parser
from xaer.envs.recording import Policy, save_episode
from xaer.envs.video import VideoWriterError
from xaer.training import runs


def build_parser(prog: str = "xaer render", policy_help: str = "random, rule-aware, or "
                 "module:attribute", env_required: bool = True,
                 more_examples: Sequence[str] = ()) -> argparse.ArgumentParser:
    """``xaer render``'s options (the command line of :func:`save_episode`); without
    ``env_required``, ``--env`` defaults to the task of a run folder given as ``--policy``
    (``xaer render``'s, with ``more_examples`` of that)."""
    parser = command_parser(
        prog, "Save episodes of a task as an animated GIF, an MP4 video or PNG frames, each "
        "frame captioned with its step, reward and explanation labels.",
        f"{prog} --env xaer/GridDrive-Hard-v0 --policy rule-aware --episodes 2 --out hard.gif",
        f"{prog} --env xaer/GraphDrive-Medium-v0 --out frames/   # PNG frames",
        *more_examples)
    parser.add_argument("--env", required=env_required,
                        help="task id, e.g. xaer/GridDrive-Hard-v0" + (
                            "" if env_required else " (default: a run folder's own task)"))
    parser.add_argument("--policy", default="random", help=policy_help)
    parser.add_argument("--episodes", type=int, default=1, help="episodes (default 1)")
    parser.add_argument("--seed", type=int, default=0,
                        help="the first episode's reset seed (default 0)")
    parser.add_argument("--fps", type=int, default=None,
                        help="GIF or MP4 frame rate (env default)")
    parser.add_argument("--max-steps", type=int, default=None, help="cap on episode length")
    parser.add_argument("--no-caption", action="store_true",
                        help="the env's frames alone, without the step/reward/label strip")
    parser.add_argument("--out", required=True,
                        help="a .gif or .mp4 file (MP4 needs ffmpeg: pip install "
                             "'xaer[video]'), or a directory for PNGs")
    return parser


def record(args: argparse.Namespace, parser: argparse.ArgumentParser, env_id: str,
           policy: str | Policy, **env_kwargs: Any) -> int:
    """Run :func:`save_episode` for parsed ``xaer render`` options and report it."""
    try:
        done = save_episode(
            env_id, args.out, policy=policy, seed=args.seed, episodes=args.episodes,
            fps=args.fps, max_steps=args.max_steps, caption=not args.no_caption, **env_kwargs,
        )
    except VideoWriterError as exc:
        parser.exit(1, f"{parser.prog}: error: {exc}\n")
    except (ValueError, TypeError, gym.error.Error) as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    for e, (ret, length) in enumerate(zip(done.returns, done.lengths, strict=True)):
        print(f"episode {e}: return {ret:.3f}, length {length}")
    many = f"{len(done.paths)} files in {args.out}"
    where = done.paths[0] if len(done.paths) == 1 else many
    print(f"wrote {done.frames} frames: {where}")
    return 0


def main(argv: Sequence[str] | None = None, prog: str = "xaer render") -> int:
    """``xaer render [--env ID] --policy random|rule-aware|module:attr|RUN_DIR --out OUT``."""
    parser = build_parser(prog, policy_help="random (the default), rule-aware, "
                          "module:attribute, or a run folder (its trained agent, greedy, on "
                          "its own task)",
                          env_required=False, more_examples=(
                              f"{prog} --policy runs/easy --episodes 3 --out easy.mp4"
                              "   # a trained run (MP4: xaer[video])",))
    args = parser.parse_args(argv)
    if runs.holds_run(args.policy):
        from xaer.training.evaluate import load_agent, policy_of

        try:
            trained = load_agent(args.policy)
        except (runs.CheckpointError, runs.LinkError) as exc:
            parser.exit(1, f"{prog}: error: {exc}\n")
        env_id = args.env or trained.config.env_id
        if env_id != trained.config.env_id:
            parser.error(f"the run in {args.policy} was trained on {trained.config.env_id}, "
                         f"not {env_id}")
        return record(args, parser, env_id, policy_of(trained), **trained.config.env_kwargs)
    if args.env is None:
        parser.error("--env is required unless --policy is a run folder")
    return record(args, parser, args.env, args.policy)
