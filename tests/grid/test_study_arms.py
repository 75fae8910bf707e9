"""Every arm of the study under results/study/ is re-runnable by one command: its ARM_ line
in the Makefile plans exactly the runs its summaries hold, with their settings."""

import re
import shlex
from pathlib import Path

import pytest
import yaml

from xaer.agents import DEFAULTS, EARLIER_DEFAULTS
from xaer.commands.config_options import parse_key_value
from xaer.commands.grid import build_parser, parse_seeds
from xaer.grid.local import plan
from xaer.training.config import TrainConfig, resolve

ROOT = Path(__file__).resolve().parents[2]
STUDY = ROOT / "results" / "study"
# In an arm's folder while some of its runs are still to train: which, and from what commit.
IN_PROGRESS = "IN_PROGRESS"
FIELDS = ("env_id", "algo", "variant", "seed", "total_steps", "preset", "num_envs", "xi",
          "eviction", "how_mean", "insert_priority", "timeouts")


def arms() -> dict[str, list[str]]:
    """ARM_<name> -> its xaer grid arguments, from the Makefile (continuations joined,
    make variables expanded)."""
    text = (ROOT / "Makefile").read_text().replace("\\\n", " ")
    variables = dict(re.findall(r"^([A-Za-z_][\w-]*) :=(.*)$", text, flags=re.M))
    expand = re.compile(r"\$\(([\w-]+)\)")

    def value(name: str) -> str:
        return expand.sub(lambda m: value(m.group(1)), variables[name]).strip()

    return {name[4:]: shlex.split(value(name)) for name in variables if name.startswith("ARM_")}


ARMS = arms()


def test_every_arm_folder_has_a_command():
    folders = sorted(p.name for p in STUDY.iterdir() if p.is_dir())
    assert folders and not [f for f in folders if f not in ARMS], \
        f"add an ARM_ line to the Makefile for {[f for f in folders if f not in ARMS]}"


@pytest.mark.parametrize("arm", sorted(p.name for p in STUDY.iterdir() if p.is_dir()))
def test_the_command_plans_the_arm_s_runs(arm):
    args = build_parser().parse_args([*ARMS[arm], "--root", "runs/study/" + arm])
    base = dict(parse_key_value(item, "set") for item in args.set)
    grid = plan(args.tasks.split(","), args.algos.split(","), args.variants.split(","),
                parse_seeds(args.seeds), int(float(args.steps)), args.root, base)
    kept = sorted(p.name for p in (STUDY / arm).iterdir() if p.is_dir())
    planned = sorted(cell.run_dir.name for cell in grid)
    if (STUDY / arm / IN_PROGRESS).is_file():  # an arm still training: part of its plan
        assert kept and set(kept) <= set(planned), arm
        grid = [cell for cell in grid if cell.run_dir.name in kept]
    else:
        assert planned == kept
    for cell in grid:
        stored = yaml.safe_load((STUDY / arm / cell.run_dir.name / "config.yaml").read_text())
        # the stored agent over today's defaults: options added since the run was made
        # (TD3's target_update) are known
        defaults = {**DEFAULTS[stored["algo"]], **stored["agent"]}
        planned = resolve(TrainConfig.from_dict(cell.config.to_dict()), stored["algo"],
                          agent_defaults=defaults, warn=False).to_dict()
        for field in FIELDS:
            assert _plain(planned[field]) == _plain(stored[field]), (
                arm, cell.run_dir.name, field)
        # an agent option whose default changed since: the arm names the value its runs had
        ran = TrainConfig.from_dict(stored, record=True).agent
        for option in EARLIER_DEFAULTS.get(stored["algo"], {}):
            assert planned["agent"][option] == ran[option], (arm, cell.run_dir.name, option)


def _plain(value):
    """Numbers as floats (YAML keeps 1e6 and 1000000, 3 and 3.0 apart), the rest as is."""
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) \
        else value
