"""XAER: cluster-size bounds, eviction order, cluster choice, the sampling distribution and
importance weights of docs/replay.md, HOW labels, the bit-mask fast path, persistence, bad input."""

import numpy as np
import pytest
from scipy import stats

from xaer.replay import XAReplayBuffer

LABELS = tuple(f"l{i}" for i in range(10))


def zipf_labels(rng, n, k=10, a=1.5):
    p = 1.0 / np.arange(1, k + 1) ** a
    return rng.choice(k, n, p=p / p.sum())


@pytest.mark.parametrize("xi", [1.0, 1.5, 2.0, 3.0, 7.0])
@pytest.mark.parametrize("drop", ["oldest", "lowest_priority"])
def test_cluster_sizes_stay_within_bounds(h, xi, drop):
    rng = np.random.default_rng(int(xi * 10))
    n = 120
    buf = XAReplayBuffer(h.OBS, h.ACT, n, scheme="why", xi=xi, drop=drop, seed=0)
    for step in range(60):
        b = int(rng.integers(1, 9))
        labels = zipf_labels(rng, b)
        before = buf._state.clusters["size"].copy()
        buf.add(*h.transitions(rng, b), explanations=[(f"l{x}",) for x in labels])
        size = buf._state.clusters["size"]
        c = int((size > 0).sum())
        s_min, s_max = h.spec_bounds(n, c, xi)
        assert size.max() <= s_max
        stats_ = buf.cluster_stats()
        assert (stats_["S_min"], stats_["S_max"]) == (s_min, s_max)
        if b == 1 and c == int((before > 0).sum()):
            # one insertion under unchanged bounds: a cluster below S_min never loses
            lost = np.nonzero(size[: before.shape[0]] < before)[0]
            assert all(before[d] >= s_min for d in lost)
        if step % 10 == 0:
            buf.update_priorities(buf.sample(min(8, len(buf))).indices, rng.normal(size=8)[
                : min(8, len(buf))])
        h.check_invariants(buf)


def test_eviction_order(h):
    """Own oldest at S_max; trimming when C grows; globally oldest among clusters >= S_min."""
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 12, scheme="why", xi=2.0, seed=0)

    def add(label, k=1):
        return [int(i) for i in buf.add(*h.transitions(rng, k), explanations=[(label,)] * k)]

    b = add("B", 2)
    a = add("A", 9)  # C=2: S_min=3, S_max=9
    live = set(b + a)
    a += add("A")  # A at S_max: its own oldest goes
    live = (live - {a[0]}) | {a[-1]}
    c = add("C")  # C=3: S_min=2, S_max=8: A trimmed to 8, oldest first
    live = (live - {a[1]}) | set(c)
    c += add("C")  # 11 -> 12 stored
    live |= {c[-1]}
    assert len(buf) == 12
    c += add("C")  # full: oldest among clusters >= S_min=2 is B's first
    live = (live - {b[0]}) | {c[-1]}
    c += add("C")  # B (1) is below S_min now: A's oldest goes
    live = (live - {a[2]}) | {c[-1]}
    alive = {int(i) for i, k in zip(b + a + c, buf.cluster_of(np.array(b + a + c)), strict=True)
             if k >= 0}
    assert alive == live
    sizes = {k: v["size"] for k, v in buf.cluster_stats()["clusters"].items()}
    assert sizes == {"B": 1, "A": 7, "C": 4}
    h.check_invariants(buf)


def test_lowest_priority_drop_evicts_the_smallest_priority(h):
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 6, scheme="why", drop="lowest_priority", seed=0)
    idx = buf.add(*h.transitions(rng, 6), explanations=[("a",)] * 6,
                  priorities=np.array([5.0, 4.0, 0.5, 3.0, 2.0, 1.0]))
    new = buf.add(*h.transitions(rng, 2), explanations=[("a",)] * 2,
                  priorities=np.array([9.0, 0.1]))
    alive = buf.cluster_of(np.r_[idx, new]) >= 0
    np.testing.assert_array_equal(alive, [1, 1, 0, 1, 1, 0, 1, 1])
    h.check_invariants(buf)


@pytest.mark.parametrize("choice", ["min", "max"])
def test_candidate_choice(h, choice):
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 50, scheme="why", xi=5, cluster_choice=choice, seed=0)
    buf.add(*h.transitions(rng, 4), explanations=[("x",)] * 3 + [("y",)])
    idx = buf.add(*h.transitions(rng, 1), explanations=[("x", "y")])
    want = "y" if choice == "min" else "x"
    assert buf.cluster_names[buf.cluster_of(idx)[0]] == want
    # ties are broken at random, each candidate about half the time
    tie = XAReplayBuffer(h.OBS, h.ACT, 5000, scheme="why", xi=5, cluster_choice=choice, seed=1)
    tie.add(*h.transitions(rng, 2), explanations=[("x",), ("y",)])
    picks = []
    for _ in range(200):
        i = tie.add(*h.transitions(rng, 1), explanations=[("x", "y")])
        picks.append(tie.cluster_of(i)[0])
        tie.add(*h.transitions(rng, 1), explanations=[("y",) if picks[-1] == 0 else ("x",)])
    assert 60 < sum(picks) < 140


def test_random_choice_is_uniform_over_candidates(h):
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 4000, scheme="why", xi=9, cluster_choice="random",
                         seed=2)
    buf.add(*h.transitions(rng, 3000), explanations=[("a", "b", "c")] * 3000)
    sizes = [v["size"] for v in buf.cluster_stats()["clusters"].values()]
    assert stats.chisquare(sizes).pvalue > 1e-3


def hand_built(h, cluster_priority, xi=3.0):
    """3 clusters of 1, 2 and 4 transitions with distinct priorities."""
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 12, scheme="why", xi=xi,
                         cluster_priority=cluster_priority, seed=11)
    labels = ["a", "b", "b", "c", "c", "c", "c"]
    prio = np.array([0.3, 1.0, 2.0, 0.5, 0.25, 4.0, 1.5])
    idx = buf.add(*h.transitions(rng, 7, reward=np.arange(7)),
                  explanations=[(x,) for x in labels], priorities=prio)
    return buf, idx, labels, prio


def spec_joint(labels, prio, cluster_priority, s_min):
    """P(c)·P(τ|c) for every stored transition, straight from docs/replay.md"""
    names = sorted(set(labels))
    lab = np.array(labels)
    w = {}
    for c in names:
        p = prio[lab == c]
        w[c] = {"sum": p.sum(), "avg": p.mean(), "weighted_avg": p.mean() * min(1, p.size / s_min),
                None: 1.0}[cluster_priority]
    total = sum(w.values())
    return np.array([w[c] / total * prio[i] / prio[lab == c].sum() for i, c in enumerate(labels)])


@pytest.mark.parametrize("cluster_priority", ["sum", "avg", "weighted_avg", None])
def test_sampling_matches_joint_probability_and_weights(h, cluster_priority):
    buf, idx, labels, prio = hand_built(h, cluster_priority)
    s_min = buf.cluster_stats()["S_min"]
    assert s_min == 1 and h.spec_bounds(12, 3, 3.0)[0] == 1
    joint = spec_joint(labels, prio, cluster_priority, s_min)
    assert joint.sum() == pytest.approx(1.0)
    counts = np.zeros(7)
    for _ in range(300):
        batch = buf.sample(7)
        k = batch.reward.astype(int)
        np.add.at(counts, k, 1)
        np.testing.assert_allclose(batch.weights, (joint.min() / joint[k]) ** 0.4, atol=1e-6)
        assert [buf.cluster_names[c] for c in batch.clusters] == [labels[j] for j in k]
    assert stats.chisquare(counts, joint * counts.sum()).pvalue > 1e-3
    st = buf.cluster_stats()
    assert st["P_min"] == pytest.approx(joint.min(), rel=1e-12)
    for c in "abc":
        mask = np.array(labels) == c
        assert st["clusters"][c]["probability"] == pytest.approx(joint[mask].sum(), rel=1e-12)
        assert st["clusters"][c]["priority_mass"] == pytest.approx(prio[mask].sum(), rel=1e-15)
        assert st["clusters"][c]["size"] == mask.sum()
    assert sum(v["times_sampled"] for v in st["clusters"].values()) == 2100


def test_weighted_avg_discounts_clusters_below_s_min(h):
    """With S_min = 2 the single-transition cluster's average counts half."""
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 12, scheme="why", xi=2.0,
                         cluster_priority="weighted_avg", seed=0)
    buf.add(*h.transitions(rng, 4), explanations=[("a",), ("b",), ("b",), ("c",)],
            priorities=np.array([1.0, 1.0, 3.0, 2.0]))
    st = buf.cluster_stats()
    assert st["S_min"] == 2
    w = np.array([1.0 * 0.5, 2.0, 2.0 * 0.5])
    got = [st["clusters"][c]["probability"] for c in "abc"]
    np.testing.assert_allclose(got, w / w.sum(), rtol=1e-12)


def test_how_labels_follow_the_running_mean(h):
    rng = np.random.default_rng(3)
    window = 5
    buf = XAReplayBuffer(h.OBS, h.ACT, 1000, scheme="how", how_window=window, xi=1.0, seed=0)
    rewards, clusters = [], []
    for b in [1, 3, 7, 2, 11, 1, 4]:
        r = np.round(rng.normal(size=b), 2).astype(np.float32)
        idx = buf.add(*h.transitions(rng, b, reward=r))
        rewards.extend(r.tolist())
        clusters.extend(buf.cluster_of(idx).tolist())
    for i, r in enumerate(rewards):
        recent = np.array(rewards[max(0, i - window + 1): i + 1], dtype=np.float64)
        want = "better" if r > recent.mean() else "worse"
        assert buf.cluster_names[clusters[i]] == want, i
    # a constant reward is never above its own mean
    const = XAReplayBuffer(h.OBS, h.ACT, 100, scheme="how", seed=0)
    idx = const.add(*h.transitions(rng, 50, reward=np.full(50, 0.1)))
    assert (const.cluster_of(idx) == 1).all()


def test_how_why_clusters_and_names(h):
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 100, scheme="how+why", xi=2, seed=0)
    idx = buf.add(*h.transitions(rng, 3, reward=[0.0, 1.0, -1.0]),
                  explanations=[("moving_forward",), ("moving_forward",), ("ticket",)])
    names = [buf.cluster_names[c] for c in buf.cluster_of(idx)]
    assert names == ["moving_forward|worse", "moving_forward|better", "ticket|worse"]


@pytest.mark.parametrize("scheme", ["why", "how+why"])
def test_bit_masks_equal_label_strings(h, scheme):
    rng = np.random.default_rng(0)
    fast = XAReplayBuffer(h.OBS, h.ACT, 64, scheme=scheme, xi=2, labels=LABELS, seed=3)
    slow = XAReplayBuffer(h.OBS, h.ACT, 64, scheme=scheme, xi=2, labels=LABELS, seed=3)
    for _ in range(20):
        b = int(rng.integers(1, 12))
        masks = np.zeros(b, np.uint64)
        for j in range(b):
            for x in set(zipf_labels(rng, int(rng.integers(1, 3)))):
                masks[j] |= np.uint64(1) << np.uint64(x)
        tr = h.transitions(rng, b)
        strings = [tuple(LABELS[x] for x in range(10) if int(m) >> x & 1) for m in masks]
        np.testing.assert_array_equal(fast.add(*tr, explanations=masks),
                                      slow.add(*tr, explanations=strings))
        s1, s2 = fast.sample(min(5, len(fast))), slow.sample(min(5, len(slow)))
        np.testing.assert_array_equal(s1.indices, s2.indices)
        td = rng.normal(size=s1.indices.shape[0])
        fast.update_priorities(s1.indices, td)
        slow.update_priorities(s2.indices, td)
    assert h.state_equal(fast.state_dict(), slow.state_dict())
    h.check_invariants(fast)


def test_state_dict_round_trip_reproduces_samples(h, tmp_path):
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 40, scheme="how+why", xi=3, seed=8)

    def run(b, rng):
        out = []
        for _ in range(15):
            labels = zipf_labels(rng, 4, k=5)
            b.add(*h.transitions(rng, 4), explanations=[(f"l{x}", "l0") for x in labels])
            s = b.sample(min(6, len(b)))
            out.append((s.indices, s.weights, s.clusters))
            b.update_priorities(s.indices, rng.normal(size=s.indices.shape[0]))
        return out

    run(buf, rng)
    state = buf.state_dict()
    buf.save(tmp_path / "x.npz")
    want = run(buf, np.random.default_rng(1))
    for how in ("dict", "file"):
        other = XAReplayBuffer(h.OBS, h.ACT, 40, scheme="how+why", xi=3, seed=0)
        other.load_state_dict(state) if how == "dict" else other.load(tmp_path / "x.npz")
        assert other.cluster_names == buf.cluster_names[: len(other.cluster_names)]
        got = run(other, np.random.default_rng(1))
        for a, b in zip(want, got, strict=True):
            for x, y in zip(a, b, strict=True):
                np.testing.assert_array_equal(x, y)
        assert h.state_equal(buf.state_dict(), other.state_dict())


BAD = {
    "missing explanations": lambda b, t: b.add(*t),
    "short explanations": lambda b, t: b.add(*t, explanations=[("l1",)] * 3),
    "empty explanation": lambda b, t: b.add(*t, explanations=[("l1",)] * 3 + [()]),
    "not a label": lambda b, t: b.add(*t, explanations=[("l1",)] * 3 + [(3,)]),
    "unknown label": lambda b, t: b.add(*t, explanations=[("l1",)] * 3 + [("zz",)]),
    "mask beyond labels": lambda b, t: b.add(*t, explanations=np.array([1, 2, 4, 1 << 10],
                                                                      np.uint64)),
    "mask zero": lambda b, t: b.add(*t, explanations=np.array([1, 0, 4, 1], np.uint64)),
    "mask shape": lambda b, t: b.add(*t, explanations=np.ones(3, np.uint64)),
    "nan td": lambda b, t: b.update_priorities(np.zeros(2, np.int64), np.r_[1, np.nan]),
    "batch too large": lambda b, t: b.sample(len(b) + 1),
    "negative priorities": lambda b, t: b.add(*t, explanations=[("l1",)] * 4,
                                              priorities=np.r_[1, 1, 1, -1.0]),
    "obs dtype": lambda b, t: b.add(t[0].astype(complex), *t[1:], explanations=[("l1",)] * 4),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_rejected_without_change(h, case):
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 20, scheme="how+why", labels=LABELS, xi=2, seed=0)
    buf.add(*h.transitions(rng, 8), explanations=[("l1", "l2")] * 8)
    s = buf.sample(3)
    buf.update_priorities(s.indices, rng.normal(size=3))
    before = buf.state_dict()
    with pytest.raises((ValueError, TypeError)) as err:
        BAD[case](buf, h.transitions(rng, 4))
    assert str(err.value)
    assert h.state_equal(before, buf.state_dict())


def test_dynamic_labels_are_not_registered_by_a_failed_add(h):
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 20, scheme="why", seed=0)
    buf.add(*h.transitions(rng, 2), explanations=[("a",), ("b",)])
    with pytest.raises(ValueError, match="empty"):
        buf.add(*h.transitions(rng, 2), explanations=[("new",), ()])
    assert buf.cluster_names == ("a", "b")
    with pytest.raises(ValueError, match="labels="):
        buf.add(*h.transitions(rng, 1), explanations=np.ones(1, np.uint64))


@pytest.mark.parametrize("kw", [{"scheme": "what"}, {"xi": 0.5}, {"xi": float("inf")},
                                {"cluster_priority": "max"}, {"cluster_choice": "first"},
                                {"drop": "newest"}, {"how_window": 0}, {"labels": "abc"},
                                {"labels": ("a", "a")}, {"labels": tuple(map(str, range(65)))},
                                {"alpha": "0.6"}])
def test_unknown_options_are_rejected(h, kw):
    with pytest.raises(ValueError):
        XAReplayBuffer(h.OBS, h.ACT, 16, **kw)


def test_memory_of_a_large_buffer(h):
    """Capacity 2^20, 64-float observations: at most 1.2x the bytes of the stored arrays."""
    import gymnasium as gym

    from xaer.bench.replay import skewed_masks

    obs_space = gym.spaces.Box(-1, 1, (64,), np.float32)
    rng = np.random.default_rng(0)
    n = 2**20
    chunk = 1 << 15
    obs = rng.random((chunk, 64), dtype=np.float32)
    act = rng.integers(0, 48, chunk)
    rew = rng.random(chunk).astype(np.float32)
    done = np.zeros(chunk, bool)
    labels = tuple(f"l{i}" for i in range(40))
    for scheme, xi in (("none", 1.0), ("how+why", 1.0), ("why", 3.0)):
        buf = XAReplayBuffer(obs_space, gym.spaces.Discrete(48), n, scheme=scheme, xi=xi,
                             labels=labels, seed=0)
        for _ in range(n * 5 // 4 // chunk):
            buf.add(obs, act, rew, obs, done, explanations=skewed_masks(rng, chunk, 40))
        assert len(buf) > n // 2
        ratio = buf.nbytes() / buf.stored_nbytes()
        assert ratio <= 1.2, (scheme, ratio)
        del buf


def test_eviction_that_empties_a_cluster_then_hits_the_new_s_max(h):
    """Full buffer: the evicted cluster empties, C drops, S_max falls to the target's size,
    so the target also loses its oldest before the insertion (found by hypothesis)."""
    rng = np.random.default_rng(0)
    buf = XAReplayBuffer(h.OBS, h.ACT, 5, scheme="how+why", xi=1.3, how_window=4, seed=0)
    expl = [("a",), ("a", "b"), ("a", "b", "c"), ("a",), ("a",), ("a",)]
    idx = buf.add(*h.transitions(rng, 6, reward=[0, 0, -1, 0, 0, 0]), explanations=expl)
    names = [buf.cluster_names[c] if c >= 0 else None for c in buf.cluster_of(idx)]
    assert names == [None, "b|worse", "c|worse", None, "a|better", "a|better"]
    h.check_invariants(buf)
