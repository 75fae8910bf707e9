"""The ``xaer train`` command line: one option per config key (:func:`config_keys`: the
:class:`TrainConfig` fields, the replay options among them), plus ``--config``, ``--resume``,
``--run-dir``, ``--stop-at`` and ``--allow-no-learning``."""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
from typing import Any

import yaml

from xaer.commands.config_options import parse_key_value, parse_value
from xaer.commands.help import command_parser
from xaer.training import runs
from xaer.training.builders import TrainError
from xaer.training.config import (
    RESUME_SETTINGS,
    ConfigError,
    TrainConfig,
    config_keys,
    key_default,
    key_help,
)

ALIASES = {"env_id": ("--env",), "total_steps": ("--steps",),
           "wandb_project": ("--wandb-project-name",)}  # CleanRL's spelling too
# Fields given as repeatable KEY=VALUE options, and fields taken as text (null for None).
DICT_FIELDS = ("env_kwargs", "agent", "replay_buffer_kwargs")
TEXT_FIELDS = ("env_id", "algo", "replay", "variant", "cluster_priority", "cluster_choice",
               "drop", "device", "explainer", "replay_buffer_class", "wandb_project",
               "wandb_entity")
# Fields whose option alone means true, as CleanRL's flag of the same name (--track)
FLAG_FIELDS = ("track",)


def build_parser(prog: str = "xaer train") -> argparse.ArgumentParser:
    """``xaer train``'s options: one per config field, plus ``--config`` and ``--resume``."""
    parser = command_parser(
        prog, "Train one agent on one task; every TrainConfig field is an option (values are "
        "YAML: 2e6, true, null). A run starts by printing its budget and, once it has been "
        "timed on this machine, its projected wall time. See docs/training.md, the page "
        "\"Training runs\" (training.html) of the documentation site (make docs builds it "
        "into build/site).",
        "xaer train --env xaer/GridDrive-Medium-v0 --algo dqn --variant how+why --steps 2e6 "
        "--seed 0",
        "xaer train --env CartPole-v1 --variant how --steps 20000 --learning-starts 1024 "
        "--run-dir runs/cartpole",
        "xaer train --resume runs/cartpole      # continue an interrupted run")
    parser.add_argument("--config", metavar="FILE.yaml", help="read fields from a YAML file "
                        "(options given here override it; default: none)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run "
                        "(default: none, a new run)")
    parser.add_argument("--run-dir", metavar="DIR", help="where to write the run; a folder "
                        "that holds a run already is refused (continue it with --resume) "
                        "(default: runs/<task>__<algo>__<variant>__seed<seed>)")
    parser.add_argument("--stop-at", metavar="STEPS", help="stop with a checkpoint once this "
                        "many env steps are done; resume later with --resume (default: none, "
                        "the whole budget)")
    parser.add_argument("--allow-no-learning", action="store_true",
                        help="train even when the budget ends before learning_starts (no "
                             "gradient step: the run only collects transitions); refused "
                             "otherwise")
    fields = parser.add_argument_group("config fields")
    for key in config_keys():
        names = (*ALIASES.get(key, ()), "--" + key.replace("_", "-"))
        text = key_help(key).replace("%", "%%")
        default = key_default(key)
        if key in DICT_FIELDS:
            fields.add_argument(*names, dest=key, action="append", metavar="KEY=VALUE",
                                help=f"{text} (one entry per option, repeatable; default: "
                                     "none)")
        elif default is dataclasses.MISSING:
            fields.add_argument(*names, dest=key, metavar="VALUE", help=f"{text} (required)")
        else:
            flag: dict[str, Any] = {"nargs": "?", "const": "true"} if key in FLAG_FIELDS else {}
            fields.add_argument(*names, dest=key, metavar="VALUE", **flag,
                                help=f"{text} (default: {_yaml_text(default)})")
    return parser


def _yaml_text(value: Any) -> str:
    """A default as it would be typed on the command line (YAML: null, true, 16384)."""
    if value is None or isinstance(value, bool):
        return yaml.safe_dump(value).split("\n")[0]
    return str(value)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The TrainConfig an ``xaer train`` command line describes (YAML file, then options)."""
    overrides: dict[str, Any] = {}
    for key in config_keys():
        value = getattr(args, key)
        if value is None:
            continue
        if key in DICT_FIELDS:
            overrides[key] = dict(parse_key_value(item, key) for item in value)
        elif key in TEXT_FIELDS:
            overrides[key] = None if value.lower() in ("none", "null") else value
        else:
            overrides[key] = parse_value(value, key)
    if args.config:
        return TrainConfig.from_yaml(args.config, **overrides)
    return TrainConfig.from_dict(overrides, source="command line")


def _steps(text: str) -> int:
    """``--stop-at``'s value: a non-negative whole number of steps (``2e5`` allowed)."""
    try:
        steps = float(text.replace("_", ""))
    except ValueError:
        steps = float("nan")
    if not steps.is_integer() or steps < 0:  # NaN and infinities are not integers
        raise ConfigError(f"--stop-at must be a non-negative whole number of steps, got "
                          f"{text!r}")
    return int(steps)


def main(argv: list[str] | None = None, prog: str = "xaer train") -> int:
    """``xaer train [--config FILE.yaml] [--FIELD VALUE ...] | --resume RUN_DIR``."""
    from xaer.training.train import resume, train

    parser = build_parser(prog)
    args = parser.parse_args(argv)
    try:
        stop_at = None if args.stop_at is None else _steps(args.stop_at)
        if args.resume:
            given = [key for key in config_keys() if getattr(args, key) is not None]
            fixed = [key for key in given if key not in (*RESUME_SETTINGS, "device")]
            if fixed or args.config or args.run_dir or args.allow_no_learning:
                parser.error("--resume takes the run's own config (only "
                             + ", ".join("--" + k.replace("_", "-") for k in RESUME_SETTINGS)
                             + " may change); drop "
                             + ", ".join(["--config"] * bool(args.config)
                                         + ["--run-dir"] * bool(args.run_dir)
                                         + ["--allow-no-learning"] * args.allow_no_learning
                                         + ["--" + g.replace("_", "-") for g in fixed]))
            settings = {key: args.device if key == "device" else parse_value(
                getattr(args, key), key) for key in given}
            run_dir = resume(args.resume, stop_at=stop_at, settings=settings)
        else:
            run_dir = train(config_from_args(args), args.run_dir, stop_at=stop_at,
                            allow_no_learning=args.allow_no_learning)
    except (runs.RunBusyError, OSError) as exc:  # a busy folder, a link, a full disk
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    except (ConfigError, TrainError, runs.CheckpointError, ValueError, TypeError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # before the loop's own handler, or a second Ctrl-C in it
        folder = args.resume or args.run_dir
        print(f"{prog}: interrupted; " + (
            f"continue with: xaer train --resume {shlex.quote(folder)}" if folder else
            "any run folder it began under runs/ continues with xaer train --resume DIR"),
            file=sys.stderr)
        return 130
    status = runs.read_status(run_dir)
    state = "complete" if status.complete else (
        f"stopped; continue with: xaer train --resume {shlex.quote(str(run_dir))}")
    done, total = status.steps_done, int(status.total_steps or 0)
    over = ""
    if done > total:
        num_envs = runs.read_config(run_dir).num_envs
        over = (f" ({done - total} past the budget: the vector env steps its {num_envs} "
                "copies together, so a run ends at the first multiple of num_envs at or past "
                "total_steps)")
    print(f"{run_dir}: {done:,} of {total:,} steps, {state}{over}")
    return 0
