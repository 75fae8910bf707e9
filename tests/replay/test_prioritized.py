"""Proportional prioritised replay: priorities, distribution, weights, stale updates,
equality with XAER's "none" scheme, persistence, bad input."""

import numpy as np
import pytest
from scipy import stats

from xaer.replay import PrioritizedReplayBuffer, XAReplayBuffer


def filled(h, n=6, capacity=8, seed=0, cls=PrioritizedReplayBuffer, **kw):
    rng = np.random.default_rng(seed)
    buf = cls(h.OBS, h.ACT, capacity, seed=seed, **kw)
    idx = buf.add(*h.transitions(rng, n, reward=np.arange(n)))
    return buf, idx


def test_priorities_follow_the_formula_and_new_ones_get_the_max(h):
    buf, idx = filled(h)
    np.testing.assert_array_equal(buf.priorities(idx), 1.0)
    td = np.array([0.5, -2.0, 0.0, 3.0, -0.1, 1.0])
    buf.update_priorities(idx, td)
    np.testing.assert_allclose(buf.priorities(idx), (np.abs(td) + 1e-6) ** 0.6, rtol=1e-15)
    rng = np.random.default_rng(1)
    new = buf.add(*h.transitions(rng, 1))
    assert buf.priorities(new)[0] == pytest.approx((3.0 + 1e-6) ** 0.6, rel=1e-15)
    given = buf.add(*h.transitions(rng, 1), priorities=np.array([0.25]))
    assert buf.priorities(given)[0] == 0.25
    h.check_invariants(buf)


def test_sampling_distribution_and_weights(h):
    buf, idx = filled(h)
    td = np.array([0.5, 2.0, 0.01, 3.0, 0.1, 1.0])
    buf.update_priorities(idx, td)
    p = (np.abs(td) + 1e-6) ** 0.6
    prob = p / p.sum()
    counts = np.zeros(6)
    for _ in range(400):
        batch = buf.sample(6)
        k = batch.reward.astype(int)
        np.add.at(counts, k, 1)
        np.testing.assert_allclose(batch.weights, (prob.min() / prob[k]) ** 0.4, atol=1e-6)
        np.testing.assert_array_equal(batch.indices, idx[k])
    assert stats.chisquare(counts, prob * counts.sum()).pvalue > 1e-3
    assert buf.cluster_stats()["clusters"]["all"]["times_sampled"] == 2400


def test_oldest_is_overwritten_and_stale_updates_ignored(h):
    buf, idx = filled(h, n=8, capacity=8)
    batch = buf.sample(8)
    rng = np.random.default_rng(3)
    new = buf.add(*h.transitions(rng, 3, reward=[10, 11, 12]))
    assert np.isnan(buf.priorities(idx[:3])).all()
    assert not np.isnan(buf.priorities(idx[3:])).any()
    before = buf.priorities(new)
    buf.update_priorities(batch.indices, np.full(8, 5.0))
    np.testing.assert_array_equal(buf.priorities(new), before)
    live = np.isin(batch.indices, idx[3:])
    np.testing.assert_allclose(buf.priorities(batch.indices[live]), (5.0 + 1e-6) ** 0.6)
    assert sorted(buf.reward.tolist()) == [3, 4, 5, 6, 7, 10, 11, 12]
    h.check_invariants(buf)


def ops(buf, h, seed):
    """A fixed sequence of adds, samples and updates; returns every sample's output."""
    rng = np.random.default_rng(seed)
    out = []
    for step in range(12):
        buf.add(*h.transitions(rng, 5), explanations=[("a",)] * 5)
        batch = buf.sample(min(len(buf), 9))
        out.append((batch.indices.copy(), batch.weights.copy()))
        buf.update_priorities(batch.indices, rng.normal(size=batch.indices.shape[0]) * step)
    return out


def test_none_scheme_is_exactly_per(h):
    per, _ = filled(h, capacity=17, seed=4)
    none, _ = filled(h, capacity=17, seed=4, cls=XAReplayBuffer, scheme="none", xi=3.0)
    for (i1, w1), (i2, w2) in zip(ops(per, h, 7), ops(none, h, 7), strict=True):
        np.testing.assert_array_equal(i1, i2)
        np.testing.assert_array_equal(w1, w2)
    assert per.cluster_stats()["clusters"] == none.cluster_stats()["clusters"]
    assert len(per) == len(none) == 17


def test_state_dict_round_trip_reproduces_everything(h, tmp_path):
    buf, _ = filled(h, capacity=20, seed=2)
    ops(buf, h, 1)
    state = buf.state_dict()
    buf.save(tmp_path / "per.npz")
    want = ops(buf, h, 2)
    for how in ("dict", "file"):
        other = PrioritizedReplayBuffer(h.OBS, h.ACT, 20, seed=123)
        other.load_state_dict(state) if how == "dict" else other.load(tmp_path / "per.npz")
        got = ops(other, h, 2)
        for (i1, w1), (i2, w2) in zip(want, got, strict=True):
            np.testing.assert_array_equal(i1, i2)
            np.testing.assert_array_equal(w1, w2)
        h.check_invariants(other)


def test_state_of_another_configuration_is_refused(h):
    buf, _ = filled(h)
    other = PrioritizedReplayBuffer(h.OBS, h.ACT, 9)
    with pytest.raises(ValueError, match="configured"):
        other.load_state_dict(buf.state_dict())
    with pytest.raises(ValueError, match="not a replay-buffer state"):
        other.load_state_dict({"arrays": {}})


BAD = {
    "nan td": lambda b, i, t: b.update_priorities(i, np.r_[np.nan, np.ones(5)]),
    "inf td": lambda b, i, t: b.update_priorities(i, np.r_[np.ones(5), -np.inf]),
    "td length": lambda b, i, t: b.update_priorities(i, np.ones(5)),
    "td shape": lambda b, i, t: b.update_priorities(i, np.ones((6, 1))),
    "index float": lambda b, i, t: b.update_priorities(i.astype(float), np.ones(6)),
    "index negative": lambda b, i, t: b.update_priorities(-i - 1, np.ones(6)),
    "index unknown": lambda b, i, t: b.update_priorities(i + 1000 * b.capacity, np.ones(6)),
    "negative priority": lambda b, i, t: b.add(*t, priorities=-np.ones(4)),
    "zero priority": lambda b, i, t: b.add(*t, priorities=np.zeros(4)),
    "nan priority": lambda b, i, t: b.add(*t, priorities=np.full(4, np.nan)),
    "huge priority": lambda b, i, t: b.add(*t, priorities=np.full(4, 1e200)),
    "huge td": lambda b, i, t: b.update_priorities(i, np.r_[np.ones(5), 1e308]),
    "priority shape": lambda b, i, t: b.add(*t, priorities=np.ones(3)),
    "obs shape": lambda b, i, t: b.add(t[0][:, :2], *t[1:]),
    "obs dtype": lambda b, i, t: b.add(t[0].astype(str), *t[1:]),
    "action dtype": lambda b, i, t: b.add(t[0], t[1] + 0.5, *t[2:]),
    "next_obs rows": lambda b, i, t: b.add(t[0], t[1], t[2], t[3][:3], t[4]),
    "reward nan": lambda b, i, t: b.add(t[0], t[1], np.full(4, np.inf), *t[3:]),
    "obs nan": lambda b, i, t: b.add(np.where(np.arange(4)[:, None] == 2, np.nan, t[0]),
                                     *t[1:]),
    "next_obs inf": lambda b, i, t: b.add(*t[:3], np.full_like(t[3], np.inf), t[4]),
    "terminated": lambda b, i, t: b.add(*t[:4], np.full(4, 0.5)),
    "batch too large": lambda b, i, t: b.sample(7),
    "batch zero": lambda b, i, t: b.sample(0),
    "batch float": lambda b, i, t: b.sample(2.0),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_rejected_without_change(h, case):
    buf, idx = filled(h)
    rng = np.random.default_rng(5)
    batch = buf.sample(4)
    buf.update_priorities(batch.indices, rng.normal(size=4))
    before = buf.state_dict()
    with pytest.raises((ValueError, TypeError)):
        BAD[case](buf, idx, h.transitions(rng, 4))
    assert h.state_equal(before, buf.state_dict())


@pytest.mark.parametrize("kw", [{"alpha": -1}, {"beta": float("nan")}, {"eps": 0},
                                {"capacity": 0}, {"capacity": 2.5}])
def test_bad_options(h, kw):
    args = {"capacity": 8, **kw}
    with pytest.raises(ValueError):
        PrioritizedReplayBuffer(h.OBS, h.ACT, **args)


def test_large_but_bounded_td_errors_keep_the_weights_finite(h):
    buf, idx = filled(h, cls=XAReplayBuffer, scheme="none")
    buf.update_priorities(idx, np.r_[np.ones(5), 1e150])  # priority 1e90, under the bound
    batch = buf.sample(6)
    assert np.all(np.isfinite(batch.weights)) and np.all(batch.weights > 0)
    with pytest.raises(ValueError, match=r"td_errors\[5\] = 1e\+308 gives a priority above "
                       r"1e\+100 .* the learner has diverged"):
        buf.update_priorities(idx, np.r_[np.ones(5), 1e308])
