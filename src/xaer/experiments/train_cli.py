"""The ``xaer train`` command line: one option per :class:`TrainConfig` field, plus
``--config``, ``--resume``, ``--run-dir`` and ``--stop-at``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import Any

import yaml

from xaer.experiments import runs
from xaer.experiments.builders import TrainError
from xaer.experiments.config import (
    FIELD_HELP,
    ConfigError,
    TrainConfig,
    parse_key_value,
    parse_value,
)

ALIASES = {"env_id": ("--env",), "total_steps": ("--steps",)}
# Fields given as repeatable KEY=VALUE options, and fields taken as text (null for None).
DICT_FIELDS = ("env_kwargs", "agent", "replay_buffer_kwargs")
TEXT_FIELDS = ("env_id", "algo", "replay", "variant", "cluster_priority", "cluster_choice",
               "drop", "device", "explainer", "replay_buffer_class")


def build_parser(prog: str = "xaer train") -> argparse.ArgumentParser:
    """``xaer train``'s options: one per config field, plus ``--config`` and ``--resume``."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Train one agent on one task; every TrainConfig field is an option "
                    "(values are YAML: 2e6, true, null). See docs/training.md.",
    )
    parser.add_argument("--config", metavar="FILE.yaml", help="read fields from a YAML file "
                        "(options given here override it)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run")
    parser.add_argument("--run-dir", metavar="DIR", help="where to write the run "
                        "(default runs/<task>__<algo>__<variant>__seed<seed>)")
    parser.add_argument("--stop-at", metavar="STEPS", help="stop with a checkpoint once this "
                        "many env steps are done; resume later with --resume")
    fields = parser.add_argument_group("config fields")
    for f in dataclasses.fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        names = (*ALIASES.get(f.name, ()), flag)
        text = FIELD_HELP[f.name].replace("%", "%%")
        if f.name in DICT_FIELDS:
            fields.add_argument(*names, dest=f.name, action="append", metavar="KEY=VALUE",
                                help=f"{text} (one entry per option, repeatable)")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            fields.add_argument(*names, dest=f.name, metavar="VALUE", help=f"{text} (required)")
        else:
            fields.add_argument(*names, dest=f.name, metavar="VALUE",
                                help=f"{text} (default: {_yaml_text(f.default)})")
    return parser


def _yaml_text(value: Any) -> str:
    """A default as it would be typed on the command line (YAML: null, true, 16384)."""
    if value is None or isinstance(value, bool):
        return yaml.safe_dump(value).split("\n")[0]
    return str(value)


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """The TrainConfig an ``xaer train`` command line describes (YAML file, then options)."""
    overrides: dict[str, Any] = {}
    for f in dataclasses.fields(TrainConfig):
        value = getattr(args, f.name)
        if value is None:
            continue
        if f.name in DICT_FIELDS:
            overrides[f.name] = dict(parse_key_value(item, f.name) for item in value)
        elif f.name in TEXT_FIELDS:
            overrides[f.name] = None if value.lower() in ("none", "null") else value
        else:
            overrides[f.name] = parse_value(value, f.name)
    if args.config:
        return TrainConfig.from_yaml(args.config, **overrides)
    return TrainConfig.from_dict(overrides, source="command line")


def main(argv: list[str] | None = None, prog: str = "xaer train") -> int:
    """``xaer train [--config FILE.yaml] [--FIELD VALUE ...] | --resume RUN_DIR``."""
    from xaer.experiments.train import resume, train

    parser = build_parser(prog)
    args = parser.parse_args(argv)
    try:
        stop_at = None if args.stop_at is None else int(float(args.stop_at))
        if args.resume:
            given = [f.name for f in dataclasses.fields(TrainConfig)
                     if getattr(args, f.name) is not None]
            if given or args.config or args.run_dir:
                parser.error("--resume takes the run's own config; drop "
                             + ", ".join(["--config"] * bool(args.config)
                                         + ["--run-dir"] * bool(args.run_dir)
                                         + ["--" + g.replace("_", "-") for g in given]))
            run_dir = resume(args.resume, stop_at=stop_at)
        else:
            run_dir = train(config_from_args(args), args.run_dir, stop_at=stop_at)
    except (runs.RunBusyError, runs.LinkError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    except (ConfigError, TrainError, runs.CheckpointError, ValueError, TypeError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    status = runs.read_status(run_dir)
    state = "complete" if status["complete"] else "stopped (resume with --resume)"
    done, total = status["steps_done"], status["total_steps"]
    over = ""
    if done > total:
        num_envs = runs.read_config(run_dir).num_envs
        over = (f" ({done - total} past the budget: the vector env steps its {num_envs} "
                "copies together, so a run ends at the first multiple of num_envs at or past "
                "total_steps)")
    print(f"{run_dir}: {done:,} of {total:,} steps, {state}{over}")
    return 0
