"""Uniform replay: ring order, uniform sampling, interface parity, persistence, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats

from xaer.replay import ReplayBatch, ReplayBuffer


def test_storage_is_preallocated_from_the_spaces(h):
    buf = ReplayBuffer(gym.spaces.Box(0, 1, (2, 3), np.float64), gym.spaces.Box(-1, 1, (2,)),
                       10)
    assert buf.obs.shape == (10, 2, 3) and buf.obs.dtype == np.float64
    assert buf.action.shape == (10, 2) and buf.action.dtype == np.float32
    assert buf.reward.dtype == np.float32 and buf.terminated.dtype == np.bool_
    assert buf.obs.flags.c_contiguous and len(buf) == 0
    disc = ReplayBuffer(h.OBS, gym.spaces.Discrete(3), 5)
    assert disc.action.shape == (5,) and disc.action.dtype == np.int64


def test_ring_overwrites_oldest_first(h):
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(h.OBS, h.ACT, 5, seed=0)
    first = buf.add(*h.transitions(rng, 3, reward=[0, 1, 2]))
    second = buf.add(*h.transitions(rng, 4, reward=[3, 4, 5, 6]))
    assert len(buf) == 5
    assert sorted(buf.reward.tolist()) == [2, 3, 4, 5, 6]
    with pytest.raises(ValueError, match="never stored"):
        buf.update_priorities(np.array([second[-1] + 5 * 10]), np.array([1.0]))
    assert first.shape == (3,)


def test_oversized_batch_keeps_its_last_transitions(h):
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(h.OBS, h.ACT, 4, seed=0)
    buf.add(*h.transitions(rng, 10, reward=np.arange(10)))
    assert sorted(buf.reward.tolist()) == [6, 7, 8, 9]


def test_sampling_is_uniform(h):
    rng = np.random.default_rng(1)
    buf = ReplayBuffer(h.OBS, h.ACT, 8, seed=3)
    buf.add(*h.transitions(rng, 8, reward=np.arange(8)))
    counts = np.zeros(8)
    for _ in range(2500):
        batch = buf.sample(8)
        assert isinstance(batch, ReplayBatch) and batch.clusters is None
        np.testing.assert_array_equal(batch.weights, 1.0)
        np.add.at(counts, batch.reward.astype(int), 1)
    assert stats.chisquare(counts).pvalue > 1e-3
    assert buf.cluster_stats()["clusters"]["all"]["times_sampled"] == 20000


def test_batch_rows_match(h):
    rng = np.random.default_rng(2)
    buf = ReplayBuffer(h.OBS, h.ACT, 16, seed=0)
    obs, act, rew, nxt, term = h.transitions(rng, 16, reward=np.arange(16))
    buf.add(obs, act, rew, nxt, term)
    batch = buf.sample(16)
    i = batch.reward.astype(int)
    np.testing.assert_array_equal(batch.obs, obs[i])
    np.testing.assert_array_equal(batch.next_obs, nxt[i])
    np.testing.assert_array_equal(batch.action, act[i])
    np.testing.assert_array_equal(batch.terminated, term[i])


def test_state_dict_reproduces_samples(h, tmp_path):
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(h.OBS, h.ACT, 20, seed=5)
    buf.add(*h.transitions(rng, 13))
    state = buf.state_dict()
    buf.save(tmp_path / "u.npz")
    after = [buf.sample(7).indices for _ in range(3)]
    for restore in ("dict", "file"):
        other = ReplayBuffer(h.OBS, h.ACT, 20, seed=99)
        if restore == "dict":
            other.load_state_dict(state)
        else:
            other.load(tmp_path / "u.npz")
        for want in after:
            np.testing.assert_array_equal(other.sample(7).indices, want)


@pytest.mark.parametrize("bad", [
    lambda b, t: b.add(t[0][:, :2], *t[1:]),
    lambda b, t: b.add(t[0], t[1].astype(np.float32) + 0.5, *t[2:]),
    lambda b, t: b.add(t[0], t[1], np.full(5, np.nan), *t[3:]),
    lambda b, t: b.add(t[0], t[1][:4], *t[2:]),
    lambda b, t: b.add(*t[:4], np.full(5, 2)),
    lambda b, t: b.sample(6),
    lambda b, t: b.sample(0),
    lambda b, t: b.update_priorities(np.array([0]), np.array([np.inf])),
])
def test_bad_input_is_rejected_without_change(h, bad):
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(h.OBS, h.ACT, 10, seed=0)
    buf.add(*h.transitions(rng, 5))
    before = buf.state_dict()
    with pytest.raises((ValueError, TypeError)):
        bad(buf, h.transitions(rng, 5))
    assert h.state_equal(before, buf.state_dict())


def test_unsupported_space_and_capacity():
    with pytest.raises(TypeError, match="Dict"):
        ReplayBuffer(gym.spaces.Dict({"a": gym.spaces.Discrete(2)}), gym.spaces.Discrete(2), 4)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(gym.spaces.Discrete(2), gym.spaces.Discrete(2), 0)
