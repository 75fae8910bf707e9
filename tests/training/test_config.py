"""TrainConfig: the defaults of docs/training.md, variants, YAML and command-line loading,
validation."""

import logging

import pytest

from xaer.commands.train import build_parser, config_from_args
from xaer.replay import ReplayOptions
from xaer.training.config import ConfigError, TrainConfig, config_keys, resolve, variant_name

AGENT_DEFAULTS = {"learning_rate": 5e-4, "gamma": 0.99, "batch_size": 256, "dueling": True}


def test_spec_defaults():
    c = TrainConfig(env_id="xaer/GridDrive-Medium-v0")
    assert (c.buffer_size, c.learning_starts, c.batch_size, c.train_every) == (
        2**14, 2**14, 256, 64)
    o = c.replay_options
    assert (o.alpha, o.beta, o.eps, o.cluster_priority) == (0.6, 0.4, 1e-6, "sum")
    assert c.total_steps == 40_000_000
    assert o.how_window == 256 and o.cluster_choice == "min" and o.drop == "oldest"
    assert (o.scheme, o.xi, o.eviction, o.how_mean) == (None, None, None, None)  # decided later


@pytest.mark.parametrize(("algo", "xi"), [("dqn", 1.0), ("td3", 1.0), ("sac", 3.0)])
def test_xi_default_per_algo(algo, xi):
    r = resolve(TrainConfig(env_id="x"), algo, agent_defaults=AGENT_DEFAULTS)
    assert r.replay_options.xi == xi and r.algo == algo
    given = TrainConfig(env_id="x", replay_options=ReplayOptions(xi=2))
    assert resolve(given, algo, agent_defaults=AGENT_DEFAULTS).replay_options.xi == 2


def test_resolved_merges_agent_defaults_and_passes_batch_size():
    r = resolve(TrainConfig(env_id="x", batch_size=128, learning_starts=128,
                            agent={"learning_rate": "1e-3"}), "dqn", agent_defaults=AGENT_DEFAULTS)
    assert r.agent == {"learning_rate": 1e-3, "gamma": 0.99, "batch_size": 128, "dueling": True}
    # a resolved config resolves to itself (config.yaml can seed a new run)
    assert resolve(r, "dqn", agent_defaults=AGENT_DEFAULTS) == r


def test_unknown_agent_hyperparameter():
    with pytest.raises(ConfigError, match=r"unknown dqn hyperparameter.*'lr'"):
        resolve(TrainConfig(env_id="x", agent={"lr": 1}), "dqn", agent_defaults=AGENT_DEFAULTS)
    with pytest.raises(ConfigError, match="batch_size"):
        resolve(TrainConfig(env_id="x", agent={"batch_size": 64}), "dqn",
                agent_defaults=AGENT_DEFAULTS)


@pytest.mark.parametrize(
    ("variant", "replay", "priority"),
    [("baseline", "per", "sum"), ("how", "how", "sum"), ("why", "why", "sum"),
     ("how+why", "how+why", "sum"), ("how+why-sans-simplicity", "how+why", None)],
)
def test_variants_set_replay(variant, replay, priority):
    c = resolve(TrainConfig(env_id="x", variant=variant))
    assert (c.variant, c.replay_options.scheme, c.replay_options.cluster_priority) == (
        variant, replay, priority)
    assert variant_name(replay, priority) == variant


def test_resolve_without_an_algorithm_names_the_variant_and_fills_the_preset(caplog):
    """What a grid plans before any env exists: the variant, the scheme and the preset's
    settings; the algorithm's (xi, agent) wait for the algorithm."""
    planned = resolve(TrainConfig(env_id="x", variant="how"))
    assert (planned.variant, planned.replay_options.scheme, planned.num_envs) == (
        "how", "how", 64)
    assert (planned.algo, planned.agent, planned.replay_options.xi) == (None, {}, None)
    assert resolve(planned) == planned
    with pytest.raises(TypeError, match="agent_defaults with the algo"):
        resolve(planned, agent_defaults=AGENT_DEFAULTS)
    # a task that emits no explanations: how+why has nothing to cluster by, how is the default
    with caplog.at_level(logging.WARNING, logger="xaer.config"):
        quiet = resolve(TrainConfig(env_id="x"), labels=False)
    assert (quiet.variant, quiet.replay_options.scheme) == ("how", "how")
    assert "x emits no explanations (no explainer given): replay defaults to 'how'" in \
        caplog.text
    assert resolve(TrainConfig(env_id="x", variant="why"), labels=False).variant == "why"


def test_variant_named_from_replay():
    def variant(**options):
        return resolve(TrainConfig(env_id="x", replay_options=ReplayOptions(**options))).variant

    assert resolve(TrainConfig(env_id="x")).variant == "how+why"
    assert variant(scheme="per") == variant(scheme="none") == "baseline"  # one name, an alias
    assert variant(scheme="how+why", cluster_priority=None) == "how+why-sans-simplicity"
    assert TrainConfig(env_id="x", variant="per").variant == "baseline"
    assert TrainConfig.from_dict({"env_id": "x", "replay": "none"}).replay_options.scheme == "per"


def test_inconsistent_variant_and_replay():
    with pytest.raises(ConfigError, match="variant 'baseline' means replay='per'"):
        TrainConfig(env_id="x", variant="baseline", replay_options=ReplayOptions(scheme="how"))


@pytest.mark.parametrize(
    ("fields", "message"),
    [({"algo": "ppo"}, "unknown algo 'ppo'"),
     ({"replay": "fancy"}, "unknown scheme 'fancy'"),
     ({"variant": "best"}, "unknown variant 'best'"),
     ({"cluster_priority": "max"}, "unknown cluster_priority 'max'"),
     ({"xi": 0.5}, "xi must be a finite number >= 1"),
     ({"num_envs": 0}, "num_envs must be >= 1"),
     ({"total_steps": 1.5}, "total_steps must be an integer"),
     ({"batch_size": 512, "buffer_size": 256}, "exceeds buffer_size"),
     ({"learning_starts": 10}, "learning_starts .* at least batch_size"),
     ({"drop": "newest"}, "unknown drop"),
     ({"eps": 0.0}, "eps must be a finite number > 0"),
     ({"tensorboard": "yes"}, "tensorboard must be true or false")],
)
def test_invalid_values(fields, message):
    with pytest.raises(ConfigError, match=message):
        TrainConfig.from_dict({"env_id": "x", **fields})


def test_yaml_round_trip_and_overrides(tmp_path):
    c = TrainConfig(env_id="CartPole-v1", algo="dqn", total_steps=5000, agent={"gamma": 0.9},
                    replay_options=ReplayOptions(scheme="how", cluster_priority=None))
    path = tmp_path / "c.yaml"
    c.to_yaml(path)
    assert TrainConfig.from_yaml(path) == c
    assert TrainConfig.from_yaml(path, seed=3).seed == 3


def test_yaml_numbers_written_as_text(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("env_id: CartPole-v1\ntotal_steps: 2e6\neps: 1e-5\nlog_interval: 1_000\n")
    c = TrainConfig.from_yaml(path)
    assert (c.total_steps, c.replay_options.eps, c.log_interval) == (2_000_000, 1e-5, 1000)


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
    assert (c.env_id, c.total_steps, c.seed, c.num_envs, c.replay_options.xi) == (
        "CartPole-v1", 20_000, 1, 8, 2)
    assert c.replay_options.cluster_priority is None and c.progress is False
    assert c.replay_options.scheme == "how+why"
    assert c.agent == {"gamma": 0.5, "learning_rate": 1e-3}
    assert c.env_kwargs == {"culture": "hard"}


def test_command_line_bad_key_value():
    args = build_parser().parse_args(["--env", "CartPole-v1", "--agent", "gamma"])
    with pytest.raises(ConfigError, match="expects KEY=VALUE"):
        config_from_args(args)


def test_replay_options_are_top_level_keys(tmp_path):
    """YAML, the command line and to_dict spell the buffer's options as top-level keys, in
    the order they always had (``replay`` after ``algo``); every key is an xaer train flag."""
    c = TrainConfig(env_id="x", replay_options=ReplayOptions(scheme="why", xi=3, drop="oldest"))
    data = c.to_dict()
    assert list(data) == list(config_keys())
    assert list(data)[:4] == ["env_id", "algo", "replay", "variant"]
    assert (data["replay"], data["xi"], data["drop"]) == ("why", 3, "oldest")
    assert "replay_options" not in data and TrainConfig.from_dict(data) == c
    flags = {a.dest for a in build_parser()._actions}
    assert set(config_keys()) <= flags
    text = build_parser().format_help()
    assert "--xi VALUE" in text and "XAER cluster size proportion" in text
