"""TrainConfig: the defaults of docs/training.md, variants, YAML and command-line loading,
validation."""

import pytest

from xaer.experiments.config import ConfigError, TrainConfig, variant_name
from xaer.experiments.train_cli import build_parser, config_from_args

AGENT_DEFAULTS = {"learning_rate": 5e-4, "gamma": 0.99, "batch_size": 256, "dueling": True}


def test_spec_defaults():
    c = TrainConfig(env_id="xaer/GridDrive-Medium-v0")
    assert (c.buffer_size, c.learning_starts, c.batch_size, c.train_every) == (
        2**14, 2**14, 256, 64)
    assert (c.alpha, c.beta, c.eps, c.cluster_priority) == (0.6, 0.4, 1e-6, "sum")
    assert c.total_steps == 40_000_000
    assert c.how_window == 256 and c.cluster_choice == "min" and c.drop == "oldest"


@pytest.mark.parametrize(("algo", "xi"), [("dqn", 1.0), ("td3", 1.0), ("sac", 3.0)])
def test_xi_default_per_algo(algo, xi):
    r = TrainConfig(env_id="x").resolved(algo, AGENT_DEFAULTS)
    assert r.xi == xi and r.algo == algo
    assert TrainConfig(env_id="x", xi=2).resolved(algo, AGENT_DEFAULTS).xi == 2


def test_resolved_merges_agent_defaults_and_passes_batch_size():
    r = TrainConfig(env_id="x", batch_size=128, learning_starts=128,
                    agent={"learning_rate": "1e-3"}).resolved("dqn", AGENT_DEFAULTS)
    assert r.agent == {"learning_rate": 1e-3, "gamma": 0.99, "batch_size": 128, "dueling": True}
    # a resolved config resolves to itself (config.yaml can seed a new run)
    assert r.resolved("dqn", AGENT_DEFAULTS) == r


def test_unknown_agent_hyperparameter():
    with pytest.raises(ConfigError, match=r"unknown dqn hyperparameter.*'lr'"):
        TrainConfig(env_id="x", agent={"lr": 1}).resolved("dqn", AGENT_DEFAULTS)
    with pytest.raises(ConfigError, match="batch_size"):
        TrainConfig(env_id="x", agent={"batch_size": 64}).resolved("dqn", AGENT_DEFAULTS)


@pytest.mark.parametrize(
    ("variant", "replay", "priority"),
    [("baseline", "none", "sum"), ("how", "how", "sum"), ("why", "why", "sum"),
     ("how+why", "how+why", "sum"), ("how+why-sans-simplicity", "how+why", None)],
)
def test_variants_set_replay(variant, replay, priority):
    c = TrainConfig(env_id="x", variant=variant).with_variant()
    assert (c.variant, c.replay, c.cluster_priority) == (variant, replay, priority)
    assert variant_name(replay, priority) == variant


def test_variant_named_from_replay():
    assert TrainConfig(env_id="x").with_variant().variant == "how+why"
    assert TrainConfig(env_id="x", replay="none").with_variant().variant == "baseline"
    assert TrainConfig(env_id="x", replay="how+why",
                       cluster_priority=None).with_variant().variant == "how+why-sans-simplicity"
    assert TrainConfig(env_id="x", replay="per").with_variant().variant == "per"


def test_inconsistent_variant_and_replay():
    with pytest.raises(ConfigError, match="variant 'baseline' means replay='none'"):
        TrainConfig(env_id="x", variant="baseline", replay="how")


@pytest.mark.parametrize(
    ("fields", "message"),
    [({"algo": "ppo"}, "unknown algo 'ppo'"),
     ({"replay": "fancy"}, "unknown replay 'fancy'"),
     ({"variant": "best"}, "unknown variant 'best'"),
     ({"cluster_priority": "max"}, "unknown cluster_priority 'max'"),
     ({"xi": 0.5}, "xi must be >= 1"),
     ({"num_envs": 0}, "num_envs must be >= 1"),
     ({"total_steps": 1.5}, "total_steps must be an integer"),
     ({"batch_size": 512, "buffer_size": 256}, "exceeds buffer_size"),
     ({"learning_starts": 10}, "learning_starts .* at least batch_size"),
     ({"drop": "newest"}, "unknown drop"),
     ({"eps": 0.0}, "eps must be > 0"),
     ({"tensorboard": "yes"}, "tensorboard must be true or false")],
)
def test_invalid_values(fields, message):
    with pytest.raises(ConfigError, match=message):
        TrainConfig(env_id="x", **fields)


def test_yaml_round_trip_and_overrides(tmp_path):
    c = TrainConfig(env_id="CartPole-v1", algo="dqn", replay="how", total_steps=5000,
                    agent={"gamma": 0.9}, cluster_priority=None)
    path = tmp_path / "c.yaml"
    c.to_yaml(path)
    assert TrainConfig.from_yaml(path) == c
    assert TrainConfig.from_yaml(path, seed=3).seed == 3


def test_yaml_numbers_written_as_text(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("env_id: CartPole-v1\ntotal_steps: 2e6\neps: 1e-5\nlog_interval: 1_000\n")
    c = TrainConfig.from_yaml(path)
    assert (c.total_steps, c.eps, c.log_interval) == (2_000_000, 1e-5, 1000)


def test_yaml_errors(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("env_id: CartPole-v1\nlearning_rate: 1\n")
    with pytest.raises(ConfigError, match=r"unknown field\(s\) \['learning_rate'\]"):
        TrainConfig.from_yaml(path)
    path.write_text("env_id: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        TrainConfig.from_yaml(path)
    path.write_text("- a\n- b\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        TrainConfig.from_yaml(path)
    with pytest.raises(ConfigError, match="cannot read config file"):
        TrainConfig.from_yaml(tmp_path / "missing.yaml")
    path.write_text("seed: 1\n")
    with pytest.raises(ConfigError, match="env_id is required"):
        TrainConfig.from_yaml(path)


def test_command_line_fields_and_yaml_precedence(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("env_id: CartPole-v1\nseed: 4\nnum_envs: 8\n")
    args = build_parser().parse_args([
        "--config", str(path), "--steps", "2e4", "--seed", "1", "--xi", "2",
        "--cluster-priority", "none", "--replay", "how+why", "--agent", "gamma=0.5",
        "--agent", "learning_rate=1e-3", "--env-kwargs", "culture=hard", "--progress", "false",
    ])
    c = config_from_args(args)
    assert (c.env_id, c.total_steps, c.seed, c.num_envs, c.xi) == ("CartPole-v1", 20_000, 1, 8, 2)
    assert c.cluster_priority is None and c.progress is False
    assert c.agent == {"gamma": 0.5, "learning_rate": 1e-3}
    assert c.env_kwargs == {"culture": "hard"}


def test_command_line_bad_key_value():
    args = build_parser().parse_args(["--env", "CartPole-v1", "--agent", "gamma"])
    with pytest.raises(ConfigError, match="expects KEY=VALUE"):
        config_from_args(args)
