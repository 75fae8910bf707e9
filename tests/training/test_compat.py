"""Configs and checkpoints of earlier versions read as they meant: variant aliases, agent
options a record predates, env classes that moved (xaer.training.compat), and the committed
summary folders under results/."""

from pathlib import Path

import pytest
import yaml

from xaer.agents import DEFAULTS, EARLIER_DEFAULTS
from xaer.training.compat import MOVED_CLASSES, VARIANT_ALIASES, recorded
from xaer.training.config import TrainConfig

from .test_train import cartpole

RESULTS = Path(__file__).resolve().parents[2] / "results"


def test_a_variant_alias_names_its_variant():
    assert VARIANT_ALIASES == {"per": "baseline"}
    assert TrainConfig(env_id="x", variant="per").variant == "baseline"
    assert TrainConfig.from_dict({"env_id": "x", "variant": "per"}).variant == "baseline"


def test_a_record_takes_the_earlier_value_of_an_option_it_predates():
    old = {"env_id": "Pendulum-v1", "algo": "td3", "agent": {"gamma": 0.99}}
    assert recorded(old) == {**old, "agent": {"gamma": 0.99, "target_update": "delayed"}}
    assert recorded({"env_id": "Pendulum-v1", "algo": "td3"})["agent"] == {
        "target_update": "delayed"}
    assert old["agent"] == {"gamma": 0.99}  # the record given is left as it is
    given = {**old, "agent": {"target_update": "every_step"}}
    assert recorded(given) is given
    for algo in ("dqn", "sac"):
        record = {"env_id": "x", "algo": algo, "agent": {}}
        assert recorded(record) is record


@pytest.mark.parametrize("record", [
    {"env_id": "x"}, {"env_id": "x", "algo": None}, {"env_id": "x", "algo": ["td3"]},
    {"env_id": "x", "algo": "td3", "agent": None}, {"env_id": "x", "algo": "td3", "agent": 3}])
def test_what_is_no_record_comes_back_as_it_is(record):
    assert recorded(record) is record


def test_only_a_record_is_read_so():
    old = {"env_id": "Pendulum-v1", "algo": "td3"}
    assert TrainConfig.from_dict(old, record=True).agent == {"target_update": "delayed"}
    assert TrainConfig.from_dict(old).agent == {}


def test_the_committed_results_read_as_their_runs_ran():
    """Every config.yaml of results/ (written by earlier versions) reads as a record; a TD3
    one without target_update ran with the delayed target update."""
    paths = sorted(RESULTS.rglob("config.yaml"))
    assert paths
    for path in paths:
        stored = yaml.safe_load(path.read_text())
        config = TrainConfig.from_yaml_text(path.read_text(), path, record=True)
        for option, value in EARLIER_DEFAULTS.get(stored["algo"], {}).items():
            assert config.agent[option] == stored["agent"].get(option, value), path
        assert set(stored["agent"]) <= set(DEFAULTS[stored["algo"]]), path


def test_moved_env_classes_name_todays_classes():
    """Each earlier name of an env class maps to a class that exists by today's name."""
    import importlib

    for old, new in MOVED_CLASSES.items():
        module, name = new.rsplit(".", 1)
        assert isinstance(getattr(importlib.import_module(module), name), type), new
        assert old != new


@pytest.mark.parametrize("env_id", ["xaer/GridDrive-Medium-v0", "xaer/GraphDrive-Medium-v0"])
def test_a_checkpoint_naming_env_classes_as_earlier_versions_did_restores(env_id):
    """An env state whose classes carry their earlier names (a checkpoint written before the
    env packages moved) loads into today's env and steps as the original does."""
    import numpy as np

    from xaer.training.env_state import env_state, load_env_state
    from xaer.training.vector_envs import make_envs

    earlier = {new: old for old, new in MOVED_CLASSES.items()}

    def renamed(node):
        if isinstance(node, dict):
            return {k: (earlier.get(v, v) if k == "type" else renamed(v))
                    for k, v in node.items()}
        if isinstance(node, list):
            return [renamed(v) for v in node]
        return node

    envs = make_envs(env_id, 2)
    envs.reset(seed=3)
    state = env_state(envs)
    old_state = renamed(state)
    assert old_state != state  # the state does name a moved class
    copy = make_envs(env_id, 2)
    load_env_state(copy, old_state)
    actions = np.zeros((2, *envs.single_action_space.shape), envs.single_action_space.dtype)
    for _ in range(20):
        a, b = envs.step(actions), copy.step(actions)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_a_version_2_checkpoint_resumes_as_the_run_would_have_gone_on(tmp_path):
    """A checkpoint as version 2 wrote it (no checksum header, no log digests) still resumes,
    and the resumed run's logs are the uninterrupted run's, byte for byte."""
    import torch

    from xaer.training import checkpoints, runs
    from xaer.training.train import resume, train

    config = cartpole(total_steps=800, checkpoint_interval=400)
    full = train(config, tmp_path / "full")
    part = train(config, tmp_path / "part", stop_at=400)
    state = {k: v for k, v in checkpoints.load_checkpoint(part).items()
             if k not in ("format", "version", "log_prefixes")}
    path = checkpoints.checkpoint_path(part)
    torch.save({"format": checkpoints.CHECKPOINT_FORMAT, "version": 2, **state}, path)
    (path.parent / runs.PREVIOUS).unlink(missing_ok=True)
    assert not path.read_bytes().startswith(checkpoints.HEADER)
    resume(part)
    assert runs.read_status(part).complete
    for name in (runs.EPISODES, runs.CLUSTERS):
        assert (part / name).read_bytes() == (full / name).read_bytes(), name
