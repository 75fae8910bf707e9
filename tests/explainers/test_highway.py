"""The highway-env explainer: labels from highway-env's own reward terms."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("highway_env")

from xaer.envs.labels import decode_masks  # noqa: E402
from xaer.explainers import load_explainer  # noqa: E402
from xaer.explainers.highway import HIGHWAY_LABELS, REWARD_TERMS, explain, make_env  # noqa: E402
from xaer.training import checkpoints, runs  # noqa: E402
from xaer.training.config import ConfigError, TrainConfig  # noqa: E402
from xaer.training.train import resume, train  # noqa: E402
from xaer.training.vector_envs import explanation_labels, make_envs  # noqa: E402
from xaer.wrappers import ExplanationError  # noqa: E402


def expected(info: dict) -> tuple[str, ...]:
    terms = info["rewards"]
    labels = [t for t in REWARD_TERMS if terms[t] > 0]
    return tuple(labels + ["off_road"] * (terms["on_road_reward"] == 0))


def test_labels_are_fixed_and_registered():
    assert HIGHWAY_LABELS == ("collision_reward", "right_lane_reward", "high_speed_reward",
                              "on_road_reward", "off_road")
    assert load_explainer("highway").labels == HIGHWAY_LABELS
    with pytest.raises(ValueError, match="unknown explainer 'nope'.*highway"):
        load_explainer("nope")


def test_real_highway_steps():
    env = make_env()
    assert env.get_wrapper_attr("explanation_labels") == HIGHWAY_LABELS
    assert env.observation_space.shape == (5, 5)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    crashes = 0
    for _ in range(40):
        _, _, terminated, truncated, info = env.step(int(rng.integers(5)))
        assert info["explanation"] == expected(info)
        assert ("collision_reward" in info["explanation"]) == info["crashed"]
        assert "on_road_reward" in info["explanation"]  # meta-actions keep to the lanes
        if terminated or truncated:
            crashes += info["crashed"]
            env.reset()
    assert crashes > 0


def test_explain_reads_each_term():
    terms = dict.fromkeys(REWARD_TERMS, 0.0)
    assert explain(None, 0, 0.0, None, False, False, {"rewards": terms}) == ("off_road",)
    terms.update(collision_reward=1.0, right_lane_reward=0.5, on_road_reward=1.0)
    assert explain(None, 0, 0.0, None, True, False, {"rewards": terms}) == (
        "collision_reward", "right_lane_reward", "on_road_reward")
    with pytest.raises(ExplanationError, match=r"info\['rewards'\].*info keys: \[\]"):
        explain(None, 0, 1.0, None, False, False, {})


def test_vector_highway_emits_masks():
    envs = make_envs("highway-fast-v0", 2, explainer="highway")
    assert explanation_labels(envs) == HIGHWAY_LABELS
    envs.reset(seed=0)
    infos = envs.step(np.array([1, 3]))[4]
    assert infos["explanation"].dtype == np.uint64
    assert all("on_road_reward" in e for e in decode_masks(infos["explanation"], HIGHWAY_LABELS))
    envs.close()


def test_config_knows_the_explainers():
    assert TrainConfig(env_id="highway-fast-v0", explainer="highway").explainer == "highway"
    with pytest.raises(ConfigError, match=r"unknown explainer 'nope'; choose one of \['highway'\]"):
        TrainConfig(env_id="highway-fast-v0", explainer="nope")


TINY = {"env_id": "highway-fast-v0", "explainer": "highway", "replay": "how+why",
        "total_steps": 200, "num_envs": 2, "learning_starts": 64, "batch_size": 32,
        "buffer_size": 256, "log_interval": 100, "agent": {"hidden_sizes": [16]},
        "tensorboard": False, "progress": False, "threads": 1}


def test_train_clusters_by_highway_labels(tmp_path):
    from xaer.commands.train import main

    args = ["--env", "highway-fast-v0", "--explainer", "highway", "--replay", "how+why",
            "--steps", "200", "--num-envs", "2", "--learning-starts", "64", "--batch-size", "32",
            "--buffer-size", "256", "--log-interval", "100", "--agent", "hidden_sizes=[16]",
            "--tensorboard", "false", "--progress", "false", "--threads", "1",
            "--run-dir", str(tmp_path / "run")]
    assert main(args) == 0
    clusters = runs.read_clusters(tmp_path / "run")
    names = set(clusters.clusters.tolist())
    assert names == {f"{label}|{how}" for label in HIGHWAY_LABELS for how in ("better", "worse")}
    last = clusters.steps == 200
    sizes = dict(zip(clusters.clusters[last].tolist(), clusters.sizes[last].tolist(),
                     strict=True))
    assert 0 < sum(sizes.values()) <= 200  # stored per rollout fragment of 64 steps
    assert sizes["on_road_reward|better"] + sizes["on_road_reward|worse"] > 0
    assert runs.read_config(tmp_path / "run").explainer == "highway"
    episodes = (tmp_path / "run" / runs.EPISODES).read_text().splitlines()
    assert episodes[0] == "step,return,length," + ",".join(HIGHWAY_LABELS)


@pytest.mark.slow
def test_interrupted_highway_run_resumes_with_new_episodes(tmp_path):
    # highway-env's state is not arrays: checkpoints hold none, and resume resets the envs
    whole = train(TrainConfig.from_dict(TINY), tmp_path / "whole")
    part = train(TrainConfig.from_dict(TINY), tmp_path / "part", stop_at=100)
    assert checkpoints.load_checkpoint(part)["envs"] is None
    resume(part)
    assert runs.read_status(part).complete
    a, b = runs.read_episodes(whole), runs.read_episodes(part)
    before = a.steps <= 100
    assert b.steps[b.steps <= 100].tolist() == a.steps[before].tolist()
    after = b.steps > 100
    assert np.all(b.lengths[after] <= (b.steps[after] - 100) // 2)
