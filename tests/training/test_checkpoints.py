"""Checkpoints hold tensors, arrays and plain values only, and resume envs without them."""

import collections
import logging

import gymnasium as gym
import numpy as np
import pytest
import torch

from xaer.training import checkpoints, runs
from xaer.training.config import TrainConfig
from xaer.training.train import resume, train

from .test_env_state import DequeCartPole
from .test_train import cartpole


class RunsCode:
    """Unpickling this runs code: what a hostile checkpoint would hold."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').close()",))


def test_a_checkpoint_that_would_run_code_is_refused(tmp_path):
    config = TrainConfig(env_id="CartPole-v1")
    marker = tmp_path / "ran"
    path = checkpoints.checkpoint_path(tmp_path)
    path.parent.mkdir()
    torch.save({"format": checkpoints.CHECKPOINT_FORMAT, "version": checkpoints.CHECKPOINT_VERSION,
                "config": config.to_dict(), "envs": RunsCode(marker)}, path)
    with pytest.raises(runs.CheckpointError, match="could run code"):
        checkpoints.load_checkpoint(tmp_path, config)
    assert not marker.exists()


def test_a_run_folder_with_such_a_checkpoint_is_not_resumed(tmp_path):
    run_dir = train(cartpole(), tmp_path / "run", stop_at=400)
    marker = tmp_path / "ran"
    payload = checkpoints.load_checkpoint(run_dir)
    payload["buffer"] = RunsCode(marker)
    torch.save(payload, checkpoints.checkpoint_path(run_dir))
    before = (run_dir / runs.EPISODES).read_bytes()
    with pytest.raises(runs.CheckpointError, match="could run code"):
        resume(run_dir)
    assert not marker.exists()
    assert (run_dir / runs.EPISODES).read_bytes() == before


def test_a_version_1_checkpoint_is_refused(tmp_path):
    path = checkpoints.checkpoint_path(tmp_path)
    path.parent.mkdir()
    torch.save({"format": checkpoints.CHECKPOINT_FORMAT, "version": 1, "envs": b"pickled env"},
               path)
    with pytest.raises(runs.CheckpointError, match="checkpoint version 1 without a checksum "
                                                   "header; this xaer reads versions 2, 3"):
        checkpoints.load_checkpoint(tmp_path)


def test_state_that_needs_code_is_refused_before_writing(tmp_path):
    with pytest.raises(runs.CheckpointError, match=r"state_dict\(\)"):
        checkpoints.save_checkpoint(tmp_path, {"buffer": {"queue": collections.deque([1])}})
    assert not checkpoints.has_checkpoint(tmp_path)


def test_checkpoints_hold_numpy_arrays_and_scalars(tmp_path):
    state = {"a": np.arange(3, dtype=np.uint64), "s": np.float32(0.5), "e": np.zeros((0, 2)),
             "rng": np.random.default_rng(0).bit_generator.state, "t": torch.ones(2)}
    checkpoints.save_checkpoint(tmp_path, state)
    back = checkpoints.load_checkpoint(tmp_path)
    assert back["a"].dtype == np.uint64 and back["a"].tolist() == [0, 1, 2]
    assert back["s"] == np.float32(0.5) and back["e"].shape == (0, 2)
    assert back["rng"] == state["rng"] and back["t"].equal(state["t"])


gym.register("xaer-tests/DequeCartPole-v0", entry_point=DequeCartPole, max_episode_steps=500)


def test_an_env_without_array_state_is_reset_on_resume(tmp_path, caplog):
    config = cartpole(env_id="xaer-tests/DequeCartPole-v0")
    with caplog.at_level(logging.WARNING, logger="xaer.train"):
        part = train(config, tmp_path / "part", stop_at=600)
    saved = [r for r in caplog.records if "cannot be checkpointed as arrays" in r.getMessage()]
    assert len(saved) == 1 and "deque" in saved[0].getMessage()  # two checkpoints, one warning
    assert checkpoints.load_checkpoint(part)["envs"] is None
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="xaer.train"):
        resume(part)
    assert len([r for r in caplog.records if "holds no env state" in r.getMessage()]) == 1
    assert runs.is_complete(part) and runs.read_status(part).steps_done == 1200
    ep = runs.read_episodes(part)
    assert np.all(np.diff(ep.steps) >= 0)
    after = ep.steps > 600
    # the resumed envs started new episodes at step 600: none is longer than the time since
    assert after.any() and np.all(ep.lengths[after] <= (ep.steps[after] - 600) // 4)
    assert np.all(ep.lengths[~after] <= ep.steps[~after] // 4)
