"""Presets (modern, paper) and the options that tell the authors' setup from ours: what a
resolved config holds, explicit values winning, and their effect inside the training loop."""

import logging

import numpy as np
import pytest

from xaer.commands.train import main
from xaer.training import builders, runs
from xaer.training import train as train_module
from xaer.training.config import ConfigError, TrainConfig, resolve
from xaer.training.train import resume, train

PAPER_TOP = {"num_envs": 1, "eviction": "reference", "how_mean": "decay",
             "timeouts": "terminal"}
PAPER_DQN = {"activation": "tanh", "head_hidden": [256], "max_grad_norm": 0.0}


def resolved_dqn(**fields):
    config = TrainConfig.from_dict({"env_id": "xaer/GridDrive-Medium-v0", **fields})
    return resolve(config, "dqn")


@pytest.mark.parametrize("variant, insert", [("baseline", "one"), ("how+why", "computed"),
                                             ("why", "computed")])
def test_paper_preset_sets_every_setting(variant, insert):
    config = resolved_dqn(preset="paper", variant=variant)
    values = config.to_dict()
    for name, value in {**PAPER_TOP, "insert_priority": insert}.items():
        assert values[name] == value, name
    for name, value in PAPER_DQN.items():
        assert config.agent[name] == value, name
    # settings the authors share with the modern defaults
    assert (config.buffer_size, config.learning_starts, config.batch_size) == (2**14, 2**14, 256)
    options = config.replay_options
    assert (options.xi, options.alpha, options.beta, options.eps, options.cluster_priority) == (
        1.0, 0.6, 0.4, 1e-6, "sum")


def test_paper_preset_updates_td3_targets_every_step(caplog):
    """RLlib 1.2's TD3 soft-updates its targets after every train step: the paper preset says
    so explicitly (the default agrees), and a contradicting value is used, with a warning."""
    config = TrainConfig.from_dict({"env_id": "Pendulum-v1", "preset": "paper"})
    assert resolve(config, "td3").agent["target_update"] == "every_step"
    delayed = TrainConfig.from_dict({"env_id": "Pendulum-v1", "preset": "paper",
                                     "agent": {"target_update": "delayed"}})
    with caplog.at_level(logging.WARNING, logger="xaer.config"):
        assert resolve(delayed, "td3").agent["target_update"] == "delayed"
    assert "target_update='delayed' is used" in caplog.text


def test_modern_preset_is_the_default():
    config = resolved_dqn(variant="how+why")
    assert config.preset == "modern"
    options = config.replay_options
    assert (config.num_envs, options.eviction, options.how_mean, config.insert_priority,
            config.timeouts) == (64, "bounded", "window", "max", "bootstrap")
    assert config.agent["activation"] == "relu" and config.agent["max_grad_norm"] == 40.0


def test_explicit_values_win_over_the_preset_and_are_logged(caplog):
    with caplog.at_level(logging.WARNING, logger="xaer.config"):
        config = resolved_dqn(preset="paper", variant="how+why", num_envs=8, eviction="bounded",
                         agent={"activation": "relu"})
    assert (config.num_envs, config.replay_options.eviction, config.agent["activation"]) == (
        8, "bounded", "relu")
    assert config.replay_options.how_mean == "decay" and config.agent["head_hidden"] == [256]
    text = caplog.text
    assert "num_envs=8 is used" in text and "eviction='bounded' is used" in text
    assert "activation='relu' is used" in text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="xaer.config"):
        resolved_dqn(preset="paper", variant="how+why", num_envs=1)  # agrees: nothing to say
    assert caplog.text == ""


def test_a_resolved_config_reads_back_equal(tmp_path):
    config = resolved_dqn(preset="paper", variant="baseline")
    config.to_yaml(tmp_path / "c.yaml")
    again = TrainConfig.from_yaml(tmp_path / "c.yaml")
    assert again == config
    assert resolve(again, "dqn") == config


@pytest.mark.parametrize("field, value", [("preset", "authors"), ("eviction", "oldest"),
                                          ("how_mean", "ema"), ("insert_priority", "zero"),
                                          ("timeouts", "truncate")])
def test_unknown_values_name_the_choices(field, value):
    with pytest.raises(ConfigError, match=f"unknown {field} '{value}'; choose one of"):
        TrainConfig.from_dict({"env_id": "xaer/GridDrive-Medium-v0", field: value})


def test_uniform_replay_refuses_insert_priorities():
    with pytest.raises(ConfigError, match="uniform replay has no priorities"):
        TrainConfig.from_dict({"env_id": "CartPole-v1", "replay": "uniform",
                               "insert_priority": "one"})


def _small(**fields):
    values = {"env_id": "CartPole-v1", "algo": "dqn", "total_steps": 400, "num_envs": 2,
              "buffer_size": 512, "learning_starts": 64, "batch_size": 32, "train_every": 16,
              "log_interval": 100, "checkpoint_interval": 400, "tensorboard": False,
              "progress": False, "threads": 1, "env_kwargs": {"max_episode_steps": 8},
              "agent": {"hidden_sizes": [16, 16], "target_update_interval": 50}}
    values.update(fields)
    return TrainConfig.from_dict(values)


def _captured_buffer(monkeypatch):
    captured = []
    original = builders.make_buffer

    def capture(*args, **kwargs):
        captured.append(original(*args, **kwargs))
        return captured[-1]

    monkeypatch.setattr(builders, "make_buffer", capture)
    return captured


@pytest.mark.parametrize("timeouts", ["bootstrap", "terminal"])
def test_timeouts_decide_what_a_truncation_stores(tmp_path, monkeypatch, timeouts):
    captured = _captured_buffer(monkeypatch)
    run_dir = train(_small(replay="per", timeouts=timeouts), tmp_path / "run")
    buffer = captured[0]
    stored = buffer.terminated[buffer._stamp >= 0]
    episodes = np.loadtxt(run_dir / runs.EPISODES, delimiter=",", skiprows=1, ndmin=2)
    assert (episodes[:, 2] <= 8).all() and (episodes[:, 2] == 8).sum() > 10
    if timeouts == "terminal":
        assert stored.sum() == len(episodes)  # every episode end, truncations included
    else:
        assert stored.sum() == (episodes[:, 2] < 8).sum()  # only the poles that fell


@pytest.mark.parametrize("insert", ["one", "computed", "max"])
def test_insert_priority_of_new_transitions(tmp_path, monkeypatch, insert):
    captured = _captured_buffer(monkeypatch)
    # no learning yet (learning_starts beyond the run): priorities are only the inserted ones
    train(_small(replay="per", insert_priority=insert, total_steps=60, learning_starts=64),
          tmp_path / "run", allow_no_learning=True)
    buffer = captured[0]
    live = np.flatnonzero(buffer._stamp >= 0)
    prio = buffer.priorities(buffer._stamp[live] * buffer.capacity + live)
    if insert in ("one", "max"):  # no TD error seen yet: the largest so far is still 1
        np.testing.assert_array_equal(prio, 1.0)
    else:
        assert len(np.unique(prio)) > len(prio) // 2 and (prio > 0).all()


def test_computed_priorities_are_the_agents_td_errors(tmp_path, monkeypatch):
    built = []
    original = train_module.build_learner

    def build(*args, **kwargs):
        built.append(original(*args, **kwargs))
        return built[-1]

    monkeypatch.setattr(train_module, "build_learner", build)
    config = _small(replay="how", insert_priority="computed", total_steps=40,
                    learning_starts=64)
    train(config, tmp_path / "run", allow_no_learning=True)
    agent, buffer = built[0]
    live = np.flatnonzero(buffer._stamp >= 0)
    from xaer.replay import ReplayBatch

    batch = ReplayBatch(buffer.obs[live], buffer.action[live], buffer.reward[live],
                        buffer.next_obs[live], buffer.terminated[live],
                        np.ones(len(live), np.float32), live)
    # no gradient step before learning_starts: the networks are the ones that inserted
    options = config.replay_options
    want = (np.abs(agent.td_errors(batch)) + options.eps) ** options.alpha
    got = buffer.priorities(buffer._stamp[live] * buffer.capacity + live)
    np.testing.assert_allclose(got, want, rtol=1e-5)


def test_command_line_preset(tmp_path):
    run_dir = tmp_path / "run"
    code = main(["--env", "xaer/GridDrive-Medium-v0", "--preset", "paper", "--variant",
                 "baseline", "--steps", "64", "--learning-starts", "256", "--batch-size", "32",
                 "--buffer-size", "256", "--tensorboard", "false", "--progress", "false",
                 "--agent", "hidden_sizes=[16,16]", "--run-dir", str(run_dir),
                 "--allow-no-learning"])
    assert code == 0
    config = runs.read_config(run_dir)
    assert config.preset == "paper" and config.num_envs == 1
    assert config.insert_priority == "one" and config.replay_options.eviction == "reference"
    assert config.agent["activation"] == "tanh" and config.agent["head_hidden"] == [256]
    assert main(["--env", "xaer/GridDrive-Medium-v0", "--preset", "authors"]) == 2


def test_one_env_stores_a_fragment_at_a_time_and_resumes_exactly(tmp_path, monkeypatch):
    sizes = []
    original = train_module.build_learner

    def build(*args, **kwargs):
        agent, buffer = original(*args, **kwargs)
        add = buffer.add

        def spy(*a, **k):
            sizes.append(len(a[2]))
            return add(*a, **k)

        buffer.add = spy
        return agent, buffer

    monkeypatch.setattr(train_module, "build_learner", build)
    fields = dict(env_id="xaer/GridDrive-Medium-v0", algo="dqn", preset="paper",
                  variant="how+why", num_envs=1, total_steps=640, buffer_size=256,
                  learning_starts=128, batch_size=32, train_every=64, log_interval=64,
                  checkpoint_interval=1000, tensorboard=False, progress=False, threads=1,
                  agent={"hidden_sizes": [16, 16], "head_hidden": [16]})
    whole = train(TrainConfig.from_dict(fields), tmp_path / "whole")
    assert sizes[:3] == [64, 64, 64]  # one rollout fragment per add, priorities in one pass
    sizes.clear()
    cut = train(TrainConfig.from_dict(fields), tmp_path / "cut", stop_at=300)  # mid-fragment
    resume(cut)
    for name in (runs.EPISODES, runs.CLUSTERS):
        assert (whole / name).read_text() == (cut / name).read_text()
