"""The Explain wrapper: explanations for any Gymnasium env, single and vectorised."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from xaer.envs.labels import decode_masks
from xaer.replay import XAReplayBuffer
from xaer.training.env_state import env_state, load_env_state
from xaer.training.vector_envs import explanation_labels
from xaer.wrappers import Explain, ExplainVector, ExplanationError

LABELS = ("left", "right", "leaning_right")


def side(obs, action, reward, next_obs, terminated, truncated, info) -> tuple[str, ...]:
    """CartPole: the push's side, and whether the pole leans right afterwards."""
    out = [("left", "right")[int(action)]]
    if next_obs[2] > 0:
        out.append("leaning_right")
    return tuple(out)


def actions_for(steps: int, n: int) -> np.ndarray:
    return np.random.default_rng(0).integers(0, 2, size=(steps, n))


def test_single_env_explains_every_step():
    env = Explain(gym.make("CartPole-v1"), side, labels=LABELS)
    assert env.explanation_labels == LABELS
    outer = gym.wrappers.RecordEpisodeStatistics(env)
    assert outer.get_wrapper_attr("explanation_labels") == LABELS
    obs, info = env.reset(seed=0)
    assert "explanation" not in info
    for action in (1, 0, 1):
        next_obs, _, _, _, info = env.step(action)
        assert info["explanation"] == side(obs, action, 1.0, next_obs, False, False, {})
        obs = next_obs


def test_explanations_follow_label_order_once_each():
    env = Explain(gym.make("CartPole-v1"), lambda *a: ["leaning_right", "left", "left"],
                  labels=LABELS)
    env.reset(seed=0)
    assert env.step(0)[4]["explanation"] == ("left", "leaning_right")


def test_free_form_labels_without_declared_labels():
    env = Explain(gym.make("CartPole-v1"), lambda *a: ("b", "a", "b"))
    assert env.explanation_labels == ()
    env.reset(seed=0)
    assert env.step(0)[4]["explanation"] == ("b", "a")


class InfoEnv(gym.Env):
    """A one-state env that returns the same info dict object every step."""

    observation_space = gym.spaces.Box(0, 1, (1,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self) -> None:
        self.info: dict[str, Any] = {"k": 1}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), 0.0, False, False, self.info


@pytest.mark.parametrize(("output", "message"), [
    ("left", "tuple .or list. of label strings, got str"),
    (None, "got NoneType"),
    ((), "no label"),
    (("left", 3), "3 in .* non-empty strings"),
    (("",), "non-empty strings"),
    (("left", "up"), r"unknown label 'up'; known labels: \['left', 'right', 'leaning_right'\]"),
])
def test_bad_explanations_raise_clear_errors(output, message):
    inner = InfoEnv()
    env = Explain(inner, lambda *a: output, labels=LABELS)
    env.reset(seed=0)
    with pytest.raises(ExplanationError, match=message):
        env.step(0)
    assert inner.info == {"k": 1}  # nothing added to the env's own info


def test_good_step_leaves_the_env_info_alone():
    inner = InfoEnv()
    env = Explain(inner, lambda *a: ("left",), labels=LABELS)
    env.reset(seed=0)
    assert env.step(0)[4] == {"k": 1, "explanation": ("left",)}
    assert inner.info == {"k": 1}


@pytest.mark.parametrize(("labels", "error", "message"), [
    ("left", TypeError, "sequence"),
    ((), ValueError, "at least one"),
    (("a", "a"), ValueError, "distinct"),
    (("a", ""), ValueError, "non-empty"),
])
def test_bad_label_declarations(labels, error, message):
    with pytest.raises(error, match=message):
        Explain(gym.make("CartPole-v1"), side, labels=labels)


def test_vector_masks_hold_at_most_64_labels():
    vec = gym.make_vec("CartPole-v1", num_envs=2)
    with pytest.raises(ValueError, match="at most 64"):
        Explain(vec, side, labels=[f"l{i}" for i in range(65)])
    with pytest.raises(TypeError, match="callable"):
        Explain(vec, "side")


def same_step_vec(n: int) -> gym.vector.VectorEnv:
    return gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})


def test_vector_masks_equal_the_single_env_strings():
    n, steps = 3, 60
    vec = Explain(same_step_vec(n), side, labels=LABELS)
    assert isinstance(vec, ExplainVector)
    assert explanation_labels(vec) == LABELS
    singles = [Explain(gym.make("CartPole-v1"), side, labels=LABELS) for _ in range(n)]
    vec.reset(seed=10)
    for i, env in enumerate(singles):
        env.reset(seed=10 + i)
    ended = 0
    for actions in actions_for(steps, n):
        _, _, terminated, truncated, infos = vec.step(actions)
        assert infos["explanation"].dtype == np.uint64 and infos["_explanation"].all()
        got = decode_masks(infos["explanation"], LABELS)
        for i, env in enumerate(singles):
            _, _, term, trunc, info = env.step(actions[i])
            assert got[i] == info["explanation"]
            assert (term, trunc) == (terminated[i], truncated[i])
            if term or trunc:
                env.reset()
                ended += 1
    assert ended > n  # finished episodes were explained from their last observation


def test_vector_next_step_autoreset_skips_the_reset_step():
    seen: list[Any] = []

    def record(obs, action, reward, next_obs, terminated, truncated, info):
        seen.append(next_obs)
        return side(obs, action, reward, next_obs, terminated, truncated, info)

    vec = Explain(gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync"), record,
                  labels=LABELS)
    vec.reset(seed=0)
    resetting = np.zeros(2, dtype=bool)
    skipped = 0
    for actions in actions_for(60, 2):
        seen.clear()
        obs, _, terminated, truncated, infos = vec.step(actions)
        assert (infos["_explanation"] == ~resetting).all()
        assert (infos["explanation"][resetting] == 0).all()
        assert len(seen) == int((~resetting).sum())
        skipped += int(resetting.sum())
        resetting = terminated | truncated
    assert skipped > 0


def test_vector_without_labels_gives_tuples():
    vec = Explain(same_step_vec(2), side)
    assert explanation_labels(vec) == ()
    vec.reset(seed=0)
    infos = vec.step(np.array([0, 1]))[4]
    assert infos["explanation"].dtype == object
    assert infos["explanation"][0][0] == "left" and infos["explanation"][1][0] == "right"


def test_vector_error_returns_nothing_half_way():
    calls: list[int] = []

    def bad_second(*args):
        calls.append(1)
        return ("left",) if len(calls) % 2 else ("up",)

    vec = Explain(same_step_vec(2), bad_second, labels=LABELS)
    vec.reset(seed=0)
    with pytest.raises(ExplanationError, match="unknown label 'up'"):
        vec.step(np.array([0, 0]))
    assert len(calls) == 2


def test_vector_info_and_final_obs_reach_the_explainer():
    got: list[tuple[Any, dict[str, Any], bool]] = []

    def record(obs, action, reward, next_obs, terminated, truncated, info):
        got.append((next_obs, info, terminated or truncated))
        return ("left",)

    vec = Explain(gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync",
                               vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
                               wrappers=[gym.wrappers.RecordEpisodeStatistics]),
                  record, labels=LABELS)
    vec.reset(seed=0)
    for actions in actions_for(60, 2):
        got.clear()
        obs, _, terminated, truncated, infos = vec.step(actions)
        for i, (next_obs, info, done) in enumerate(got):
            assert done == (terminated[i] or truncated[i])
            if done:  # the finished episode's last observation and info, not the reset's
                assert np.array_equal(next_obs, infos["final_obs"][i])
                assert info["episode"]["l"] > 0
            else:
                assert np.array_equal(next_obs, obs[i]) and "episode" not in info


def test_vector_masks_feed_the_replay_fast_path():
    vec = Explain(same_step_vec(4), side, labels=LABELS)
    buffer = XAReplayBuffer(vec.single_observation_space, vec.single_action_space, 64,
                            scheme="why", labels=explanation_labels(vec), seed=0)
    obs, _ = vec.reset(seed=0)
    for actions in actions_for(8, 4):
        next_obs, rewards, terminated, _, infos = vec.step(actions)
        buffer.add(obs, actions, rewards, next_obs, terminated, explanations=infos["explanation"])
        obs = next_obs
    assert set(buffer.cluster_stats()["clusters"]) <= set(LABELS)
    assert len(buffer) == 32


def test_vector_checkpoint_restores_the_same_steps():
    vec = Explain(same_step_vec(2), side, labels=LABELS)
    vec.reset(seed=3)
    vec.step(np.array([0, 1]))
    copy = Explain(same_step_vec(2), side, labels=LABELS)
    load_env_state(copy, env_state(vec))
    for actions in actions_for(30, 2):
        a, b = vec.step(actions), copy.step(actions)
        assert np.array_equal(a[0], b[0])
        assert np.array_equal(a[4]["explanation"], b[4]["explanation"])


def test_a_raising_explainer_leaves_no_stale_observation():
    """After the explain function raises, the next step is explained from the observation the
    env returned last, not from the one before."""
    seen = []

    def explain(obs, action, reward, next_obs, terminated, truncated, info):
        seen.append(np.array(obs, copy=True))
        if len(seen) == 2:
            raise RuntimeError("explainer bug")
        return ("moving",)

    env = Explain(gym.make("CartPole-v1"), explain, labels=("moving",))
    obs, _ = env.reset(seed=0)
    first, *_ = env.step(0)
    with pytest.raises(RuntimeError, match="explainer bug"):
        env.step(0)
    third_obs = env.unwrapped.state.astype(np.float32).copy()  # where the env stands now
    env.step(0)
    np.testing.assert_allclose(seen[2], third_obs, rtol=1e-6)
    np.testing.assert_array_equal(seen[1], first)
