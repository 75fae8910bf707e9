"""SSET in runs: ``xaer train --replay sset`` (the sset_* options as flags and YAML keys),
its checkpoints resume exactly, and the grid plans ``--variants sset`` with ``--set``."""

import gymnasium as gym
import numpy as np

from xaer.commands.train import build_parser, config_from_args, main
from xaer.grid.local import plan
from xaer.replay import SSETReplayBuffer
from xaer.training import runs
from xaer.training.builders import make_buffer
from xaer.training.config import TrainConfig, resolve
from xaer.training.train import resume

ARGS = ["--env", "xaer/GridDrive-Easy-v0", "--algo", "dqn", "--replay", "sset",
        "--sset-events", "[not_following_regulation:*, not_visiting_new_roads]",
        "--sset-shares", "0.15", "--sset-history", "[8, 2]", "--sset-per", "true",
        "--sset-correction", "true", "--steps", "768", "--num-envs", "16",
        "--buffer-size", "512", "--learning-starts", "128", "--batch-size", "32",
        "--train-every", "64", "--log-interval", "256", "--checkpoint-interval", "256",
        "--tensorboard", "false", "--progress", "false", "--threads", "1",
        "--agent", "hidden_sizes=[16]"]


def test_the_flags_and_yaml_carry_the_sset_options(tmp_path):
    config = resolve(config_from_args(build_parser().parse_args(ARGS)))
    options = config.replay_options
    assert (config.variant, options.scheme) == ("sset", "sset")
    assert options.sset_events == ("not_following_regulation:*", "not_visiting_new_roads")
    assert (options.sset_shares, options.sset_history, options.sset_per) == (
        (0.15, 0.15), (8, 2), True)
    config.to_yaml(tmp_path / "c.yaml")
    assert TrainConfig.from_yaml(tmp_path / "c.yaml") == config
    labels = ("moving_forward", "not_visiting_new_roads", "not_following_regulation:x")
    resolved = resolve(config, "dqn", agent_defaults={"hidden_sizes": [16]})
    buffer = make_buffer(resolved, gym.spaces.Box(0, 1, (3,), np.float32),
                         gym.spaces.Discrete(3), labels)
    assert isinstance(buffer, SSETReplayBuffer) and buffer.streams == 16
    assert buffer.cluster_names == ("default", *options.sset_events)


def test_a_run_trains_and_resumes_exactly(tmp_path):
    assert main([*ARGS, "--run-dir", str(tmp_path / "full")]) == 0
    assert main([*ARGS, "--run-dir", str(tmp_path / "part"), "--stop-at", "512"]) == 0
    resume(tmp_path / "part")
    for name in (runs.EPISODES, runs.CLUSTERS):
        assert (tmp_path / "part" / name).read_text() == (tmp_path / "full" / name).read_text()
    tables = set(runs.read_clusters(tmp_path / "full").clusters.tolist())
    assert tables == {"default", "not_following_regulation:*", "not_visiting_new_roads"}


def test_the_grid_plans_sset_runs_with_set(tmp_path):
    [run] = plan(["xaer/GridDrive-Easy-v0"], ["dqn"], ["sset"], [0], 1000, tmp_path,
                 base={"sset_events": ["not_following_regulation:*"], "sset_shares": 0.2})
    assert run.config.replay_options.scheme == "sset" and "__sset__" in run.run_dir.name
    assert run.config.replay_options.sset_shares == (0.2,)
