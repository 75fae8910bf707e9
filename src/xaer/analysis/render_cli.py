"""The ``xaer render`` command: ``xaer.envs.recording`` with one more kind of policy, a
trained run's folder (its agent, greedy, on its own task)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from xaer.envs.recording import build_parser, record
from xaer.training import runs


def main(argv: Sequence[str] | None = None, prog: str = "xaer render") -> int:
    """``xaer render [--env ID] --policy random|rule-aware|module:attr|RUN_DIR --out OUT``."""
    parser = build_parser(prog, policy_help="random (the default), rule-aware, "
                          "module:attribute, or a run folder (its trained agent, greedy, on "
                          "its own task)",
                          env_required=False, more_examples=(
                              f"{prog} --policy runs/easy --episodes 3 --out easy.mp4"
                              "   # a trained run (MP4: xaer[video])",))
    args = parser.parse_args(argv)
    if (Path(args.policy) / runs.CONFIG).is_file():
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
