"""Explainers by name: registering one's own, and a library that is not installed."""

from __future__ import annotations

import sys

import pytest

from xaer.explainers import EXPLAINERS, load_explainer
from xaer.training import runs
from xaer.training.config import ConfigError, TrainConfig
from xaer.training.train import train
from xaer.training.vector_envs import make_envs

SIDE = '''
from xaer.explainers import Explainer

def side(obs, action, reward, next_obs, terminated, truncated, info):
    return (("left", "right")[int(action)],)

EXPLAINER = Explainer(side, ("left", "right"))
'''


@pytest.fixture
def module_dir(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for name in ("my_side", "my_missing"):
        sys.modules.pop(name, None)


def test_own_explainer_trains_by_name(module_dir, monkeypatch):
    (module_dir / "my_side.py").write_text(SIDE)
    monkeypatch.setitem(EXPLAINERS, "side", "my_side:EXPLAINER")
    config = TrainConfig(env_id="CartPole-v1", explainer="side", variant="why", total_steps=256,
                         num_envs=4, buffer_size=256, learning_starts=64, batch_size=32,
                         log_interval=128, agent={"hidden_sizes": [16]}, tensorboard=False,
                         progress=False, threads=1)
    run_dir = train(config, module_dir / "run")
    assert set(runs.read_clusters(run_dir).clusters.tolist()) == {"left", "right"}


def test_missing_library_names_the_extra(module_dir, monkeypatch):
    (module_dir / "my_missing.py").write_text("import no_such_simulator_xyz\n")
    monkeypatch.setitem(EXPLAINERS, "sim", "my_missing:EXPLAINER")
    with pytest.raises(ImportError, match=r"needs 'no_such_simulator_xyz'.*xaer\[sim\]"):
        load_explainer("sim")
    with pytest.raises(ConfigError, match="no_such_simulator_xyz"):
        make_envs("CartPole-v1", 1, explainer="sim")


def test_command_line_explainer_option():
    from xaer.commands.train import build_parser, config_from_args

    for text, value in (("none", None), ("highway", "highway")):
        args = build_parser().parse_args(["--env", "CartPole-v1", "--explainer", text])
        assert config_from_args(args).explainer == value
    with pytest.raises(ConfigError, match="unknown explainer 'nope'"):
        config_from_args(build_parser().parse_args(["--env", "CartPole-v1", "--explainer",
                                                    "nope"]))
