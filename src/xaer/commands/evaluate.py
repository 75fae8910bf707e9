"""The ``xaer evaluate`` command's command line: its parser and ``main``; the work is done by
:mod:`xaer.training.evaluate`."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from xaer import folder_io
from xaer.commands.help import command_parser
from xaer.training import runs
from xaer.training.builders import TrainError
from xaer.training.evaluate import default_out, evaluate, load_agent, policy_of, write_evaluation


def main(argv: Sequence[str] | None = None, prog: str = "xaer evaluate") -> int:
    """``xaer evaluate RUN_DIR [--episodes N] [--seed S] [--render out.gif]``."""
    parser = command_parser(
        prog,
        "Play greedy episodes with a trained run's agent (its latest checkpoint): mean and "
        "median return, length, explanation label rates; one CSV row per episode in --out (the "
        "run folder is not written to).",
        "xaer evaluate runs/GridDrive-Easy-v0__dqn__how+why__seed0 --episodes 100",
        "xaer evaluate runs/cartpole --seed 7 --out results/cartpole-eval.csv",
        "xaer evaluate runs/cartpole --explore --render episode.gif")
    # xaer evaluate's own options, alike other commands' only as argparse calls: --episodes,
    # --seed and --out mean other things here than in xaer explain (folding them would not fit).
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run folder with a checkpoint")
    parser.add_argument("--episodes", type=int, default=10, help="episodes")
    parser.add_argument("--seed", type=int, default=0,
                        help="the vector env's reset seed: copy k gets S + k")
    parser.add_argument("--explore", action="store_true",
                        help="act as at the end of training (ε-greedy, sampled) instead of "
                             "greedily")
    parser.add_argument("--render", metavar="OUT.gif|DIR/",
                        help="also record the first episode (a GIF, or PNG frames; default: "
                             "none)")
    parser.add_argument("--out", metavar="FILE.csv",
                        help="where the per-episode CSV goes (default: "
                             "./evaluation-<RUN_DIR's name>.csv, in the working directory)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    out_path = Path(args.out) if args.out else default_out(args.run_dir)
    try:
        trained = load_agent(args.run_dir)
        if folder_io.lexists(out_path) and out_path.is_symlink():
            raise folder_io.link_error(out_path)  # before the episodes, not after
    except (runs.CheckpointError, runs.LinkError, FileNotFoundError, TrainError) as exc:
        parser.exit(1, f"{prog}: error: {exc}\n")
    result = evaluate(trained, args.episodes, args.seed, deterministic=not args.explore)
    try:
        out = write_evaluation(result, out_path)
    except runs.LinkError as exc:
        parser.exit(1, f"{prog}: error: {exc}\n")
    s = result.summary()
    print(f"{trained.run_dir}: {trained.config.algo} on {trained.config.env_id} after "
          f"{trained.steps_done:,} steps, {args.episodes} "
          f"{'explored' if args.explore else 'greedy'} episode(s) from seed {args.seed}")
    print(f"return: mean {s['mean_return']:.3f}, median {s['median_return']:.3f}; "
          f"length: mean {s['mean_length']:.1f}")
    rates = sorted(result.label_rates().items(), key=lambda kv: -kv[1])
    if rates:
        print("labels per 1,000 steps: " + ", ".join(f"{label} {rate:.1f}"
                                                      for label, rate in rates if rate > 0))
    print(f"episodes written to {out}")
    if args.render:
        from xaer.envs.recording import save_episode

        record = save_episode(trained.config.env_id, args.render,
                              policy=policy_of(trained, not args.explore), seed=args.seed,
                              **trained.config.env_kwargs)
        print(f"recorded episode (return {record.returns[0]:.3f}, length "
              f"{record.lengths[0]}) to {args.render}")
    return 0
