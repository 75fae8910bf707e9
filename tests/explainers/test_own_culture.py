"""A culture of one's own (docs/own_culture.md): new labels in the env, xaer explain, training."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import gymnasium as gym
import yaml

import xaer  # noqa: F401
from xaer.commands.explain import main as explain_main
from xaer.cultures import load_culture
from xaer.training import runs
from xaer.training.config import TrainConfig
from xaer.training.train import train

ROADWORKS = "not_following_regulation:roadworks"


def write_culture(path: Path) -> Path:
    """Medium plus roads under repair, passable at 10 or less (as in the tutorial)."""
    culture = yaml.safe_load((resources.files("xaer.cultures") / "data" / "medium.yaml")
                             .read_text())
    culture["name"] = "my_culture"
    culture["road_properties"]["Roadworks"] = {"p": 0.3}
    culture["arguments"]["roadworks"] = {"road": ["Roadworks"],
                                         "text": "the road is under repair"}
    culture["arguments"]["speed<=10"] = {"speed_le": 10,
                                         "text": "the vehicle drives at 10 or less"}
    culture["attacks"] += [["roadworks", "no_ticket"], ["speed<=10", "roadworks"]]
    path.write_text(yaml.safe_dump(culture, sort_keys=False))
    return path


def test_own_culture_adds_its_label(tmp_path):
    path = write_culture(tmp_path / "my_culture.yaml")
    assert load_culture(str(path)).judge({"Roadworks": True}, {}, speed=50).explanation == (
        "roadworks",)
    env = gym.make("xaer/GridDrive-Medium-v0", culture=str(path))
    assert env.unwrapped.explanation_labels[-1] == ROADWORKS


def test_explain_takes_a_culture_file(tmp_path, capsys):
    path = write_culture(tmp_path / "my_culture.yaml")
    assert explain_main(["--culture", str(path), "--episodes", "30", "--out",
                         str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| GridDrive, culture")]
    assert len(rows) == 2 and ROADWORKS in rows[0]
    assert (tmp_path / "out" / "GridDrive-my_culture.png").read_bytes()[:4] == b"\x89PNG"


def test_explain_reports_an_unknown_culture(tmp_path, capsys):
    assert explain_main(["--culture", str(tmp_path / "missing.yaml"), "--episodes", "1",
                         "--out", str(tmp_path)]) == 2
    assert "no such file" in capsys.readouterr().err


def test_training_clusters_by_the_new_label(tmp_path):
    path = write_culture(tmp_path / "my_culture.yaml")
    config = TrainConfig(env_id="xaer/GridDrive-Medium-v0", env_kwargs={"culture": str(path)},
                         variant="how+why", total_steps=512, num_envs=16, buffer_size=512,
                         learning_starts=128, batch_size=32, log_interval=256,
                         agent={"hidden_sizes": [16]}, tensorboard=False, progress=False,
                         threads=1)
    run_dir = train(config, tmp_path / "run")
    clusters = runs.read_clusters(run_dir)
    assert {f"{ROADWORKS}|better", f"{ROADWORKS}|worse"} <= set(clusters.clusters.tolist())
    last = clusters.steps == 512
    sizes = dict(zip(clusters.clusters[last].tolist(), clusters.sizes[last].tolist(),
                     strict=True))
    assert sizes[f"{ROADWORKS}|worse"] > 0
